"""A reduced sweep on the local pool: what it stores and writes, and resuming; the same sweep
on a local Ray cluster, its one run's worker killed mid-run, gives the same numbers."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from server.experiments.executor import Backend, ResultStore
from server.sweep import main, make_plan
from server.sweep.summary import converged, final_cm
from tests.experiments.results import numbers
from tests.server.conftest import QUICK

pytestmark = pytest.mark.slow  # learning runs

QUICK_CHANGES = {f"learner.{k}": v for k, v in QUICK.items()}  # the suite's quick search
SETS = ["sim.servo.jerk=0,1.8", *(f"{p}={v}" for p, v in QUICK_CHANGES.items())]
#: The Ray sweep: one of PLAN's runs (the grid's first value names the same run), on one CPU.
#: One run is enough to see a killed worker's job run again and give the local numbers; Ray's
#: other failures (a job that always dies, one that raises) are test_executor.py's.
RAY_SETS = ["sim.servo.jerk=0", *SETS[1:]]
QUICK_LABEL = " ".join(f"{p}={v}" for p, v in QUICK_CHANGES.items())
PLAN = make_plan([2], [1], [0, 1], 1, 1, SETS)


@pytest.fixture(scope="module")
def jax_cache():
    return {"PILCO_JAX_CACHE": os.environ["PILCO_JAX_CACHE"]}  # the suite's (tests/conftest.py)


@pytest.fixture(scope="module")
def local(tmp_path_factory, jax_cache):
    out = tmp_path_factory.mktemp("sweep")
    summary, outcome = main(PLAN, out, Backend(processes=2), env=jax_cache)
    assert sorted(outcome.done) == sorted(s.name for s in PLAN.runs()) and not outcome.failed
    return out


def test_results_hold_every_run_with_its_settings(local):
    results = json.loads((local / "results.json").read_text())
    assert [(r["seed"], r["changes"]) for r in results] == [
        (0, {"sim.servo.jerk": 0.0, **QUICK_CHANGES}),
        (1, {"sim.servo.jerk": 0.0, **QUICK_CHANGES}),
        (0, {"sim.servo.jerk": 1.8, **QUICK_CHANGES}),
        (1, {"sim.servo.jerk": 1.8, **QUICK_CHANGES}),
    ]
    for r in results:
        assert len(r["trials"]) == 2 and [t["kind"] for t in r["trials"]] == ["random", "policy"]
        assert len(r["distance_cm"]) == 2 and all(d > 0 for d in r["distance_cm"])
        assert len(r["test_distance_cm"]) == 1 and len(r["deposits"]) == 1
        assert r["trials"][0]["coverage"] is None  # the random trial has no prediction
        policy = r["trials"][1]
        if policy["lost_steps"] == 10:  # no tracked state to cover (5 of 360 policy trials
            assert policy["coverage"] is None  # in the robustness sweep lost every step)
        else:
            assert 0 <= policy["coverage"] <= 1
        assert r["trials"][1]["search_iterations"] >= 0
        assert r["wall_seconds"] > 0 and r["host"]


def test_summary_recomputes_from_the_stored_runs(local):
    results = json.loads((local / "results.json").read_text())
    text = (local / "summary.md").read_text()
    base = [final_cm(r) for r in results if r["changes"]["sim.servo.jerk"] == 0.0]
    row = next(
        line
        for line in text.splitlines()
        if line.startswith(f"| sim.servo.jerk=0.0 {QUICK_LABEL} |")
    )
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[1] == "2" and cells[2] == f"{np.mean(base):.2f}"
    assert cells[3] == f"{np.median(base):.2f}"
    assert cells[5] == f"0: {base[0]:.2f}, 1: {base[1]:.2f}"
    bad = [r["seed"] for r in results if r["changes"]["sim.servo.jerk"] == 0.0 and not converged(r)]
    assert cells[6].startswith(f"{len(bad)} (")
    assert f"Against the baseline (sim.servo.jerk=0.0 {QUICK_LABEL})" in text
    assert f"| sim.servo.jerk=1.8 {QUICK_LABEL} |" in text.split("Against the baseline")[1]
    assert (local / "summary.png").read_bytes()[:4] == b"\x89PNG"


def test_a_rerun_runs_nothing_and_writes_the_same(local, jax_cache):
    before = (local / "results.json").read_text()
    _, outcome = main(PLAN, local, Backend(processes=1), env=jax_cache)
    assert outcome.done == [] and len(outcome.skipped) == 4
    assert (local / "results.json").read_text() == before


def test_a_rerun_with_other_iterations_or_under_another_default_is_refused(local, jax_cache):
    """Stored runs keep the iterations, the test runs and the defaults they were made with: a
    command that differs in one is refused before anything runs or is written."""
    from dataclasses import replace

    from server.sweep import SettingError

    def snapshot() -> dict[str, bytes]:
        return {str(p.relative_to(local)): p.read_bytes() for p in local.rglob("*") if p.is_file()}

    files = snapshot()
    for other in (replace(PLAN, iterations=2), replace(PLAN, test_runs=2)):
        with pytest.raises(SettingError, match="iterations and 1 test runs, not"):
            main(other, local, Backend(processes=1), env=jax_cache)
    stored = json.loads((local / "plan.json").read_text())
    assert stored["settings"]["episode"]["horizon"] == 10
    stored["settings"]["episode"]["horizon"] = 8  # as if the runs had been made under it
    (local / "plan.json").write_text(json.dumps(stored))
    try:
        with pytest.raises(SettingError, match="episode.horizon: 8 there, 10 now"):
            main(PLAN, local, Backend(processes=1), env=jax_cache)
    finally:
        (local / "plan.json").write_bytes(files["plan.json"])
    assert snapshot() == files


def _ray_workers() -> list[int]:
    """PIDs of Ray worker processes running a job (Ray names them after the task)."""
    pids = []
    for p in Path("/proc").iterdir():
        try:
            if p.name.isdigit() and b"ray::run_job" in (p / "cmdline").read_bytes():
                pids.append(int(p.name))
        except OSError:
            pass
    return pids


def test_ray_gives_the_same_numbers_with_a_worker_killed_mid_run(local, tmp_path, jax_cache):
    import ray  # noqa: F401  (the dev extra has it: a missing Ray fails, never skips)

    out = tmp_path / "ray"
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "sweep",
        "--blocks",
        "B2",
        "--setups",
        "1",
        "--seeds",
        "0",
        "--iterations",
        "1",
        "--test-runs",
        "1",
        "--out",
        str(out),
        "--ray",
        "local",
        "--processes",
        "1",
        *[a for s in RAY_SETS for a in ("--set", s)],
    ]
    proc = subprocess.Popen(cmd, env={**os.environ, **jax_cache}, stderr=subprocess.PIPE, text=True)
    killed, deadline = None, time.monotonic() + 240
    while killed is None and proc.poll() is None and time.monotonic() < deadline:
        workers = _ray_workers()
        if workers:
            time.sleep(3.0)  # well into the run: the sim is up and the learner compiling
            if workers[0] in _ray_workers():
                os.kill(workers[0], signal.SIGKILL)
                killed = workers[0]
        time.sleep(0.2)
    stderr = proc.communicate(timeout=400)[1]
    assert killed is not None, "no Ray worker seen running a job"
    assert proc.returncode == 0, stderr
    theirs = ResultStore(local / "runs")
    ours = ResultStore(out / "runs")
    specs = list(make_plan([2], [1], [0], 1, 1, RAY_SETS).runs())
    assert [s.name for s in specs] == [next(PLAN.runs()).name]  # the local fixture's first run
    for spec in specs:
        assert ours.has(spec.name), f"{spec.name} was dropped"
        assert numbers(ours.load(spec.name)) == numbers(theirs.load(spec.name))
