"""Shared by every test: single-threaded BLAS, EGL rendering, and recorded camera frames."""

import os

import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """Frames recorded from the simulated camera at B2's start pose, for a replay camera, and
    the block's pixel in them."""
    from server.robot.cameras import record
    from server.robot.sim import SimRobot
    from server.robot.tasks import Task

    with SimRobot(seed=0) as sim:
        sim.arm.move_to(Task(2, 1).start_pulses(sim.settings), 1.0)
        sim.clock.sleep_until(sim.clock.now() + 0.5)
        pixel = sim.block_pixel()
        path = record(sim.camera, sim.clock, 15, tmp_path_factory.mktemp("rec") / "frames.npz")
    return path, [int(round(p)) for p in pixel]
