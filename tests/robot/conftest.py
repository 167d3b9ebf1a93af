import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def sim():
    from server.robot.sim import SimRobot

    with SimRobot(n_tower=1, seed=0) as robot:
        yield robot
