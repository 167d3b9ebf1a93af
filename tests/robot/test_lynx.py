"""The SSC-32 driver against a simulated board behind a pseudo-terminal: the shared driver
contract (with the simulated camera), the exact bytes on the wire, and the failure modes."""

import time

import numpy as np
import pytest

from server.robot.base import DriverError
from server.robot.lynx import LynxCalibration, SSC32Arm
from tests.robot.ssc32_double import SimulatedSSC32

from .contract import ArmContract, Rig

# the SSC-32 double answers on a pseudo-terminal within the driver's reply timeout: run
# alone (`make test`'s second part), not beside the suite's learning runs
pytestmark = pytest.mark.realtime


@pytest.fixture
def board():
    with SimulatedSSC32() as b:
        yield b


class TestLynxDriver(ArmContract):
    hold_tolerance = 0.011  # QP reports 10 us steps

    @pytest.fixture
    def rig(self, board):
        arm = SSC32Arm(port=board.port, baud=9600).connect()
        yield Rig(
            arm, None, arm.clock, lambda: np.array([board.pulse(ch) / 1000 for ch in range(4)])
        )
        arm.disconnect()

    def test_move_to_ramps_without_a_jump(self, rig):  # wall-clock ramps: keep them short
        arm = rig.arm
        arm.move_to([1.5] * 4, 0.2)
        arm.move_to([1.8, 1.3, 1.7, 1.4], 0.3)
        assert np.allclose(arm.last_command, [1.8, 1.3, 1.7, 1.4])


def test_connect_asks_the_version_and_moves_say_exactly_this(board):
    arm = SSC32Arm(port=board.port).connect()
    assert arm.version == "SSC32-V2.50USB" and board.log[0] == b"VER\r"
    sent = arm.command([1.6, 1.4, 1.5, 1.5], 0.5)
    time.sleep(0.05)
    assert np.allclose(sent, [1.6, 1.4, 1.5, 1.5])
    assert board.log[-2:] == [b"#0P1600 #1P1400 #2P1500 #3P1500 T500\r", b"Q\r"]
    assert board.first_moves == [0, 1, 2, 3]  # the open-loop first move: at full speed
    arm.command([1.7, 1.4, 1.5, 1.5], 0.25)
    time.sleep(0.05)
    assert board.log[-2:] == [b"#0P1700 #1P1400 #2P1500 #3P1500 T250\r", b"Q\r"]
    assert arm.moving()
    time.sleep(0.3)
    assert not arm.moving()
    np.testing.assert_allclose(arm.pulses(), [1.7, 1.4, 1.5, 1.5])
    arm.disconnect()


def test_first_command_stays_near_the_parked_pose_and_limits_hold(board):
    arm = SSC32Arm(port=board.port).connect()
    sent = arm.command([2.25, 0.75, 2.25, 0.75], 1.0)  # far from rest: clamped to one step
    np.testing.assert_allclose(sent, 1.5 + np.array([1, -1, 1, -1]) * arm.limits.max_step)
    with pytest.raises(ValueError):
        arm.command([1.5, 1.5, float("nan"), 1.5], 0.5)
    arm.disconnect()


def test_a_reconnect_starts_from_the_pulses_the_board_holds(board):
    arm = SSC32Arm(port=board.port).connect()
    np.testing.assert_allclose(arm.last_command, arm.rest_pose())  # fresh board: parked
    arm.move_to([1.9, 1.2, 1.7, 1.4], 0.3)
    arm.disconnect()
    time.sleep(0.05)
    again = SSC32Arm(port=board.port).connect()  # a restarted service, the board powered
    np.testing.assert_allclose(again.last_command, [1.9, 1.2, 1.7, 1.4], atol=0.011)
    sent = again.command([2.25, 1.2, 1.7, 1.4], 0.2)  # one step from where it is, not rest
    np.testing.assert_allclose(sent, [1.9 + again.limits.max_step, 1.2, 1.7, 1.4], atol=0.011)
    again.disconnect()


def test_calibration_maps_channels_offsets_and_directions(board):
    cal = LynxCalibration(
        channels=(3, 2, 1, 0), centre_offsets_us=(10, 0, -20, 0), directions=(1, -1, 1, 1)
    )
    arm = SSC32Arm(port=board.port, calibration=cal).connect()
    arm.command([1.6, 1.6, 1.5, 1.4], 0.1)
    time.sleep(0.05)
    assert board.log[-2] == b"#0P1400 #1P1480 #2P1400 #3P1610 T100\r"
    time.sleep(0.1)
    np.testing.assert_allclose(arm.pulses(), [1.6, 1.6, 1.5, 1.4], atol=0.011)


def test_estop_holds_the_pulses(board):
    arm = SSC32Arm(port=board.port).connect()
    arm.command([1.7, 1.3, 1.5, 1.5], 0.02)
    time.sleep(0.1)
    arm.command([1.4, 1.6, 1.5, 1.5], 2.0)
    time.sleep(0.3)
    arm.estop()
    assert board.log[-5:] == [
        b"STOP 0\r",
        b"STOP 1\r",
        b"STOP 2\r",
        b"STOP 3\r",
        b"QP 0 QP 1 QP 2 QP 3\r",
    ]
    held = [board.pulse(ch) for ch in range(4)]
    time.sleep(0.3)
    assert [board.pulse(ch) for ch in range(4)] == held and held[0] > 0  # powered, not limp
    assert 1.4 < arm.last_command[0] < 1.7


def test_clear_errors(board, tmp_path):
    with pytest.raises(DriverError, match="cannot open"):
        SSC32Arm(port=str(tmp_path / "ttyNOPE")).connect()
    board.garble = True
    with pytest.raises(DriverError, match="baud"):
        SSC32Arm(port=board.port, baud=115200).connect()
    board.garble = False
    arm = SSC32Arm(port=board.port).connect()
    board.drop = True
    with pytest.raises(DriverError, match="stopped answering"):
        arm.pulses()


@pytest.mark.parametrize("how", ["cable pulled", "board silent"])
def test_a_board_that_stops_answering_ends_the_trial_incomplete(board, sim, how):
    """The trial is kept, marked incomplete, with what was recorded before the failure: a
    pulled cable fails the next write, a board that lost power the ``Q`` after the move."""
    from server.robot.config import EpisodeSettings
    from server.robot.episode import run_trial
    from server.robot.tracker import Tracker

    arm = SSC32Arm(port=board.port).connect()
    tracker = Tracker(0.04)
    tracker.seed(sim.camera.latest(), *sim.block_pixel())
    calls = []

    def policy(x):
        calls.append(x)
        if len(calls) == 3:
            board.drop = True
            if how == "cable pulled":
                arm.serial.close()
        return arm.last_command

    ep = EpisodeSettings(ramp=0.2, observe=0.05, rate=20.0, settle=0.05)
    rec = run_trial(arm, sim.camera, arm.clock, tracker, arm.rest_pose(), ep, policy)
    assert not rec.complete and any("driver" in line for line in rec.lost)
    assert len(rec.controls) == 2 and len(rec.states) == 3


@pytest.mark.parametrize(
    "bad",
    [
        {"centre_offsets_us": (0, 101, 0, 0)},
        {"directions": (1, 0, 1, 1)},
        {"channels": (0, 1, 2, 2)},
        {"gripper_channel": 3},
        {"rest_ms": (1.5, 1.5, 2.5, 1.5)},
    ],
)
def test_calibration_refuses_what_the_board_cannot_do(bad):
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        LynxCalibration(**bad)
