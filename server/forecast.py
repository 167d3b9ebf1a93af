"""The forecast of a trial before it runs, from the learner's predicted state distributions
p(x_1) .. p(x_T) (moment matching, RSS 2011 Sec. IV-A) and the tower's geometry: the distance
at T (mean and 95% interval), the predicted cost, and the probability that the held block or
the gripper's fingers enter a tower block.

How, and how exact (docs/forecast.md):

- **Where a collision is.** A tower block of edge ``e`` centred at ``c`` is entered when the
  held block's centre x is less than ``e + FINGER`` from the tower block's vertical axis and its
  height above ``c`` is within ``e - PLACEMENT`` (a cylinder around the block: two blocks touch
  side by side at ``e``, and the fingers add ``FINGER`` on the sides; the cylinder is yaw-free,
  since neither the block's nor the tower's yaw is in the state). The held block resting on
  the top block is at height ``e`` above it: a placement, outside; ``PLACEMENT`` is the
  simulator's tolerance of its placement rule (a block pressed up to 3 mm into the foam).
- **Each step.** The block moves up to 8 cm in one 0.5 s step, so a step's state alone misses
  a path that crosses a block between two states: step t is entered when the straight path
  from x_{t-1} to x_t is (``SUBSTEPS`` points on it, x_0 from p(x_0)). p_t is that probability
  under N(m_t, S_t), estimated with ``SAMPLES`` scrambled Sobol points pushed through the
  Cholesky factor of S_t (quasi Monte Carlo: a fixed point set, so the forecast is
  deterministic; error well under 1% absolute).
- **The trial.** The marginals p(x_t) do not give the joint over time, so the probability that
  some step enters is bounded: max_t p_t <= P <= min(1, sum_t p_t). The estimate reported
  couples the steps by the same standard-normal point at every step (the i-th point is one
  "trajectory" x_t = m_t + L_t z_i); it lies between the bounds and is exact when the states'
  standardised deviations are perfectly correlated over time, as they nearly are for a smooth
  rollout. ``docs/forecast.md`` checks it against what the simulator's trials did.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import norm, qmc

SAMPLES = 4096
PLACEMENT = 0.003  # m: a placement pressed this far into the top block is not a collision
SUBSTEPS = 8  # points on each step's straight path from x_{t-1} to x_t
FINGER = 0.008  # m: the fingers' reach beyond the held block's sides (sim: 4 mm gap + 4 mm)
RISKY = 0.01  # a step whose collision probability exceeds this is shown as risky


@dataclass(frozen=True)
class Tower:
    """The tower's blocks in the camera frame: their centres (n, 3), the unit vector ``up``
    (against gravity) and the block edge (m)."""

    centres: np.ndarray
    up: np.ndarray
    edge: float

    @classmethod
    def under(cls, target: ArrayLike, up: ArrayLike, edge: float, n_blocks: int) -> Tower:
        """The tower whose top carries the block at ``target``: n blocks stacked below it."""
        up = np.asarray(up, float) / np.linalg.norm(up)
        t = np.asarray(target, float)
        return cls(np.array([t - (j + 1) * edge * up for j in range(n_blocks)]), up, edge)

    def entered(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (..., 3), as the held block's centre, enters a tower block."""
        hit = np.zeros(points.shape[:-1], bool)
        radius, half_height = self.edge + FINGER, self.edge - PLACEMENT
        for c in self.centres:
            d = points - c
            height = d @ self.up
            across = np.linalg.norm(d - height[..., None] * self.up, axis=-1)
            hit |= (across < radius) & (np.abs(height) < half_height)
        return hit


@dataclass
class Forecast:
    distance_cm: float  # E ||x_T - target||
    distance_interval_cm: tuple[float, float]  # its 2.5% and 97.5% quantiles
    cost: float  # sum_t E[c(x_t)]
    collision_probability: float | None  # None: the tower's geometry is unknown
    collision_bounds: tuple[float, float] | None  # max_t p_t, min(1, sum_t p_t)
    step_collision: list[float]  # p_t, t = 1..T
    risky_steps: list[int]  # t (1-based) with p_t > RISKY

    def as_dict(self) -> dict:
        return asdict(self)


def standard_points(n: int = SAMPLES, dim: int = 3, seed: int = 0) -> np.ndarray:
    """n scrambled Sobol points mapped to N(0, I) (n, dim); fixed by ``seed``."""
    u = qmc.Sobol(dim, scramble=True, seed=seed).random(n)
    return norm.ppf(np.clip(u, 1e-12, 1 - 1e-12))


def _cholesky(S: np.ndarray) -> np.ndarray:
    S = (S + S.T) / 2
    jitter = 1e-12 * max(np.trace(S), 1e-12)
    return np.linalg.cholesky(S + jitter * np.eye(len(S)))


def trajectories(means: ArrayLike, covs: ArrayLike, z: np.ndarray) -> np.ndarray:
    """x_t^i = m_t + L_t z_i for every step t and point i: (T, n, 3)."""
    m, S = np.asarray(means, float), np.asarray(covs, float)
    return np.stack([m[t] + z @ _cholesky(S[t]).T for t in range(len(m))])


def forecast(
    means: ArrayLike,
    covs: ArrayLike,
    costs: ArrayLike,
    target: ArrayLike,
    tower: Tower | None,
    z: np.ndarray | None = None,
    start: tuple[ArrayLike, ArrayLike] | None = None,
) -> Forecast:
    """The forecast of a trial from its predicted p(x_1..x_T), E[c(x_t)] and ``start``, the
    mean and covariance of p(x_0) (without it, step 1 is its state x_1 alone)."""
    z = standard_points() if z is None else z
    x = trajectories(means, covs, z)
    d = 100 * np.linalg.norm(x[-1] - np.asarray(target, float), axis=-1)
    lo, hi = np.quantile(d, [0.025, 0.975])
    probability = bounds = None
    steps: list[float] = []
    if tower is not None and len(tower.centres):
        hit = entered_on_paths(tower, x, None if start is None else trajectories(*start, z))
        p = hit.mean(1)
        steps = [float(v) for v in p]
        probability = float(hit.any(0).mean())
        bounds = (float(p.max()), float(min(1.0, p.sum())))
    return Forecast(
        distance_cm=float(d.mean()),
        distance_interval_cm=(float(lo), float(hi)),
        cost=float(np.sum(costs)),
        collision_probability=probability,
        collision_bounds=bounds,
        step_collision=steps,
        risky_steps=[t + 1 for t, v in enumerate(steps) if v > RISKY],
    )


def entered_on_paths(tower: Tower, x: np.ndarray, x0: np.ndarray | None) -> np.ndarray:
    """(T, n): whether point i's straight path from x_{t-1} to x_t enters the tower."""
    s = np.linspace(0.0, 1.0, SUBSTEPS + 1)[1:, None, None]
    hit = np.empty(x.shape[:2], bool)
    for t in range(len(x)):
        before = x[t - 1] if t > 0 else (x0[0] if x0 is not None else x[0])
        hit[t] = tower.entered(before + s * (x[t] - before)).any(0)
    return hit
