"""Algorithm 1 on the simulated arm, end to end: fixed-seed learning runs on B2 (setup 1),
the noise a GP infers from its trials, and the command line."""

import json
import multiprocessing
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from learner import GP, Learner
from server.headless import run_session
from server.robot.tasks import Task
from tests.server.conftest import QUICK

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign

SEEDS = (0, 1, 2)
ITERATIONS = 6  # trials: the random one and five policy trials


def _compile_cache() -> None:
    """The suite's jax compile cache (tests/conftest.py) in a fresh process."""
    from learner import enable_compilation_cache

    enable_compilation_cache(os.environ["PILCO_JAX_CACHE"])


def _b2_session(seed: int) -> dict:
    """One fixed-seed learning run on B2 (setup 1), reduced to what the tests look at."""
    run = run_session(Task(2, 1), iterations=ITERATIONS, seed=seed)
    try:
        X, Y = run.learner.training_data()
        return {
            "distances": [r.distance_cm for r in run.reports],
            "kinds": [r.kind for r in run.reports],
            "X": X,
            "Y": Y,
            "prior": run.learner.prior,
            "target_error": float(np.linalg.norm(run.target - run.true_target)),
        }
    finally:
        run.robot.__exit__(None, None, None)


@pytest.fixture(scope="module")
def b2_runs():
    """Three seeds, two at a time in fresh processes. One seed is not enough: the learning
    run is chaotic in floating-point rounding (L-BFGS over 150 iterations, at every
    iteration), so a numerically equivalent change to the learner moves a single run's curve
    by centimetres."""
    with ProcessPoolExecutor(
        2, mp_context=multiprocessing.get_context("spawn"), initializer=_compile_cache
    ) as pool:
        return list(pool.map(_b2_session, SEEDS))


def test_learns_to_reach_the_b2_target_to_noise_level(b2_runs):
    """The paper: ten trials (the random one included) generally suffice to bring the block
    to noise level (about 1 cm) at the target, and one of four initialisations did not. With
    the kinematic prior (the default) six do here: every seed's best policy trial within 1 cm
    after five learning iterations, and within 2 cm after three.

    The bounds are set from the distribution over 16 seeds, not from these three: B2 from
    setup 1's shared start, 22 cm below it, is the hardest block (docs/reproduction.md). In
    ``data/reports/sweeps/kinematic-prior-exact-b2b6`` the best of the first five policy
    trials of seeds 0-15 is within 1 cm in 16 of 16 (0.10-0.37 cm), of the first three within
    2 cm in 16 (0.14-1.39 cm); seeds 0-2 here: 0.21, 0.15, 0.37 and 1.39, 0.42, 0.59 cm. (With
    the paper's zero prior mean, ten trials gave 3-4 of 8 seeds within 1 cm,
    ``model-controls-b2``.)"""
    for run in b2_runs:
        d = run["distances"]
        assert run["kinds"][0] == "random" and d[0] > 3.0 and len(d) == ITERATIONS
        assert run["target_error"] < 0.005  # the captured target
    best = [min(run["distances"][1:]) for run in b2_runs]
    assert all(b <= 1.0 for b in best), best
    early = [min(run["distances"][1:4]) for run in b2_runs]
    assert all(b <= 2.0 for b in early), early


def test_gp_infers_noise_of_the_papers_order(b2_runs):
    """The learner's model (the kinematic prior's mean, the default, and a GP on what differs)
    fitted on all three runs' trials with a noise floor of 0.1 mm: the noise is found (ten
    times the floor on every output, not absorbed into the signal) and within the paper's
    upper bound of 2 cm (Sec. V-A), with signal-to-noise ratios above the paper's lower 2.

    The simulated arm is less noisy than the paper's: pooled, seeds 0-2 give 1.7-2.9 mm and
    ratios of 2.8-7.5 after six trials (3.6-5.5 mm and 6-10 after ten), where the paper reports
    0.5-2 cm and 2-6; with a floor of 1 mm the same (1.7-2.9 mm). These bounds test the
    inference, not the simulator's noise calibration (servo jerk, sway, depth noise,
    docs/calibration.md)."""
    X = np.vstack([run["X"] for run in b2_runs])
    Y = np.vstack([run["Y"] for run in b2_runs])
    gp = GP.fit(X, Y, noise_floor=0.0001, mean=b2_runs[0]["prior"])  # the learner's model
    assert np.all(gp.noise_std >= 0.001) and np.all(gp.noise_std <= 0.02), gp
    assert np.all(gp.snr >= 2.0) and np.all(gp.snr <= 30), gp.snr


def test_run_command_prints_one_json_object_per_trial(tmp_path):
    env = {**os.environ, "PILCO_DATA": str(tmp_path)}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "run",
            "--block",
            "B2",
            "--setup",
            "2",
            "--iterations",
            "2",
            "--seed",
            "1",
            "--json",
            *[a for k, v in QUICK.items() for a in ("--set", f"learner.{k}={v}")],
        ],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=600,
    )
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    assert "run: 100%" in out.stderr and "2/2" in out.stderr  # the progress bar, on stderr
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
    config = Learner.load(saved[0] / "learner.npz").config  # --set reached the learner
    assert (config.policy_maxiter, config.stall_restarts) == (20, 0)


def test_run_command_refuses_an_unknown_setting_and_runs_nothing(tmp_path):
    env = {**os.environ, "PILCO_DATA": str(tmp_path)}
    cmd = [sys.executable, "-m", "server.cli", "run", "--set", "learner.no_such_thing=1"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 2 and "no_such_thing" in out.stderr
    assert not (tmp_path / "runs").exists()


def test_run_command_with_the_random_trial_alone_saves_it(tmp_path):
    """``--iterations 1``: no model is fitted, and the summary says so instead of failing."""
    env = {**os.environ, "PILCO_DATA": str(tmp_path)}
    cmd = [sys.executable, "-m", "server.cli", "run", "--iterations", "1", "--seed", "2"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "trial  0 random" in out.stdout and "GP noise" not in out.stdout
    (saved,) = (tmp_path / "runs").iterdir()
    assert len(json.loads((saved / "trials.json").read_text())["trials"]) == 1
