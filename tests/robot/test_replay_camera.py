"""Recorded RGB-D frames replayed through the camera contract (the way real-camera code is
tested without a device), and the tracker on them."""

import numpy as np
import pytest

from server.robot.base import WallClock
from server.robot.cameras import ReplayCamera, record
from server.robot.tasks import Task
from server.robot.tracker import Tracker

from .contract import CameraContract, Rig


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from server.robot.sim import SimRobot

    with SimRobot(seed=0) as sim:
        sim.arm.move_to(Task(2, 1).start_pulses(sim.settings), 1.0)
        sim.clock.sleep_until(sim.clock.now() + 0.5)
        pixel = sim.block_pixel()
        path = record(sim.camera, sim.clock, 20, tmp_path_factory.mktemp("rec") / "frames.npz")
    return path, pixel


class TestReplayCamera(CameraContract):
    @pytest.fixture
    def rig(self, recording):
        clock = WallClock()
        cam = ReplayCamera(recording[0], clock).connect()
        yield Rig(None, cam, clock, None)
        cam.disconnect()


def test_replayed_frames_are_the_recorded_ones_and_track(recording):
    path, pixel = recording
    with np.load(path) as z:
        rgb0, depth0 = z["rgb"][0], z["depth"][0]
    clock = WallClock()
    cam = ReplayCamera(path, clock).connect()
    f = cam.latest()
    np.testing.assert_array_equal(f.rgb, rgb0)
    np.testing.assert_array_equal(f.depth, depth0)
    assert f.intrinsics.fx == 525.0
    obs = Tracker(0.04).seed(f, *pixel)
    assert obs.ok and 0.7 < obs.position[2] < 2.0
