"""The hardware contract every driver meets (simulated now, the SSC-32 arm and real depth
cameras later), in the spirit of LeRobot's ``Robot``/``Camera``: narrow, context-managed, no
operator prompts (every operator step is a call).

- ``Arm``: four servo pulse widths (ms) and a duration per command, clamped to the servo limits
  and a maximum change per command; returns the command actually sent. The gripper opens and
  closes; ``move_to`` ramps to a pose (no jump at t = 0); ``stop`` and ``estop`` hold the pose
  (the servos stay powered: the arm never goes limp). After ``estop`` every command is refused
  until ``reset_estop``.
- ``Camera``: the latest RGB + metric depth frame with its capture time and pinhole intrinsics;
  ``latest`` never waits for a new frame.
- ``Clock``: the time base of the episode loop: the wall clock for real hardware, the
  simulation's clock (which advances the physics) for the simulator.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Protocol, Self

import numpy as np
from numpy.typing import ArrayLike

from .config import RigSettings, ServoLimits

N_SERVOS = 4


class DriverError(RuntimeError):
    """A driver refused or failed an operation (not connected, e-stopped, hardware fault)."""


class EStopped(DriverError):
    pass


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole model, pixel-index coordinates: pixel (u, v) = (fx X/Z + cx, fy Y/Z + cy)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def deproject(self, u: ArrayLike, v: ArrayLike, z: ArrayLike) -> np.ndarray:
        """Points (..., 3) in the camera frame (x right, y down, z forward; metres)."""
        u, v, z = (np.asarray(a, float) for a in (u, v, z))
        return np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], -1)

    def project(self, p: ArrayLike) -> np.ndarray:
        """Pixel coordinates (..., 2) of camera-frame points (..., 3)."""
        p = np.asarray(p, float)
        return np.stack(
            [self.fx * p[..., 0] / p[..., 2] + self.cx, self.fy * p[..., 1] / p[..., 2] + self.cy],
            -1,
        )


@dataclass(frozen=True)
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres along the optical axis; 0 where unknown
    timestamp: float  # capture time on the driver's clock (s)
    intrinsics: Intrinsics
    index: int  # frame counter: equal indices are the same frame


def clamp_command(
    requested: ArrayLike, previous: ArrayLike | None, limits: ServoLimits
) -> np.ndarray:
    """The command a driver may send: within [u_min, u_max] and at most ``max_step`` from the
    previous command on every servo. Non-finite or mis-shaped requests are refused."""
    u = np.asarray(requested, float).reshape(-1)
    if u.shape != (N_SERVOS,) or not np.all(np.isfinite(u)):
        raise ValueError(f"a command is {N_SERVOS} finite pulse widths (ms), got {requested!r}")
    u = np.clip(u, limits.u_min, limits.u_max)
    if previous is not None:
        prev = np.asarray(previous, float)
        u = np.clip(u, prev - limits.max_step, prev + limits.max_step)
    return u


def ramp(
    start: ArrayLike, goal: ArrayLike, limits: ServoLimits, duration: float
) -> list[tuple[np.ndarray, float]]:
    """Commands (pulses, duration) from ``start`` to ``goal`` that respect ``max_step`` and
    take at least ``duration`` seconds in all: a smooth ramp, no jump."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    steps = max(
        1,
        int(np.ceil(np.max(np.abs(goal - start)) / limits.max_step)),
        int(np.ceil(duration / 0.1)),
    )
    dt = max(duration / steps, limits.min_duration)
    return [(start + (goal - start) * (k / steps), dt) for k in range(1, steps + 1)]


class Clock(ABC):
    @abstractmethod
    def now(self) -> float: ...

    @abstractmethod
    def sleep_until(self, t: float) -> None: ...


class WallClock(Clock):
    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        time.sleep(max(0.0, t - time.monotonic()))


class Arm(ABC):
    """Base of arm drivers: the clamping, the e-stop latch and the context manager live here;
    drivers implement ``_connect``, ``_disconnect``, ``_send``, ``_gripper`` and ``_hold``."""

    def __init__(self, limits: ServoLimits | None = None):
        self.limits = limits or ServoLimits()
        self.last_command: np.ndarray | None = None  # what was last actually sent
        self.connected = False
        self.estopped = False
        self._lock = threading.RLock()  # stop/estop may come from another thread

    # -- lifecycle ---------------------------------------------------------------------------
    def connect(self) -> Arm:
        with self._lock:
            if not self.connected:
                self._connect()
                self.connected = True
        return self

    def disconnect(self) -> None:
        with self._lock:
            if self.connected:
                self._disconnect()
                self.connected = False

    def __enter__(self) -> Arm:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    # -- commands ----------------------------------------------------------------------------
    def send(self, pulses: ArrayLike, duration: float) -> np.ndarray:
        """Command the four servos to ``pulses`` (ms) over ``duration`` (s); returns the
        command actually sent (clamped)."""
        with self._lock:
            self._check()
            u = clamp_command(pulses, self.last_command, self.limits)
            d = float(np.clip(duration, self.limits.min_duration, self.limits.max_duration))
            self._send(u, d)
            self.last_command = u
            return u.copy()

    def move_to(self, pulses: ArrayLike, duration: float) -> np.ndarray:
        """Ramp from the last command to ``pulses`` over at least ``duration`` seconds
        (blocking on the driver's clock); returns the final command sent."""
        goal = clamp_command(pulses, None, self.limits)
        start = self.last_command if self.last_command is not None else self.rest_pose()
        u = start
        for target, dt in ramp(start, goal, self.limits, duration):
            u = self.send(target, dt)
            self.clock.sleep_until(self.clock.now() + dt)
        return u

    def open_gripper(self) -> None:
        with self._lock:
            self._check()
            self._gripper(open_=True)

    def close_gripper(self) -> None:
        with self._lock:
            self._check()
            self._gripper(open_=False)

    def stop(self) -> None:
        """Hold the current pose (powered)."""
        with self._lock:
            if self.connected:
                self.last_command = self._hold()

    def estop(self) -> None:
        """Hold the current pose and refuse every command until ``reset_estop``."""
        with self._lock:
            self.estopped = True
            self.stop()

    def reset_estop(self) -> None:
        with self._lock:
            self.estopped = False

    def _check(self) -> None:
        if not self.connected:
            raise DriverError("the arm is not connected")
        if self.estopped:
            raise EStopped("the arm is e-stopped; reset the e-stop first")

    # -- what a driver provides ----------------------------------------------------------------
    clock: Clock

    def rest_pose(self) -> np.ndarray:
        """Where the arm is assumed to be before its first command."""
        return np.full(N_SERVOS, 1.5)

    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _disconnect(self) -> None: ...

    @abstractmethod
    def _send(self, pulses: np.ndarray, duration: float) -> None: ...

    @abstractmethod
    def _gripper(self, open_: bool) -> None: ...

    @abstractmethod
    def _hold(self) -> np.ndarray | None:
        """Stop every servo where it is now; return that pose as the last command (None when
        the pose is not known: nothing was ever sent and the board cannot say)."""


class Robot(Protocol):
    """A rig: an arm, a camera and a clock, the geometry's settings, and whether it knows the
    truth. Used as a context manager (connect on enter). The simulation adds ``GroundTruth``;
    nothing outside ``server/robot/sim`` reaches into its world."""

    @property
    def arm(self) -> Arm: ...

    @property
    def camera(self) -> Camera: ...

    @property
    def clock(self) -> Clock: ...

    @property
    def settings(self) -> RigSettings: ...

    @property
    def ground_truth(self) -> bool: ...

    def __enter__(self) -> Self: ...

    def __exit__(self, *exc: object) -> None: ...


class GroundTruth(Protocol):
    """What only the simulation knows (the learner never sees it)."""

    def true_state(self, frame: Frame | None = None) -> np.ndarray: ...

    def target_state(self) -> np.ndarray: ...

    def block_pixel(self, frame: Frame | None = None) -> tuple[int, int]: ...

    def place_block(self, position: ArrayLike) -> None: ...

    def to_camera(self, p_world: ArrayLike) -> np.ndarray: ...

    def collisions_since(self, t: float) -> int: ...

    def deposit_success(self) -> bool: ...

    def rebuild_tower(self) -> None: ...

    def block_tilt(self) -> float: ...

    def tower_displaced(self) -> bool: ...


class Camera(ABC):
    def __init__(self) -> None:
        self.connected = False

    def connect(self) -> Camera:
        if not self.connected:
            self._connect()
            self.connected = True
        return self

    def disconnect(self) -> None:
        if self.connected:
            self._disconnect()
            self.connected = False

    def __enter__(self) -> Camera:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def latest(self) -> Frame:
        """The newest frame delivered so far (never waits for the next one)."""
        if not self.connected:
            raise DriverError("the camera is not connected")
        return self._latest()

    @property
    @abstractmethod
    def intrinsics(self) -> Intrinsics: ...

    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _disconnect(self) -> None: ...

    @abstractmethod
    def _latest(self) -> Frame: ...
