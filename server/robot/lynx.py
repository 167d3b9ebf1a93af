"""The real arm: a Lynxmotion AL5D on an SSC-32 / SSC-32U board over pyserial, behind the same
contract as the simulation (server/robot/base.py).

The board is open loop and knows no servo position at power-up; its first move to a channel
ignores the duration and goes at full speed. The driver therefore assumes the arm is parked at
the rest pose (all learned servos at their centre) and clamps the first command to within one
maximum step of it, so ``move_to`` approaches the start pose in small steps from there; a
board that has driven the servos since power-up reports their pulses, and the driver starts
from those instead. After every move the driver asks ``Q``, so a silent board is an error. Stop and
e-stop send ``STOP`` and read back where the servos are: the pulses stay on, the arm holds.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, model_validator

from . import ssc32
from .base import Arm, DriverError, WallClock
from .config import ServoLimits

Channel = Annotated[int, Field(ge=0, le=31)]  # the SSC-32's 32 channels
Offset = Annotated[int, Field(ge=-100, le=100)]  # us: the board's centre offset range
Direction = Literal[-1, 1]
PulseMs = Annotated[float, Field(ge=0.75, le=2.25)]


class LynxCalibration(BaseModel):
    """Per-arm calibration (a JSON file per arm, edited through the API, never by prompts)."""

    model_config = ConfigDict(extra="forbid")
    channels: tuple[Channel, Channel, Channel, Channel] = Field(
        (0, 1, 2, 3), description="board channels of base yaw, shoulder, elbow, wrist"
    )
    centre_offsets_us: tuple[Offset, Offset, Offset, Offset] = Field(
        (0, 0, 0, 0), description="added to each pulse width, -100..100 us"
    )
    directions: tuple[Direction, Direction, Direction, Direction] = Field(
        (1, 1, 1, 1), description="-1 mirrors a servo's pulse around 1.5 ms"
    )
    gripper_channel: Channel = 4
    gripper_open_ms: PulseMs = 1.0
    gripper_closed_ms: PulseMs = 2.0
    rest_ms: tuple[PulseMs, PulseMs, PulseMs, PulseMs] = Field(
        (1.5, 1.5, 1.5, 1.5), description="where the arm is parked at power-up (ms)"
    )

    @model_validator(mode="after")
    def _channels(self) -> LynxCalibration:
        chans = (*self.channels, self.gripper_channel)
        if len(set(chans)) != len(chans):
            raise ValueError("the five channels are distinct")
        return self

    @classmethod
    def load(cls, path: str | Path | None) -> LynxCalibration:
        return cls() if path is None else cls.model_validate_json(Path(path).read_text())

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.model_dump(), indent=2))


class SSC32Arm(Arm):
    def __init__(
        self,
        port: str = "/dev/ttyUSB0",
        baud: int = 9600,
        calibration: LynxCalibration | None = None,
        limits: ServoLimits | None = None,
        timeout: float = 0.5,
    ):
        super().__init__(limits)
        self.port, self.baud, self.timeout = port, baud, timeout
        self.calibration = calibration or LynxCalibration()
        self.clock = WallClock()
        self.serial: Any = None  # a serial.Serial while connected (pyserial has no types)
        self.version = ""

    # -- the wire ------------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        try:
            self._port.write(data)
            self._port.flush()
        except Exception as e:  # serial.SerialException and OSError alike
            raise DriverError(f"SSC-32 on {self.port}: write failed: {e}") from e

    def _read(self, n: int | None = None, until: bytes | None = None) -> bytes:
        try:
            data = self._port.read_until(until) if until else self._port.read(n)
        except Exception as e:
            raise DriverError(f"SSC-32 on {self.port}: read failed: {e}") from e
        return bytes(data)

    @property
    def _port(self) -> Any:
        if self.serial is None:
            raise DriverError(f"the SSC-32 on {self.port} is not connected")
        return self.serial

    def _pulses_us(self, pulses_ms: ArrayLike) -> dict[int, int]:
        c = self.calibration
        out = {}
        for i, u in enumerate(np.asarray(pulses_ms, float)):
            us = 1500 + c.directions[i] * (1000 * u - 1500) + c.centre_offsets_us[i]
            out[c.channels[i]] = int(round(us))
        return out

    def _ms(self, us: int, i: int) -> float:
        c = self.calibration
        return 1.5 + (us - c.centre_offsets_us[i] - 1500) / 1000 / c.directions[i]

    # -- the contract --------------------------------------------------------------------------
    def _connect(self) -> None:
        import serial

        try:
            self.serial = serial.Serial(self.port, self.baud, timeout=self.timeout)
        except (serial.SerialException, OSError) as e:
            raise DriverError(f"cannot open the SSC-32 port {self.port}: {e}") from e
        self.serial.reset_input_buffer()
        self._write(b"VER\r")
        answer = self._read(until=b"\r")
        text = answer.rstrip(b"\r")
        if (
            not answer.endswith(b"\r")
            or not text
            or not text.isascii()
            or not all(32 <= b < 127 for b in text)
        ):
            self.serial.close()
            raise DriverError(
                f"no valid VER answer from {self.port} at {self.baud} baud "
                f"(got {answer!r}): wrong port or baud rate? (the SSC-32U "
                "defaults to 9600; 38400 and 115200 are settable; no auto-baud)"
            )
        self.version = text.decode()
        # Open loop: a board fresh from power-up knows no position (QP answers 0) and moves a
        # channel's first time at full speed, so the arm is assumed parked at the rest pose and
        # the first command is clamped to within one step of it. A board that has driven the
        # servos since (a restarted service) still holds their pulses: start from those.
        raw = self._qp()
        self.last_command = (
            np.clip(
                [self._ms(10 * b, i) for i, b in enumerate(raw)],
                self.limits.u_min,
                self.limits.u_max,
            )
            if len(raw) == len(self.calibration.channels) and all(raw)
            else self.rest_pose()
        )

    def _disconnect(self) -> None:
        if self.serial is not None:
            self.serial.close()
            self.serial = None

    def rest_pose(self) -> np.ndarray:
        return np.asarray(self.calibration.rest_ms, float)

    def _send(self, pulses: np.ndarray, duration: float) -> None:
        """The group move, then ``Q``: the board never answers a move, so a board that went
        away (or lost power) is only noticed by asking; a byte each way costs ~2 ms at 9600."""
        self._write(ssc32.group_move(self._pulses_us(pulses), int(round(1000 * duration))))
        self.moving()

    def command(self, pulses_ms: ArrayLike, duration_s: float) -> np.ndarray:
        """Four pulse widths (ms) over ``duration_s``; returns what was sent (clamped)."""
        return self.send(pulses_ms, duration_s)

    def _gripper(self, open_: bool) -> None:
        c = self.calibration
        pw = c.gripper_open_ms if open_ else c.gripper_closed_ms
        self._write(ssc32.group_move({c.gripper_channel: int(round(1000 * pw))}, 500))

    def _qp(self) -> bytes:
        """``QP`` of the four servos: one byte each, pulse width / 10, 0 if never driven."""
        self._port.reset_input_buffer()
        self._write(ssc32.query_pulses(self.calibration.channels))
        return self._read(len(self.calibration.channels))

    def pulses(self) -> np.ndarray:
        """Where the board has the four servos now (``QP``), in ms."""
        chans = self.calibration.channels
        data = self._qp()
        if len(data) != len(chans):
            raise DriverError(
                f"the SSC-32 on {self.port} stopped answering (QP gave "
                f"{len(data)} of {len(chans)} bytes)"
            )
        return np.array([self._ms(10 * b, i) for i, b in enumerate(data)])

    def moving(self) -> bool:
        self._port.reset_input_buffer()
        self._write(b"Q\r")
        data = self._read(1)
        if not data:
            raise DriverError(f"the SSC-32 on {self.port} stopped answering (no reply to Q)")
        if data not in (b".", b"+"):
            raise DriverError(f"the SSC-32 on {self.port} gave {data!r} to Q")
        return data == b"+"

    def _hold(self) -> np.ndarray | None:
        self._write(ssc32.stop(self.calibration.channels))
        time.sleep(0.02)
        try:
            here = self.pulses()
        except DriverError:
            return self.last_command  # the pulses stay where they were sent last
        return np.clip(here, self.limits.u_min, self.limits.u_max)
