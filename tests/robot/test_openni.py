"""The OpenNI2 backend without a device: its conversions (the device's fields of view to a
pinhole model, depth buffers to metres) and a clear error when the library or the device is
missing. With a device, or a recorded ``.oni`` file (OpenNI2 plays it back as a device), the
camera contract runs the same way as for the other cameras."""

import math

import numpy as np
import pytest

from server.robot.base import DriverError
from server.robot.cameras import OpenNI2Camera, fov_intrinsics, open_camera, openni_depth_m


def test_fields_of_view_give_the_kinect_focal_length():
    # The Kinect's colour camera reports 62.0 x 48.6 degrees at 640 x 480: f close to 525 px.
    K = fov_intrinsics(640, 480, math.radians(62.0), math.radians(48.6))
    assert abs(K.fx - 532.6) < 1 and abs(K.fy - 532.6) < 1.5
    assert (K.cx, K.cy) == (319.5, 239.5)
    assert abs(2 * math.atan(320 / K.fx) - math.radians(62.0)) < 1e-12  # edge to edge


def test_depth_buffers_become_metres_with_zero_unknown():
    raw = np.array([[0, 1000], [1234, 65535]], np.uint16)
    np.testing.assert_allclose(
        openni_depth_m(raw.tobytes(), 2, 2), [[0, 1], [1.234, 65.535]], rtol=1e-6
    )
    np.testing.assert_allclose(
        openni_depth_m(raw.tobytes(), 2, 2, millimetres=False),
        [[0, 0.1], [0.1234, 6.5535]],
        rtol=1e-6,
    )
    assert openni_depth_m(raw.tobytes(), 2, 2).dtype == np.float32


def test_a_missing_library_or_device_is_a_clear_error(tmp_path):
    with pytest.raises(DriverError, match="OpenNI2"):
        OpenNI2Camera(library_dir=str(tmp_path)).connect()


def test_camera_specs():
    assert isinstance(open_camera("openni:/tmp/x.oni"), OpenNI2Camera)
    assert open_camera("openni:/tmp/x.oni").uri == "/tmp/x.oni"
    with pytest.raises(ValueError, match="unknown camera"):
        open_camera("kinect")
