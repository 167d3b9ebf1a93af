"""The saturating cost with Gaussian obstacle penalties (RSS 2011, Eq. 14, plus the constant 1):

``c(x) = 1 - (1/K) sum_k exp(-|x - z|^2 / (2 sigma_k^2)) + sum_j nu_j exp(-1/2 (x-mu_j)^T
Sigma_j^-1 (x-mu_j))``

with widths ``sigma_k`` (the paper: b/4, b/2, b, 2b for block edge length b), and its expected
value under a Gaussian state in closed form.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple, TypeAlias

import jax
import jax.numpy as jnp
import numpy as np

from . import _jax  # float64, and the compiler options of every jit
from .arrays import Array, ArrayLike
from .moments import gaussian_bump_expectation

#: A Gaussian obstacle penalty: centre (D,), covariance (D, D) and weight nu.
Obstacle: TypeAlias = tuple[ArrayLike, ArrayLike, float]


class CostArrays(NamedTuple):
    target: Array  # (D,)
    widths: Array  # (K,)
    obs_centres: Array  # (J, D)
    obs_covs: Array  # (J, D, D)
    obs_weights: Array  # (J,)


def block_widths(edge: float) -> np.ndarray:
    """The paper's scale mixture for block edge length b: b/4, b/2, b, 2b."""
    return edge * np.array([0.25, 0.5, 1.0, 2.0])


def start_covariance(edge: float, dim: int = 3) -> np.ndarray:
    """Sigma_0 of the paper: diagonal, its 95% interval (+-2 sigma) one block edge b wide, so
    sigma_0 = b / 4 per axis (our reading of "the 95%-confidence bounds being the edge length
    b"; RSS 2011, Sec. V)."""
    return (edge / 4) ** 2 * np.eye(dim)


def expected_cost(c: CostArrays, m: Array, s: Array) -> Array:
    """E[c(x)] for x ~ N(m, s) (pure jax)."""
    D = m.shape[0]
    eye = jnp.eye(D)
    per_width = jax.vmap(gaussian_bump_expectation, in_axes=(None, None, None, 0))
    per_obstacle = jax.vmap(gaussian_bump_expectation, in_axes=(None, None, 0, 0))
    target = jnp.mean(per_width(m, s, c.target, c.widths[:, None, None] ** 2 * eye))
    if c.obs_centres.shape[0] == 0:
        return 1.0 - target
    obstacles = per_obstacle(m, s, c.obs_centres, c.obs_covs)
    return 1.0 - target + jnp.sum(c.obs_weights * obstacles)


def point_cost(c: CostArrays, x: Array) -> Array:
    """c(x) at one state (pure jax)."""
    d = x - c.target
    target = jnp.mean(jnp.exp(-0.5 * (d @ d) / c.widths**2))
    if c.obs_centres.shape[0] == 0:
        return 1.0 - target
    do = x - c.obs_centres
    q = jnp.einsum("jd,jd->j", do, jnp.linalg.solve(c.obs_covs, do[..., None])[..., 0])
    return 1.0 - target + jnp.sum(c.obs_weights * jnp.exp(-0.5 * q))


_expected_jit = _jax.jit(expected_cost)
_point_jit = _jax.jit(jax.vmap(point_cost, in_axes=(None, 0)))


class Cost:
    """``Cost(target, widths, obstacles=[(centre, cov, weight), ...])``."""

    def __init__(self, target: ArrayLike, widths: ArrayLike, obstacles: Iterable[Obstacle] = ()):
        self.target = np.asarray(target, float).reshape(-1)
        self.widths = np.atleast_1d(np.asarray(widths, float))
        if np.any(self.widths <= 0):
            raise ValueError("cost widths must be positive")
        D = len(self.target)
        self.obstacles = [
            (np.asarray(c, float).reshape(D), np.asarray(S, float).reshape(D, D), float(w))
            for c, S, w in obstacles
        ]
        self.arrays = CostArrays(
            jnp.asarray(self.target),
            jnp.asarray(self.widths),
            jnp.asarray(np.array([o[0] for o in self.obstacles]).reshape(-1, D)),
            jnp.asarray(np.array([o[1] for o in self.obstacles]).reshape(-1, D, D)),
            jnp.asarray(np.array([o[2] for o in self.obstacles], dtype=float)),
        )

    def expected(self, m: ArrayLike, s: ArrayLike) -> float:
        """E[c(x)] for x ~ N(m, s), in closed form."""
        m = np.asarray(m, float).reshape(-1)
        return float(_expected_jit(self.arrays, m, np.asarray(s, float).reshape(len(m), len(m))))

    def __call__(self, x: ArrayLike) -> np.ndarray | float:
        """c(x) at a state (D,) or at a batch (N, D) (for observed trajectories, cost fields)."""
        x = np.asarray(x, float)
        out = np.asarray(_point_jit(self.arrays, np.atleast_2d(x)))
        return float(out[0]) if x.ndim == 1 else out

    def with_target(self, target: ArrayLike) -> Cost:
        return Cost(target, self.widths, self.obstacles)

    def to_dict(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "widths": self.widths,
            "obstacles": [(c.tolist(), S.tolist(), w) for c, S, w in self.obstacles],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Cost:
        return cls(d["target"], d["widths"], d.get("obstacles", ()))

    def __repr__(self) -> str:
        return (
            f"Cost(target={np.round(self.target, 4).tolist()}, "
            f"widths={self.widths.tolist()}, obstacles={len(self.obstacles)})"
        )
