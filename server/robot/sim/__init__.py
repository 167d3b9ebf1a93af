"""The MuJoCo simulation of the paper's setup: ``SimRobot`` bundles the world, its arm driver
and its camera, and knows the ground truth the learner never sees."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported; osmesa is the fallback

import numpy as np  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from ..base import Arm, Clock, Frame  # noqa: E402
from ..config import RigSettings  # noqa: E402
from .camera import SimCamera  # noqa: E402
from .world import SimWorld, tower_top  # noqa: E402


class SimClock(Clock):
    """The simulation's clock: sleeping advances the physics."""

    def __init__(self, world: SimWorld):
        self.world = world

    def now(self) -> float:
        return self.world.time

    def sleep_until(self, t: float) -> None:
        self.world.advance_to(t)


class SimArm(Arm):
    def __init__(self, world: SimWorld):
        super().__init__(world.settings.limits)
        self.world = world
        self.clock = SimClock(world)

    def _connect(self) -> None:
        self.last_command = None

    def _disconnect(self) -> None:
        self.world.hold()

    def _send(self, pulses: np.ndarray, duration: float) -> None:
        self.world.command(pulses, duration)

    def _gripper(self, open_: bool) -> None:
        if open_:
            self.world.release()
        else:  # the operator puts the block between the fingers
            self.world.grip()

    def _hold(self) -> np.ndarray:
        return np.clip(self.world.hold(), self.limits.u_min, self.limits.u_max)


class SimRobot:
    """World, arm, camera and clock of one simulated task (a tower of ``n_tower`` blocks)."""

    ground_truth = True

    def __init__(self, settings: RigSettings | None = None, n_tower: int = 1, seed: int = 0):
        self.world = SimWorld(settings, n_tower, seed)
        self.settings = self.world.settings
        self.arm = SimArm(self.world)
        self.camera = SimCamera(self.world)
        self.clock = self.arm.clock

    def __enter__(self) -> SimRobot:
        self.arm.connect()
        self.camera.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.camera.disconnect()
        self.arm.disconnect()

    # -- ground truth (the learner never sees it) ----------------------------------------------
    def true_state(self, frame: Frame | None = None) -> np.ndarray:
        """The block's true centre in the camera frame (the learner's state space), now or
        when ``frame`` was captured."""
        cap = self.world.capture(frame.index) if frame is not None else None
        if frame is not None and cap is None:
            raise KeyError(f"frame {frame.index} is no longer in the simulation's memory")
        return self.world.to_camera(cap.block if cap is not None else self.world.block_centre())

    def target_state(self) -> np.ndarray:
        """Where the block's centre sits when it rests on the tower top, camera frame."""
        tx, ty = self.settings.tower.position
        z = tower_top(self.settings, self.world.n_tower) + self.settings.block.edge / 2
        return self.world.to_camera([tx, ty, z])

    def collisions_since(self, t: float) -> int:
        """Collisions (contact onsets) of the arm or the held block with the tower since ``t``."""
        return sum(1 for c in self.world.collisions if c >= t)

    def deposit_success(self) -> bool:
        return self.world.deposit_success()

    def block_tilt(self) -> float:
        """The block's tilt from level now (degrees)."""
        return self.world.block_tilt()

    def rebuild_tower(self) -> None:
        """Stack the tower as built (the operator does it before every trial)."""
        self.world.rebuild_tower()

    def tower_displaced(self) -> bool:
        """A tower block moved by more than 3 mm or 3 degrees since the tower was rebuilt."""
        return self.world.tower_displaced()

    def place_block(self, position: ArrayLike) -> None:
        """Put the released block at ``position`` (arm frame), upright and at rest: the
        operator's hand (on the tower's top to measure the target)."""
        self.world.place_block(position)

    def to_camera(self, p_world: ArrayLike) -> np.ndarray:
        """Arm-frame points in the camera frame (the learner's state space)."""
        return self.world.to_camera(p_world)

    def block_pixel(self, frame: Frame | None = None) -> tuple[int, int]:
        """Where the block's centre is in ``frame`` (default: the latest frame), as if the
        operator clicked it there."""
        frame = frame if frame is not None else self.camera.latest()
        u, v = self.camera.intrinsics.project(self.true_state(frame))
        return int(round(u)), int(round(v))
