"""Shared by every test: single-threaded BLAS, EGL rendering, one jax compile cache for the
whole suite, and recorded camera frames."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
# Every process of the suite (the pytest workers, the services' workers, the sweeps' and the
# reproductions' jobs) compiles the same few shapes: each compiles it once for all of them.
# Tests of the cache itself (tests/server/test_warmup.py) give their processes their own.
JAX_CACHE = Path(__file__).resolve().parents[1] / "data" / "jax-cache"
os.environ.setdefault("PILCO_JAX_CACHE", str(JAX_CACHE))


def pytest_configure(config):
    from learner import enable_compilation_cache

    enable_compilation_cache(os.environ["PILCO_JAX_CACHE"])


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


def pytest_collection_modifyitems(config, items):
    """The second part of ``make test`` runs its browser tests on one worker and its real-time
    tests on another (``--dist loadgroup``): one Chromium at a time beside one real-time test,
    never beside the learning runs of the first part."""
    for item in items:
        for group in ("browser", "realtime"):
            if item.get_closest_marker(group):
                item.add_marker(pytest.mark.xdist_group(group))
                break
