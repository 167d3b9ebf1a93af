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


@pytest.mark.parametrize(
    "move", [(-0.2, 0.3, 0), (0.3, 0.35, 0.05), (0.35, 0.35, 0.15), (-0.4, 0.35, 0.05)]
)
def test_a_block_that_moved_beyond_the_search_window(sim, move):
    """One command from the start moves the held block 13-17 cm, 55-85 px in the image: about
    the search window's half-size, so the window holds only part of the block's region. The
    tracker must not take that part for the block, but find it whole. Before, it put the
    centre 0.7-1.3 cm towards the last position (the first two moves), or called a block cut
    to under 40% of a face hidden (the last two; a trial holding there lost it to its end)."""
    start = np.asarray(Task(2, 1).start_pulses(sim.settings))
    sim.arm.move_to(start, 1.0)
    sim.clock.sleep_until(sim.clock.now() + 0.5)
    tracker = Tracker(sim.settings.block.edge)
    first = tracker.seed(sim.camera.latest(), *sim.block_pixel())
    sim.arm.move_to(start + [*move, 0.0], 0.5)
    sim.clock.sleep_until(sim.clock.now() + 0.5)
    frame = sim.camera.latest()
    obs = tracker.track(frame)
    assert obs.ok, obs.reason
    assert np.hypot(*np.subtract(obs.pixel, first.pixel)) > 45
    assert np.linalg.norm(obs.position - sim.true_state(frame)) < 0.005
