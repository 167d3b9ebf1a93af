"""The click-seeded tracker against the simulation's ground truth."""

from dataclasses import replace

import numpy as np
import pytest

from server.pilco_rig import trial
from server.robot.tasks import Task
from server.robot.tracker import Tracker, TrackerError


@pytest.fixture
def at_start(sim):
    sim.arm.move_to(Task(2, 1).start_pulses(sim.settings), 1.0)
    sim.clock.sleep_until(sim.clock.now() + 0.5)
    return sim, sim.camera.latest()


def test_seed_at_the_clicked_block(at_start):
    sim, frame = at_start
    obs = Tracker(0.04).seed(frame, *sim.block_pixel())
    assert obs.ok and np.linalg.norm(obs.position - sim.true_state(frame)) < 0.005


def test_clear_errors_for_bad_clicks(at_start):
    sim, frame = at_start
    with pytest.raises(TrackerError, match="outside"):
        Tracker(0.04).seed(frame, 640, 10)
    with pytest.raises(TrackerError, match="outside"):
        Tracker(0.04).seed(frame, -1, 10)
    with pytest.raises(TrackerError, match="background|not on a block"):
        Tracker(0.04).seed(frame, 60, 60)  # the wall
    with pytest.raises(TrackerError, match="background|not on a block"):
        Tracker(0.04).seed(frame, 500, 420)  # the table
    u, v = sim.block_pixel()
    blind = replace(frame, depth=np.zeros_like(frame.depth))
    with pytest.raises(TrackerError, match="no depth"):
        Tracker(0.04).seed(blind, u, v)
    with pytest.raises(TrackerError, match="not seeded"):
        Tracker(0.04).track(frame)


def test_says_lost_instead_of_guessing(at_start):
    sim, frame = at_start
    tracker = Tracker(0.04)
    tracker.seed(frame, *sim.block_pixel())
    sim.world.place_block([-2.0, 0.0, 0.02])  # out of the camera's view
    sim.clock.sleep_until(sim.clock.now() + 0.2)
    obs = tracker.track(sim.camera.latest())
    assert not obs.ok and obs.position is None and "colour" in obs.reason


def test_accuracy_over_whole_trials():
    """Median error <= 5 mm over whole trials with the default noise; every position the
    tracker reports is right to within 2 cm (a wrong one would be a silent jump)."""
    from server.headless import start_run

    run = start_run(Task(2, 1), seed=11)
    r = run.robot
    errors, lost = [], 0
    for _ in range(4):
        rec = trial(r, run.tracker, run.task, run.episode, None, rng=run.rng)
        ok = np.all(np.isfinite(rec.states), 1)
        errors.extend(np.linalg.norm(rec.states[ok] - rec.true_states[ok], axis=1))
        lost += int((~ok).sum())
    r.__exit__(None, None, None)
    errors = np.array(errors)
    assert len(errors) >= 30 and lost <= 6
    assert np.median(errors) <= 0.005
    assert errors.max() < 0.02
