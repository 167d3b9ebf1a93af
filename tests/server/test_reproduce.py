"""A reduced reproduction (one block, one seed, two iterations, the suite's quick policy
search): the report's structure, its numbers recomputed from the stored runs, and resuming
without re-running. Table I over several seeds is worked by hand in test_reproduce_tables.py."""

import json

import numpy as np
import pytest

from server.reproduce import Plan, aggregate, execute, run_name, write_report
from tests.server.conftest import QUICK

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign

SEEDS = (0,)
QUICK_CHANGES = tuple((f"learner.{k}", v) for k, v in QUICK.items())
PLAN = Plan(
    blocks=(2,), seeds=SEEDS, iterations=2, test_runs=2, collision_trials=1, changes=QUICK_CHANGES
)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    done = execute(PLAN, out, processes=2)
    assert sorted(done) == sorted(run_name(s) for s in PLAN.runs())
    write_report(out)
    return out


def test_results_have_the_papers_tables(report):
    res = json.loads((report / "results.json").read_text())
    t1 = res["table1"]
    assert t1["criterion"] == {"median_distance_cm": 1.5, "deposit": 0.8, "test_runs": 2, "cap": 2}
    for kind in ("independent", "sequential"):
        per_seed = t1[kind]["B2"]["per_seed"]
        assert set(per_seed) == {"0"} and all(2 <= n <= 3 for n in per_seed.values())
        assert t1[kind]["B2"]["trials"] == pytest.approx(np.mean(list(per_seed.values())))
    assert set(res["table2"]) >= {"independent", "sequential"}
    for key in ("without", "with"):
        row = res["table3"][key]["B2"]
        assert 0 <= row["collisions"] <= 1 and 0 <= row["deposit"] <= 1
        assert row["distance_cm"]["mean"] > 0 and row["distance_cm"]["std"] >= 0
    assert len(res["fig5a"]) == 1 + PLAN.iterations
    assert all(p["n"] > 0 and p["mean"] > 0 for p in res["fig5a"])
    text = (report / "report.md").read_text()
    for heading in ("Table I", "Table II", "Table III", "Fig. 5a", "Fig. 5b", "reliability"):
        assert heading in text
    assert set(res["tracking"]) == {"independent", "sequential", "collision"}
    assert "the tracker lost the block for a step or more: independent" in text
    assert (report / "fig5a.png").read_bytes()[:4] == b"\x89PNG"
    assert (report / "fig5b.png").read_bytes()[:4] == b"\x89PNG"


def test_numbers_come_from_the_stored_runs(report):
    runs = {p.stem: json.loads(p.read_text()) for p in (report / "runs").glob("*.json")}
    res = aggregate(report)
    tests = [t for s in SEEDS for t in runs[f"independent-B2-seed{s}"]["iterations"][-1]["tests"]]
    assert res["table2"]["independent"]["B2"] == pytest.approx(
        np.mean([t["deposit"] for t in tests])
    )
    train = [t for s in SEEDS for t in runs[f"collision-B2-seed{s}-with"]["training"]]
    assert res["table3"]["with"]["B2"]["collisions"] == pytest.approx(
        np.mean([t["collisions"] > 0 for t in train])
    )
    train += [t for s in SEEDS for t in runs[f"collision-B2-seed{s}-without"]["training"]]
    for t in train:  # each iteration's policy search: the best J found, stalled, rescued
        search = t["search"]
        assert search["J"] <= search["initial_J"] and isinstance(search["rescued"], bool)
        assert search["continued"] is False  # no path penalties: no continuation
        stall = search["stall"]  # ended early, or held an output at a limit
        assert stall is None or "iterations" in stall or "half range" in stall
    rel = res["forecast_reliability"]  # every setup-2 training trial has its forecast
    p = [t["forecast"]["collision_probability"] for t in train]
    assert rel["trials"] == len(train) == sum(b["trials"] for b in rel["bins"])
    assert rel["mean_predicted"] == pytest.approx(np.mean(p))
    assert rel["brier"] == pytest.approx(
        np.mean((np.array(p) - [t["collisions"] > 0 for t in train]) ** 2)
    )
    (stage,) = rel["stages"]  # one training trial each: all before RELIABILITY_STAGE
    assert stage["n"] == len(train) and stage["brier"] == pytest.approx(rel["brier"])
    assert stage["coverage"] == pytest.approx(np.mean([t["coverage"] for t in train]))
    split = rel["observed_path"]  # each trial's tracked path against its stored tower
    assert sum(split.values()) == len(train)
    assert split["collided_inside"] + split["collided_outside"] == sum(
        t["collisions"] > 0 for t in train
    )
    d = [t["distance_cm"] for s in SEEDS for t in runs[f"collision-B2-seed{s}-without"]["tests"]]
    assert res["table3"]["without"]["B2"]["distance_cm"]["mean"] == pytest.approx(np.mean(d))
    first = [
        t["distance_cm"]
        for s in SEEDS
        for t in runs[f"independent-B2-seed{s}"]["iterations"][0]["tests"]
    ]
    assert res["fig5a"][1]["mean"] == pytest.approx(np.mean(first))
    # Table I: the iterations until the tests first met the criterion, or the cap
    for s in SEEDS:
        its = runs[f"independent-B2-seed{s}"]["iterations"]
        met = [PLAN.meets(it["tests"]) for it in its]
        want = met.index(True) + 1 if any(met) else None
        assert res["table1"]["independent"]["B2"]["blocks"]["B2"][s] == want
        seq = runs[f"sequential-seed{s}"]["blocks"][0]
        assert len(seq["iterations"]) == (met.index(True) + 1 if any(met) else 2)  # same runs
        assert seq["met"] == PLAN.meets(seq["tests"])
    # the report is rebuilt from the stored runs alone
    before = (report / "results.json").read_text()
    write_report(report)
    assert (report / "results.json").read_text() == before


def test_resume_runs_only_what_is_missing(report):
    from dataclasses import replace

    assert execute(PLAN, report, processes=1) == []
    # a command for part of the folder runs nothing, and its plan.json keeps the whole
    assert execute(replace(PLAN, experiments=("collision",)), report, processes=1) == []
    stored = json.loads((report / "plan.json").read_text())
    assert stored["experiments"] == ["independent", "sequential", "collision"]
    assert stored["blocks"] == [2] and stored["seeds"] == [0]
    (report / "runs" / "collision-B2-seed0-without.json").unlink()  # one learning iteration
    assert execute(PLAN, report, processes=1) == ["collision-B2-seed0-without"]


def test_a_plans_changed_settings_reach_every_run_and_a_folder_keeps_one_protocol(report):
    """``reproduce --set``: the changes reach the session (without the aim coordinate, on by
    default, the tilt is the cost's only control coordinate), the report says them, and a
    folder whose runs were made with other settings is refused before anything runs."""
    from dataclasses import replace

    from server.cli import main
    from server.reproduce.runs import _start
    from server.robot.tasks import Task

    run = _start(Task(2, 1), 0, (("episode.aim_scale", 0.0),))
    try:
        assert run.learner.cost.ctrl_map.shape == (1, 4) and run.episode.aim_scale == 0.0
    finally:
        run.robot.__exit__(None, None, None)
    said = ", ".join(f"`{p}={v}`" for p, v in QUICK_CHANGES)
    assert f"Settings changed from the defaults: {said}." in (report / "report.md").read_text()
    stored = sorted(p.name for p in (report / "runs").iterdir())
    other = replace(PLAN, changes=(*QUICK_CHANGES, ("episode.aim_scale", 0.0)))
    with pytest.raises(ValueError, match="holds runs made with"):
        execute(other, report, processes=1)
    with pytest.raises(ValueError, match="'transfer_rescue': 'holding'"):
        execute(replace(PLAN, transfer_rescue="previous"), report, processes=1)
    for other in (  # what shapes a run or scores it (Table I's cap and criterion)
        replace(PLAN, iterations=3),
        replace(PLAN, test_runs=3),
        replace(PLAN, collision_trials=2),
        replace(PLAN, transfer_policy="holding"),
        replace(PLAN, criterion_cm=1.0),
    ):
        with pytest.raises(ValueError, match="holds runs made with"):
            execute(other, report, processes=1)
    assert sorted(p.name for p in (report / "runs").iterdir()) == stored
    # a default that changed since the runs were made (here: the plan as if the runs had
    # started every block at its own offset) is refused too, and named
    plan_file = report / "plan.json"
    kept = plan_file.read_text()
    d = json.loads(kept)
    assert d["settings"]["sim"]["shared_start"] == [1, 2]  # every setting is stored
    d["settings"]["sim"]["shared_start"] = []
    plan_file.write_text(json.dumps(d))
    try:
        with pytest.raises(ValueError, match=r"sim\.shared_start: \[\] there, \[1, 2\] now"):
            execute(PLAN, report, processes=1)
        # a folder stored before settings were added is read as a stored session is: one whose
        # new default is the old behaviour passes, one that changed it is named
        d = json.loads(kept)
        for key in ("policy", "rbf_basis"):
            del d["settings"]["episode"][key]
        plan_file.write_text(json.dumps(d))
        assert execute(PLAN, report, processes=1) == []
        del d["settings"]["sim"]["start_clearance"]
        plan_file.write_text(json.dumps(d))
        with pytest.raises(ValueError, match=r"sim\.start_clearance: 0\.012 there, 0\.032 now"):
            execute(PLAN, report, processes=1)
    finally:
        plan_file.write_text(kept)
    assert sorted(p.name for p in (report / "runs").iterdir()) == stored
    with pytest.raises(SystemExit):  # one value per setting: a reproduction is one protocol
        main(["reproduce", "all", "--out", str(report), "--set", "episode.aim_scale=0,1"])


def test_a_sequential_transfer_keeps_the_old_policy_and_rescues_from_the_new_holding_one():
    """The sequential experiment's transfer does what a transferred session's worker does
    (``Worker._rebuild_learner``): the next block's learner starts from the previous block's
    data, model and policy, and its stalled searches start again from the next block's
    holding policy, not from the previous block's policy."""
    from server.reproduce.runs import _Session

    first = _Session(2, 1, 0)
    try:
        learned = first.run.learner.policy.perturbed(np.random.default_rng(0), 0.5)
        first.run.learner.policy = learned
        first.run.learner.add_trial(np.zeros((11, 3)), np.full((10, 4), 1.5))
        second, fresh = _Session(3, 1, 0, learner=first.run.learner), _Session(3, 1, 0)
    finally:
        first.close()
    try:
        new = second.run.learner
        assert new.policy is learned and len(new.trials) == 1
        want = fresh.run.learner.initial_policy.to_dict()
        got = new.initial_policy.to_dict()
        assert set(got) == set(want)
        for k, v in want.items():
            assert np.array_equal(np.asarray(got[k]), np.asarray(v)), k
    finally:
        second.close()
        fresh.close()


def test_the_transfer_can_rescue_from_the_previous_blocks_policy():
    """``--transfer-rescue previous``: a transferred block's stalled searches start again from
    the previous block's final policy (the reproduction before 79fb072), for the controlled
    comparison."""
    from server.reproduce.runs import _Session

    first = _Session(2, 1, 0)
    try:
        learned = first.run.learner.policy.perturbed(np.random.default_rng(0), 0.5)
        first.run.learner.policy = learned
        second = _Session(3, 1, 0, learner=first.run.learner, rescue="previous")
    finally:
        first.close()
    try:
        assert second.run.learner.initial_policy is learned
    finally:
        second.close()
    with pytest.raises(ValueError):
        Plan(transfer_rescue="elsewhere")


def test_the_transfer_can_carry_the_data_and_the_model_only():
    """``--transfer-policy holding``: a transferred block's first search starts from the new
    block's holding policy (the paper's ablation, Sec. V-B), with the previous block's data
    and model; the default carries the previous block's policy too."""
    from server.reproduce.runs import _Session

    first = _Session(2, 1, 0)
    try:
        learned = first.run.learner.policy.perturbed(np.random.default_rng(0), 0.5)
        first.run.learner.policy = learned
        first.run.learner.add_trial(np.zeros((11, 3)), np.full((10, 4), 1.5))
        model = first.run.learner.model = object()  # a stand-in: the transfer hands it on
        reset = _Session(3, 1, 0, learner=first.run.learner, policy="holding")
        kept, fresh = _Session(3, 1, 0, learner=first.run.learner), _Session(3, 1, 0)
    finally:
        first.close()
    try:
        new = reset.run.learner
        assert kept.run.learner.policy is learned and new.policy is not learned
        assert len(new.trials) == 1 and new.model is model
        want = fresh.run.learner.policy.to_dict()
        got = new.policy.to_dict()
        assert set(got) == set(want)
        for k, v in want.items():
            assert np.array_equal(np.asarray(got[k]), np.asarray(v)), k
        assert not all(
            np.array_equal(np.asarray(v), np.asarray(learned.to_dict()[k])) for k, v in want.items()
        )
    finally:
        for s in (reset, kept, fresh):
            s.close()
    with pytest.raises(ValueError):
        Plan(transfer_policy="elsewhere")
