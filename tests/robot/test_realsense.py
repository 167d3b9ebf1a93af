"""The RealSense backend against librealsense's own software device: frames injected as a
D400 would deliver them (z16 depth in device units, rgb8 colour, each with its intrinsics and
the depth-to-colour extrinsics) go through the backend's real path: syncer, ``rs.align`` to
colour, depth units, conversion, the grab thread and the camera contract."""

import threading
import time

import numpy as np
import pytest

from server.robot.cameras import RealSenseCamera
from server.robot.tasks import Task
from server.robot.tracker import Tracker

from .contract import CameraContract, Rig

rs = pytest.importorskip("pyrealsense2")  # in the dev extra: CI always has it

W, H, UNITS = 640, 480, 0.001


def _intrinsics(fx: float) -> "rs.intrinsics":
    k = rs.intrinsics()
    k.width, k.height, k.ppx, k.ppy, k.fx, k.fy = W, H, W / 2, H / 2, fx, fx
    k.model, k.coeffs = rs.distortion.none, [0.0] * 5
    return k


class SoftwareD400:
    """A software RealSense with a depth and a colour sensor, fed at 30 Hz from a thread with
    ``rgb`` and ``depth_m`` (replaceable while it runs)."""

    def __init__(self, rgb, depth_m, depth_fx=525.0, color_fx=525.0, baseline=0.0):
        self.rgb, self.depth_m = rgb, depth_m
        self.dev = rs.software_device()
        self.depth_sensor, self.color_sensor = (
            self.dev.add_sensor("Depth"),
            self.dev.add_sensor("Color"),
        )
        self.depth_sensor.add_read_only_option(rs.option.depth_units, UNITS)
        self.profiles = {}
        for sensor, kind, uid, bpp, fmt, fx in (
            (self.depth_sensor, rs.stream.depth, 0, 2, rs.format.z16, depth_fx),
            (self.color_sensor, rs.stream.color, 1, 3, rs.format.rgb8, color_fx),
        ):
            vs = rs.video_stream()
            vs.type, vs.index, vs.uid, vs.width, vs.height = kind, 0, uid, W, H
            vs.fps, vs.bpp, vs.fmt, vs.intrinsics = 30, bpp, fmt, _intrinsics(fx)
            self.profiles[kind] = sensor.add_video_stream(vs)
        ext = rs.extrinsics()
        ext.rotation, ext.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [baseline, 0, 0]
        self.profiles[rs.stream.depth].register_extrinsics_to(self.profiles[rs.stream.color], ext)
        self.dev.create_matcher(rs.matchers.dlr_c)
        self.running, self.thread = True, threading.Thread(target=self._feed, daemon=True)
        self.thread.start()

    def _feed(self) -> None:
        k = 0
        while self.running:
            k += 1
            z16 = np.round(self.depth_m / UNITS).astype(np.uint16)
            for sensor, kind, pixels, bpp in (
                (self.depth_sensor, rs.stream.depth, z16, 2),
                (self.color_sensor, rs.stream.color, self.rgb, 3),
            ):
                f = rs.software_video_frame()
                f.pixels, f.bpp, f.stride = np.ascontiguousarray(pixels), bpp, W * bpp
                f.timestamp, f.frame_number = k * 1000 / 30, k
                f.domain = rs.timestamp_domain.hardware_clock
                f.profile = self.profiles[kind].as_video_stream_profile()
                if kind == rs.stream.depth:
                    f.depth_units = UNITS
                sensor.on_video_frame(f)
            time.sleep(1 / 30)

    def close(self) -> None:
        self.running = False
        self.thread.join()


@pytest.fixture(scope="module")
def sim_frame():
    from server.robot.sim import SimRobot

    with SimRobot(seed=0) as sim:
        sim.arm.move_to(Task(2, 1).start_pulses(sim.settings), 1.0)
        sim.clock.sleep_until(sim.clock.now() + 0.5)
        frame, pixel = sim.camera.latest(), sim.block_pixel()
        return frame, pixel, sim.true_state(frame)


@pytest.fixture
def device(sim_frame):
    frame = sim_frame[0]
    d = SoftwareD400(frame.rgb, frame.depth)
    yield d
    d.close()


class TestRealSenseCamera(CameraContract):
    @pytest.fixture
    def rig(self, device):
        cam = RealSenseCamera(device=device.dev).connect()
        yield Rig(None, cam, cam.clock, None)
        cam.disconnect()


def test_frames_are_metric_colour_registered_and_track_the_block(device, sim_frame):
    frame, pixel, truth = sim_frame
    with RealSenseCamera(device=device.dev) as cam:
        f = cam.latest()
        assert (f.intrinsics.fx, f.intrinsics.cx) == (525.0, W / 2)  # the colour stream's
        np.testing.assert_array_equal(f.rgb, frame.rgb)
        # rs.align splats every depth pixel over the colour pixels its corners project to, so
        # even with identical optics a few pixels at depth edges take a neighbour's value.
        known = (frame.depth > 0) & (f.depth > 0)
        assert known.sum() > 0.95 * (frame.depth > 0).sum()
        close = np.abs(f.depth[known] - frame.depth[known]) <= UNITS / 2 + 1e-6
        assert close.mean() > 0.95
        obs = Tracker(0.04).seed(f, *pixel)
        assert obs.ok and np.linalg.norm(obs.position - truth) < 0.02


def test_depth_is_reprojected_into_the_colour_camera():
    """A plane 1.2 m away seen by a depth camera with other optics and a 5 cm baseline comes
    out at 1.2 m in the colour image, shifted by the disparity of the baseline."""
    rgb = np.zeros((H, W, 3), np.uint8)
    depth = np.full((H, W), 1.2, np.float32)
    depth[:, 400:] = 0.0  # unknown to the right of column 400 in the depth image
    dev = SoftwareD400(rgb, depth, depth_fx=580.0, color_fx=525.0, baseline=0.05)
    try:
        with RealSenseCamera(device=dev.dev) as cam:
            z = cam.latest().depth
    finally:
        dev.close()
    valid = z[z > 0]
    np.testing.assert_allclose(valid, 1.2, atol=0.002)
    # Column 400 of the depth camera lands at 320 + (80 / 580 * 1.2 + 0.05) / 1.2 * 525 in
    # the colour image: the edge of the known region moved by the optics and the baseline.
    edge = 320 + (80 / 580 * 1.2 + 0.05) / 1.2 * 525
    cols = np.flatnonzero(z[H // 2] > 0)
    assert abs(cols.max() - edge) < 3


def test_no_device_is_a_clear_error():
    ctx = rs.context()
    if len(ctx.query_devices()):
        pytest.skip("a real RealSense is plugged in")
    from server.robot.base import DriverError

    with pytest.raises(DriverError, match="RealSense"):
        RealSenseCamera().connect()
