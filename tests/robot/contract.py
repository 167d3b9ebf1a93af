"""The driver contract every arm + camera driver must pass (server/robot/base.py).

A driver's test module subclasses ``ArmContract``, ``CameraContract`` or both
(``DriverContract``) and provides a ``rig`` fixture returning ``Rig(arm, camera, clock, pose)``:
connected drivers, and ``pose()`` an independent reading of where the servos really are (the
simulation's joint angles as pulse widths; the simulated SSC-32 board's pulse widths).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from server.robot.base import Arm, Camera, Clock, DriverError, EStopped, Frame


@dataclass
class Rig:
    arm: Arm
    camera: Camera
    clock: Clock
    pose: Callable[[], np.ndarray]


class ArmContract:
    hold_tolerance = 0.05  # ms (5 deg): sway and play of a held pose; a limp arm falls far more

    def test_commands_are_clamped_and_returned(self, rig: Rig):
        lim = rig.arm.limits
        rig.arm.move_to([1.5] * 4, 0.5)
        sent = rig.arm.send([3.0, 0.1, 1.5 + 2 * lim.max_step, 1.5], 0.5)
        assert np.all(sent >= lim.u_min) and np.all(sent <= lim.u_max)
        assert np.allclose(sent, [1.5 + lim.max_step, 1.5 - lim.max_step, 1.5 + lim.max_step, 1.5])
        assert np.allclose(rig.arm.last_command, sent)

    @pytest.mark.parametrize("bad", [[1.5, 1.5, np.nan, 1.5], [1.5, 1.5, 1.5], "x"])
    def test_bad_commands_are_refused_and_change_nothing(self, rig: Rig, bad):
        before = None if rig.arm.last_command is None else rig.arm.last_command.copy()
        with pytest.raises(ValueError):
            rig.arm.send(bad, 0.5)
        if before is None:
            assert rig.arm.last_command is None
        else:
            assert np.allclose(rig.arm.last_command, before)

    def test_move_to_ramps_without_a_jump(self, rig: Rig):
        arm, lim = rig.arm, rig.arm.limits
        arm.move_to([1.5] * 4, 0.5)
        sent, original = [], arm._send

        def spy(u, d):
            sent.append(np.array(u))
            original(u, d)

        arm._send = spy
        try:
            t0 = rig.clock.now()
            arm.move_to([2.0, 1.1, 1.9, 1.2], 1.0)
        finally:
            arm._send = original
        steps = np.abs(np.diff(np.vstack([[1.5] * 4, *sent]), axis=0))
        assert len(sent) >= 3 and steps.max() <= lim.max_step + 1e-12
        assert np.allclose(sent[-1], [2.0, 1.1, 1.9, 1.2])
        assert rig.clock.now() - t0 >= 1.0 - 1e-6
        # within the servos' landing error: the simulated elbow lands a repeatable 5.7 deg off
        # at this angle (its error has a 3 deg std), plus play and sag
        assert np.allclose(rig.pose(), [2.0, 1.1, 1.9, 1.2], atol=0.1)

    def test_stop_holds_the_pose(self, rig: Rig):
        rig.arm.move_to([1.5] * 4, 0.5)
        rig.arm.send([1.8, 1.2, 1.8, 1.2], 1.0)
        rig.clock.sleep_until(rig.clock.now() + 0.3)  # mid-move
        rig.arm.stop()
        held = rig.pose()
        rig.clock.sleep_until(rig.clock.now() + 1.0)
        assert np.allclose(rig.pose(), held, atol=self.hold_tolerance)
        assert np.allclose(rig.arm.last_command, held, atol=self.hold_tolerance)

    def test_estop_holds_and_refuses_until_reset(self, rig: Rig):
        rig.arm.move_to([1.6, 1.4, 1.6, 1.4], 0.5)
        rig.arm.estop()
        held = rig.pose()
        with pytest.raises(EStopped):
            rig.arm.send([1.5] * 4, 0.5)
        with pytest.raises(EStopped):
            rig.arm.open_gripper()
        rig.clock.sleep_until(rig.clock.now() + 1.0)
        assert np.allclose(rig.pose(), held, atol=self.hold_tolerance)  # powered, not limp
        rig.arm.reset_estop()
        rig.arm.send(rig.arm.last_command, 0.5)

    def test_commands_need_a_connection(self, rig: Rig):
        rig.arm.disconnect()
        with pytest.raises(DriverError):
            rig.arm.send([1.5] * 4, 0.5)
        rig.arm.connect()
        rig.arm.send([1.5] * 4, 0.5)


class CameraContract:
    def test_camera_gives_the_latest_frame_without_waiting(self, rig: Rig):
        rig.clock.sleep_until(rig.clock.now() + 0.2)
        a = rig.camera.latest()
        b = rig.camera.latest()
        assert isinstance(a, Frame) and a.index == b.index  # no time passed: the same frame
        K = a.intrinsics
        assert a.rgb.shape == (K.height, K.width, 3) and a.rgb.dtype == np.uint8
        assert a.depth.shape == (K.height, K.width) and a.depth.dtype == np.float32
        assert a.timestamp <= rig.clock.now()
        valid = a.depth[a.depth > 0]
        assert valid.size > 0.5 * a.depth.size and 0.3 < np.median(valid) < 6.0  # metres
        rig.clock.sleep_until(rig.clock.now() + 0.2)
        c = rig.camera.latest()
        assert c.index > a.index and c.timestamp > a.timestamp

    def test_intrinsics_round_trip(self, rig: Rig):
        K = rig.camera.intrinsics
        p = K.deproject(np.array([10.0, 320.0]), np.array([20.0, 240.0]), np.array([0.8, 1.7]))
        assert np.allclose(K.project(p), [[10.0, 20.0], [320.0, 240.0]])


class DriverContract(ArmContract, CameraContract):
    """Arm and camera of one driver (the simulation has both)."""
