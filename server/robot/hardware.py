"""The rig of a session: the simulation, or the real Lynxmotion arm on an SSC-32 with a depth
camera. Both bundles have an ``arm``, a ``camera``, a ``clock`` and the ``settings`` of the
geometry; only the simulation has ground truth (``ground_truth``)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from .base import Robot
from .cameras import open_camera
from .config import Baud, Driver, RigSettings
from .lynx import LynxCalibration, SSC32Arm


class HardwareSettings(BaseModel):
    """Where the real arm and camera are (snapshotted into every real session)."""

    model_config = ConfigDict(extra="forbid")
    serial: str = Field("/dev/ttyUSB0", description="the SSC-32's serial port")
    baud: Baud = Field(
        9600, description="the board's baud rate (set by its jumpers / menu; there is no auto-baud)"
    )
    camera: str = Field(
        "openni", description="realsense[:serial], openni[:uri or file.oni] or replay:<frames.npz>"
    )
    calibration: LynxCalibration = LynxCalibration()
    max_collision_risk: float = Field(
        0.10,
        ge=0.0,
        le=1.0,
        description="a policy trial whose forecast probability of entering a tower block is "
        "above this is refused unless the request accepts the risk (server/forecast.py)",
    )


class LynxRobot:
    """The SSC-32 arm and a depth camera on the wall clock. No ground truth: distances to the
    target, collisions and deposits are not known, only what the camera tracks."""

    ground_truth = False

    def __init__(self, settings: RigSettings, hardware: HardwareSettings):
        self.settings, self.hardware = settings, hardware
        self.arm = SSC32Arm(hardware.serial, hardware.baud, hardware.calibration, settings.limits)
        self.clock = self.arm.clock
        self.camera = open_camera(hardware.camera, self.clock)

    def __enter__(self) -> LynxRobot:
        self.arm.connect()
        try:
            self.camera.connect()
        except Exception:
            self.arm.disconnect()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.camera.disconnect()
        self.arm.disconnect()


def open_robot(
    driver: Driver,
    settings: RigSettings,
    hardware: HardwareSettings | None,
    n_tower: int,
    seed: int,
) -> Robot:
    """The (not yet connected) rig of a session; use it as a context manager."""
    if driver == "sim":
        from .sim import SimRobot

        return SimRobot(settings, n_tower, seed)
    if driver == "lynx":
        return LynxRobot(settings, hardware or HardwareSettings())
    raise ValueError(f"unknown driver {driver!r}: sim or lynx")
