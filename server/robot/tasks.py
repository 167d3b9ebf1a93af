"""The paper's stacking tasks: block Bk goes on a tower of B1..B(k-1), from the start pose of
setup 1 (above the tower's top) or setup 2 (below it, so the tower is in the way).

Positions are the block centre in the arm's frame; the start pose's pulse widths come from the
inverse kinematics with the wrist pointing down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kinematics
from .config import RigSettings

#: Start position relative to the target (arm frame, m) per setup.
START_OFFSETS = {1: (-0.03, -0.06, 0.06), 2: (-0.06, -0.06, -0.05)}
#: The block whose start every block of a setup shares when the rig's ``shared_start`` names
#: the setup: from B6's start the block is above the whole tower (setup 1), from B2's below the
#: top of every tower (setup 2, beside B1, kept off the table by
#: ``RigSettings.start_clearance``).
SHARED_FROM = {1: 6, 2: 2}


@dataclass(frozen=True)
class Task:
    block: int  # k in Bk: 2..6 (B1 lies on the table)
    setup: int  # 1: start above the tower's top; 2: below it

    def __post_init__(self) -> None:
        if not 2 <= self.block <= 6:
            raise ValueError(f"block B{self.block}: the tower is B1..B6 and B1 is given")
        if self.setup not in START_OFFSETS:
            raise ValueError(f"setup {self.setup}: the paper has setups 1 and 2")

    @property
    def n_tower(self) -> int:
        return self.block - 1

    @property
    def name(self) -> str:
        return f"B{self.block}, setup {self.setup}"

    def target_position(self, settings: RigSettings) -> np.ndarray:
        """The block centre resting on the tower's top (arm frame)."""
        tx, ty = settings.tower.position
        return np.array([tx, ty, (self.n_tower + 0.5) * settings.block.edge])

    def start_position(self, settings: RigSettings) -> np.ndarray:
        """The block centre at the start pose: the setup's offset from the target, or from the
        target of the setup's ``SHARED_FROM`` block when the rig shares the setup's start."""
        block = SHARED_FROM[self.setup] if self.setup in settings.shared_start else self.block
        p = Task(block, self.setup).target_position(settings) + START_OFFSETS[self.setup]
        p[2] = max(p[2], settings.block.edge / 2 + settings.start_clearance)  # off the table
        return p

    def start_pulses(self, settings: RigSettings) -> np.ndarray:
        q = kinematics.inverse(self.start_position(settings), settings.arm)
        u = kinematics.degrees_to_pulses(q, settings.servo)
        lim = settings.limits
        if np.any(u < lim.u_min) or np.any(u > lim.u_max):
            raise ValueError(
                f"{self.name}: the start pose needs pulses {np.round(u, 3)} "
                "outside the servo limits"
            )
        return u

    def obstacles(self, settings: RigSettings) -> list[np.ndarray]:
        """Centres of the tower's blocks (arm frame): the paper's Gaussian penalties."""
        tx, ty = settings.tower.position
        e = settings.block.edge
        return [np.array([tx, ty, (j + 0.5) * e]) for j in range(self.n_tower)]
