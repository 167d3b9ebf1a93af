import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def sim():
    from server.robot.sim import SimRobot

    with SimRobot(n_tower=1, seed=0) as robot:
        yield robot


@pytest.fixture
def seeded(sim):
    """The simulated arm at B2's setup-1 start with the tracker seeded: (sim, tracker, start)."""
    from server.robot.tasks import Task
    from server.robot.tracker import Tracker

    start = Task(2, 1).start_pulses(sim.settings)
    sim.arm.move_to(start, 1.0)
    sim.clock.sleep_until(sim.clock.now() + 0.5)
    tracker = Tracker(sim.settings.block.edge)
    tracker.seed(sim.camera.latest(), *sim.block_pixel())
    return sim, tracker, start
