"""Algorithm 1 on the simulated arm, end to end: a fixed-seed learning run on B2 (setup 1),
the noise a GP infers from its trials, and the command line."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from learner import GP
from server.headless import run_session
from server.robot.tasks import Task


@pytest.fixture(scope="module")
def b2_run():
    run = run_session(Task(2, 1), iterations=10, seed=0)
    yield run
    run.robot.__exit__(None, None, None)


def test_learns_to_reach_the_b2_target_to_noise_level(b2_run):
    """The paper: after 10 trials the block is about 1 cm from the target."""
    d = [r.distance_cm for r in b2_run.reports]
    assert b2_run.reports[0].kind == "random" and d[0] > 5.0
    assert min(d[1:]) <= 1.0
    assert d[-1] <= 2.0
    assert np.linalg.norm(b2_run.target - b2_run.true_target) < 0.005  # the captured target


def test_gp_infers_the_papers_noise_levels(b2_run):
    """Fitted without the learner's noise floor: noise std 0.5-2 cm on every output, as the
    paper reports (Sec. V-A), and signal-to-noise ratios of that order (the paper: 2-6; the
    simulated arm is noisier vertically than sideways, so the sideways output runs higher)."""
    X, Y = b2_run.learner.training_data()
    gp = GP.fit(X, Y, noise_floor=0.001)
    assert np.all(gp.noise_std >= 0.005) and np.all(gp.noise_std <= 0.02)
    assert 2.0 <= np.median(gp.snr) <= 8.0 and np.all(gp.snr >= 1.5) and np.all(gp.snr <= 15)


def test_run_command_prints_one_json_object_per_trial(tmp_path):
    env = {**os.environ, "PILCO_DATA": str(tmp_path)}
    out = subprocess.run([sys.executable, "-m", "server.cli", "run", "--block", "B2", "--setup",
                          "2", "--iterations", "2", "--seed", "1", "--json"],
                         capture_output=True, text=True, env=env, check=True, timeout=600)
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    assert [r["trial"] for r in rows] == [0, 1]
    assert [r["kind"] for r in rows] == ["random", "policy"]
    for r in rows:
        assert {"distance_cm", "collisions", "deposit"} <= set(r)
        assert r["distance_cm"] > 0
    saved = list((tmp_path / "runs").glob("B2-setup2-seed1-*"))
    assert len(saved) == 1
    assert (saved[0] / "learner.npz").exists()
    trials = json.loads((saved[0] / "trials.json").read_text())["trials"]
    assert len(trials) == 2 and len(trials[1]["controls"]) == 10
