"""Table I from stored runs, worked by hand: two blocks, two seeds, a cap of three iterations.
(The reduced reproduction, tests/server/test_reproduce.py, runs one seed for real.)"""

import pytest

from server.reproduce import Plan
from server.reproduce.report import table1, tracking

PLAN = Plan(blocks=(2, 3), seeds=(0, 1), iterations=3, test_runs=2)
MET = [{"distance_cm": 1.0, "deposit": True}, {"distance_cm": 1.2, "deposit": True}]
MISSED = [{"distance_cm": 3.0, "deposit": False}, {"distance_cm": 1.0, "deposit": True}]


def _independent(block: int, seed: int, tests: list) -> dict:
    return {"block": block, "seed": seed, "iterations": [{"tests": t} for t in tests]}


def _block(block: int, tests: list) -> dict:
    return {
        "block": block,
        "iterations": [{"tests": t} for t in tests],
        "trials": len(tests),
        "met": PLAN.meets(tests[-1]),
    }


def test_table1_counts_each_blocks_trials_to_the_criterion_and_the_cap_where_never_met():
    ind = [
        _independent(2, 0, [MISSED, MET, MET]),  # met after 2
        _independent(2, 1, [MISSED, MISSED, MISSED]),  # never: counts the cap, 3
        _independent(3, 0, [MET, MET, MET]),  # 1
        _independent(3, 1, [MISSED, MISSED, MET]),  # 3
    ]
    seq = [
        {"seed": 0, "blocks": [_block(2, [MISSED, MET]), _block(3, [MET])]},
        {"seed": 1, "blocks": [_block(2, [MISSED, MISSED, MISSED]), _block(3, [MET])]},
    ]
    t1 = table1(PLAN, ind, seq, "B2-B3")
    independent, sequential = t1["independent"]["B2-B3"], t1["sequential"]["B2-B3"]
    # per seed: the shared random trial, then each block's trials
    assert independent["per_seed"] == {0: 1 + 2 + 1, 1: 1 + 3 + 3}
    assert independent["blocks"] == {"B2": {0: 2, 1: None}, "B3": {0: 1, 1: 3}}
    assert independent["not_met"] == ["B2 seed 1"]
    assert independent["trials"] == pytest.approx(5.5) and independent["median"] == 5.5
    assert independent["seconds"] == pytest.approx(5 * 5.5)  # 5 s per trial, as the paper's
    assert sequential["per_seed"] == {0: 1 + 2 + 1, 1: 1 + 3 + 1}
    assert sequential["not_met"] == ["B2 seed 1"] and sequential["trials"] == pytest.approx(4.5)
    assert t1["speedup"] == pytest.approx(5.5 / 4.5)
    assert t1["speedup_per_seed"] == pytest.approx({0: 1.0, 1: 7 / 5})
    assert t1["criterion"] == {"median_distance_cm": 1.5, "deposit": 0.8, "test_runs": 2, "cap": 3}


def _stored_plan(folder: str) -> dict:
    import json
    from pathlib import Path

    return json.loads(
        (Path(__file__).parents[2] / "data/reports" / folder / "plan.json").read_text()
    )


def test_the_defaults_reproduction_folder_resumes_under_todays_settings():
    """``data/reports/rss2011-restart-scale`` holds the defaults' reproduction: its settings
    are today's with its own change, which is today's default."""
    from server.experiments.folder import changed_since, resolved_settings

    stored = _stored_plan("rss2011-restart-scale")
    assert changed_since(stored, resolved_settings()) == []
    assert changed_since(stored, resolved_settings(Plan.from_dict(stored).changes)) == []


def test_an_older_folder_differs_from_today_only_where_the_defaults_moved():
    """``data/reports/rss2011-solid`` was stored while ``episode.path_combine`` existed (its
    mean is today's cost) and ``learner.restart_scale`` was 0.5: read as stored, its settings
    are today's with its own change and that one."""
    from server.experiments.folder import changed_since, resolved_settings

    stored = _stored_plan("rss2011-solid")
    assert stored["settings"]["episode"]["path_combine"] == "mean"
    own = Plan.from_dict(stored).changes
    assert changed_since(stored, resolved_settings(own)) == [
        "learner.restart_scale: 0.5 there, 1.5 now"
    ]
    assert changed_since(stored, resolved_settings((*own, ("learner.restart_scale", 0.5)))) == []


def test_table3_is_one_line_in_a_folder_without_collision_runs():
    from server.reproduce.report import _reliability_lines, _table3_lines

    empty = {"table3": {"without": {"B2": {"runs": 0}}, "with": {"B2": {"runs": 0}}}}
    assert _table3_lines(empty)[-1].startswith("No collision runs in this folder")
    assert _reliability_lines(empty) == ["No collision runs in this folder."]


def test_tracking_counts_every_iterations_trials_with_a_lost_step():
    lost, seen = {"lost_steps": 3}, {"lost_steps": 0}
    runs = [
        {
            "kind": "independent",
            "iterations": [{**lost, "tests": [seen, lost]}, {**seen, "tests": [seen]}],
        },
        {
            "kind": "sequential",
            "blocks": [
                {"iterations": [{**seen, "tests": [lost]}]},
                {"iterations": [{**lost, "tests": []}]},
            ],
        },
        {
            "kind": "collision",
            "training": [seen, seen],
            "tests": [seen, {}],
        },  # older runs: no count
    ]
    t = tracking(runs)
    assert t["independent"] == {
        "training": 2,
        "training_lost": 1,
        "tests": 3,
        "tests_lost": 1,
        "steps_lost": 6,
    }
    assert t["sequential"] == {
        "training": 2,
        "training_lost": 1,
        "tests": 1,
        "tests_lost": 1,
        "steps_lost": 6,
    }
    assert t["collision"] == {
        "training": 2,
        "training_lost": 0,
        "tests": 2,
        "tests_lost": 0,
        "steps_lost": 0,
    }
    assert tracking([]) == {}
