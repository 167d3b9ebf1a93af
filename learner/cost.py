"""The saturating cost with Gaussian obstacle penalties (RSS 2011, Eq. 14, plus the constant 1):

``c(x) = 1 - (1/K) sum_k exp(-|x - z|^2 / (2 sigma_k^2)) + sum_j nu_j exp(-1/2 (x-mu_j)^T
Sigma_j^-1 (x-mu_j))``

with widths ``sigma_k`` (the paper: b/4, b/2, b, 2b for block edge length b), and its expected
value under a Gaussian state in closed form.

Optionally the target term also sees coordinates of the control that led to the state,
``y = P u + q`` with target 0: ``|x - z|^2`` becomes ``|x - z|^2 + |P u + q|^2``. On the arm,
y is the held block's tilt, a linear function of the servo pulses (the pitch of the hand is the
sum of the shoulder, elbow and wrist angles), so the cost can ask for a level block without a
new state. Under the joint Gaussian of (x_t, u_{t-1}) that the rollout predicts, ``(x, y)`` is
Gaussian too and the expectation stays closed-form (``expected_cost``).

Optionally the obstacle penalties are also charged along the move between two states, at
fractions ``lambda`` of it (``path``): ``x(lambda) = (1 - lambda) x_{t-1} + lambda x_t``. At 2 Hz a
move of the arm is one straight line in the pulses (the SSC-32's group move), so the states
alone can jump over a tower corner that the move clips. A step's penalty is then the mean over
the move's L points and its end, ``(1/(L+1)) (sum_i pen(x(lambda_i)) + pen(x_t))``, a quadrature
of the penalty's time average over the move: a block at rest costs what it costs at the states
only, whatever L (a sum would make it pay L+1 times the paper's penalty, and hover above a
target on the tower). The move's term is what it adds to the state's cost,
``(1/(L+1)) sum_i (pen(x(lambda_i)) - pen(x_t))``, negative where the state is nearer an obstacle
than the move. Under the rollout's joint Gaussian of (x_{t-1}, x_t), x(lambda) is Gaussian too
(``expected_path_penalty``). Without ``path`` the penalties are the paper's, at the states only.

Optionally the policy search is optimistic where the model is unsure (``exploration`` b < 0,
the original code's ``cost.expl``): each target width's term adds b times its standard
deviation, ``(1/K) sum_k (E[1 - g_k] + b std[g_k])`` with ``g_k = exp(-|y - z|^2 / (2
sigma_k^2))`` (``target_spread``; the original's ``loss_cp`` adds ``b sqrt(s2)`` per width).
``E[g_k^2]`` is the same bump at half the squared width, so the variance stays closed-form.
Only the search's objective sees it (``trajectory``); predicted costs stay E[c].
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
    ctrl_map: Array  # (K, U): costed coordinates y = P u + q of the control (K = 0: none)
    ctrl_offset: Array  # (K,)
    path: Array  # (L,) fractions of each move where the penalties are charged too (L = 0: none)
    exploration: Array  # (0,): none; (1,): b, times the target terms' std in the objective


def block_widths(edge: float) -> np.ndarray:
    """The paper's scale mixture for block edge length b: b/4, b/2, b, 2b."""
    return edge * np.array([0.25, 0.5, 1.0, 2.0])


def start_covariance(edge: float, dim: int = 3) -> np.ndarray:
    """Sigma_0 of the paper: diagonal, its 95% interval (+-2 sigma) one block edge b wide, so
    sigma_0 = b / 4 per axis (our reading of "the 95%-confidence bounds being the edge length
    b"; RSS 2011, Sec. V)."""
    return (edge / 4) ** 2 * np.eye(dim)


def _joint(
    c: CostArrays, m: Array, s: Array, mu: Array, su: Array, cxu: Array
) -> tuple[Array, Array, Array]:
    """Mean and covariance of (x, y = P u + q) and the target (z, 0), from x ~ N(m, s),
    u ~ N(mu, su), cov[x, u] = cxu."""
    P = c.ctrl_map
    my = P @ mu + c.ctrl_offset
    cxy = cxu @ P.T
    S = jnp.block([[s, cxy], [cxy.T, P @ su @ P.T]])
    return (
        jnp.concatenate([m, my]),
        (S + S.T) / 2,
        jnp.concatenate([c.target, jnp.zeros(P.shape[0])]),
    )


_per_width = jax.vmap(gaussian_bump_expectation, in_axes=(None, None, None, 0))


def _target_bumps(
    c: CostArrays,
    m: Array,
    s: Array,
    mu: Array | None,
    su: Array | None,
    cxu: Array | None,
    scale: float = 1.0,
) -> Array:
    """E[g_k^(1/scale)] (K,) of the target terms ``g_k = exp(-|y - z|^2 / (2 sigma_k^2))``:
    each width's bump at ``scale`` times its squared width (0.5: E[g_k^2])."""
    if c.ctrl_map.shape[0] == 0:
        mt, st, zt = m, s, c.target
    else:
        assert mu is not None and su is not None and cxu is not None
        mt, st, zt = _joint(c, m, s, mu, su, cxu)
    eye = jnp.eye(mt.shape[0])
    return _per_width(mt, st, zt, scale * c.widths[:, None, None] ** 2 * eye)


def expected_cost(
    c: CostArrays,
    m: Array,
    s: Array,
    mu: Array | None = None,
    su: Array | None = None,
    cxu: Array | None = None,
) -> Array:
    """E[c(x, u)] for (x, u) jointly Gaussian: x ~ N(m, s), u ~ N(mu, su), cov[x, u] = cxu
    (pure jax). Without costed control coordinates the control moments are not used."""
    per_obstacle = jax.vmap(gaussian_bump_expectation, in_axes=(None, None, 0, 0))
    target = jnp.mean(_target_bumps(c, m, s, mu, su, cxu))
    if c.obs_centres.shape[0] == 0:
        return 1.0 - target
    obstacles = per_obstacle(m, s, c.obs_centres, c.obs_covs)
    return 1.0 - target + jnp.sum(c.obs_weights * obstacles)


def target_spread(
    c: CostArrays,
    m: Array,
    s: Array,
    mu: Array | None = None,
    su: Array | None = None,
    cxu: Array | None = None,
) -> Array:
    """``(1/K) sum_k std[g_k]`` of the target terms under the same Gaussian as
    ``expected_cost`` (pure jax): ``var[g_k] = E[g_k^2] - E[g_k]^2``, 0 below 1e-12 (as the
    original code skips it there: the square root has no derivative at 0)."""
    mean = _target_bumps(c, m, s, mu, su, cxu)
    var = _target_bumps(c, m, s, mu, su, cxu, 0.5) - mean**2
    ok = var > 1e-12
    return jnp.mean(jnp.where(ok, jnp.sqrt(jnp.where(ok, var, 1.0)), 0.0))


def _interpolate(
    lam: Array, m0: Array, s0: Array, m1: Array, s1: Array, c01: Array
) -> tuple[Array, Array]:
    """Mean and covariance of (1 - lam) x0 + lam x1 for jointly Gaussian x0, x1 with
    cov[x0, x1] = c01."""
    a, b = 1.0 - lam, lam
    S = a * a * s0 + b * b * s1 + a * b * (c01 + c01.T)
    return a * m0 + b * m1, (S + S.T) / 2


def expected_path_penalty(
    c: CostArrays, m0: Array, s0: Array, m1: Array, s1: Array, c01: Array
) -> Array:
    """What the move x0 -> x1 adds to the cost of x1: ``(1/(L+1)) sum_i (E[pen(x(lambda_i))] -
    E[pen(x1)])`` over the L fractions ``c.path``, ``x(lambda) = (1 - lambda) x0 + lambda x1``,
    for jointly Gaussian x0 ~ N(m0, s0), x1 ~ N(m1, s1) with cov[x0, x1] = c01 (pure jax), so
    that the step's penalty is the mean over the move's points and its end. Zero without path
    points or obstacles, and for a block at rest."""
    if c.path.shape[0] == 0 or c.obs_centres.shape[0] == 0:
        return jnp.zeros(())
    per_obstacle = jax.vmap(gaussian_bump_expectation, in_axes=(None, None, 0, 0))

    def at(lam: Array) -> Array:
        m, s = _interpolate(lam, m0, s0, m1, s1, c01)
        return jnp.sum(c.obs_weights * per_obstacle(m, s, c.obs_centres, c.obs_covs))

    L = c.path.shape[0]
    return (jnp.sum(jax.vmap(at)(c.path)) - L * at(jnp.ones(()))) / (L + 1)


def _penalties_at(c: CostArrays, x: Array) -> Array:
    do = x - c.obs_centres
    q = jnp.einsum("jd,jd->j", do, jnp.linalg.solve(c.obs_covs, do[..., None])[..., 0])
    return jnp.sum(c.obs_weights * jnp.exp(-0.5 * q))


def point_path_penalty(c: CostArrays, x0: Array, x1: Array) -> Array:
    """What the straight move x0 -> x1 adds to the cost of x1 (``expected_path_penalty`` at
    points): ``(1/(L+1)) sum_i (pen(x(lambda_i)) - pen(x1))``."""
    if c.path.shape[0] == 0 or c.obs_centres.shape[0] == 0:
        return jnp.zeros(())
    L = c.path.shape[0]
    on_path = jax.vmap(lambda lam: _penalties_at(c, (1 - lam) * x0 + lam * x1))(c.path)
    return (jnp.sum(on_path) - L * _penalties_at(c, x1)) / (L + 1)


def point_cost(c: CostArrays, x: Array, u: Array) -> Array:
    """c(x, u) at one state and the control that led to it (pure jax)."""
    d = x - c.target
    y = c.ctrl_map @ u + c.ctrl_offset
    target = jnp.mean(jnp.exp(-0.5 * (d @ d + y @ y) / c.widths**2))
    if c.obs_centres.shape[0] == 0:
        return 1.0 - target
    return 1.0 - target + _penalties_at(c, x)


_expected_jit = _jax.jit(expected_cost)
_point_jit = _jax.jit(jax.vmap(point_cost, in_axes=(None, 0, 0)))
_path_jit = _jax.jit(jax.vmap(point_path_penalty, in_axes=(None, 0, 0)))


class Cost:
    """``Cost(target, widths, obstacles=[(centre, cov, weight), ...], controls=(P, q),
    path=(1/3, 2/3), exploration=0.0)``; ``controls``: the costed coordinates ``y = P u + q``
    of the control (target 0); ``path``: the fractions of each move where the obstacle
    penalties are charged too, a step's penalty being their mean with the state's
    (``expected_path_penalty``; empty: at the states only, as the paper); ``exploration``:
    b of the search's optimism, ``target_spread`` (0: none, as the paper)."""

    def __init__(
        self,
        target: ArrayLike,
        widths: ArrayLike,
        obstacles: Iterable[Obstacle] = (),
        controls: tuple[ArrayLike, ArrayLike] | None = None,
        path: ArrayLike = (),
        exploration: float = 0.0,
    ):
        self.target = np.asarray(target, float).reshape(-1)
        self.widths = np.atleast_1d(np.asarray(widths, float))
        if np.any(self.widths <= 0):
            raise ValueError("cost widths must be positive")
        D = len(self.target)
        self.obstacles = [
            (np.asarray(c, float).reshape(D), np.asarray(S, float).reshape(D, D), float(w))
            for c, S, w in obstacles
        ]
        P, q = controls if controls is not None else (np.zeros((0, 0)), np.zeros(0))
        self.ctrl_map = np.atleast_2d(np.asarray(P, float))
        self.ctrl_offset = np.asarray(q, float).reshape(len(self.ctrl_map))
        self.path = np.asarray(path, float).reshape(-1)
        if np.any((self.path <= 0) | (self.path >= 1)):
            raise ValueError("path fractions must lie strictly between 0 and 1")
        self.exploration = float(exploration)
        self.arrays = CostArrays(
            jnp.asarray(self.target),
            jnp.asarray(self.widths),
            jnp.asarray(np.array([o[0] for o in self.obstacles]).reshape(-1, D)),
            jnp.asarray(np.array([o[1] for o in self.obstacles]).reshape(-1, D, D)),
            jnp.asarray(np.array([o[2] for o in self.obstacles], dtype=float)),
            jnp.asarray(self.ctrl_map),
            jnp.asarray(self.ctrl_offset),
            jnp.asarray(self.path),
            jnp.asarray([self.exploration] if self.exploration else [], dtype=float),
        )

    @property
    def controls(self) -> tuple[np.ndarray, np.ndarray] | None:
        return None if not len(self.ctrl_map) else (self.ctrl_map, self.ctrl_offset)

    def expected(
        self,
        m: ArrayLike,
        s: ArrayLike,
        mu: ArrayLike | None = None,
        su: ArrayLike | None = None,
        cxu: ArrayLike | None = None,
    ) -> float:
        """E[c(x, u)] for jointly Gaussian (x, u) (``expected_cost``), in closed form."""
        m = np.asarray(m, float).reshape(-1)
        s = np.asarray(s, float).reshape(len(m), len(m))
        if not len(self.ctrl_map):
            return float(_expected_jit(self.arrays, m, s))
        U = self.ctrl_map.shape[1]
        mu_, su_ = np.asarray(mu, float).reshape(U), np.asarray(su, float).reshape(U, U)
        cxu_ = np.asarray(cxu, float).reshape(len(m), U)
        return float(_expected_jit(self.arrays, m, s, mu_, su_, cxu_))

    def __call__(self, x: ArrayLike, u: ArrayLike | None = None) -> np.ndarray | float:
        """c(x, u) at a state (D,) or a batch (N, D) and the controls that led there (for
        observed trajectories); without ``u`` the control coordinates are at their target
        (for cost fields over the state: the cost of a level block on the arm)."""
        x = np.asarray(x, float)
        xs = np.atleast_2d(x)
        U = self.ctrl_map.shape[1]
        if not len(self.ctrl_map):  # the state's cost alone: u is not needed
            us = np.zeros((len(xs), U))
        elif u is None:  # a u with P u + q = 0 (least squares)
            level = np.linalg.lstsq(self.ctrl_map, -self.ctrl_offset, rcond=None)[0]
            us = np.tile(level, (len(xs), 1))
        else:
            us = np.asarray(u, float).reshape(len(xs), U)
        out = np.asarray(_point_jit(self.arrays, xs, us))
        return float(out[0]) if x.ndim == 1 else out

    def path_penalties(self, states: ArrayLike) -> np.ndarray:
        """What each observed move x_{t-1} -> x_t of ``states`` (T+1, D), straight between
        the states, adds to the cost of x_t (``point_path_penalty``): (T,), 0 where either
        end is not finite."""
        x = np.asarray(states, float)
        if len(x) < 2 or not len(self.path) or not self.obstacles:
            return np.zeros(max(len(x) - 1, 0))
        ok = np.all(np.isfinite(x[:-1]), 1) & np.all(np.isfinite(x[1:]), 1)
        a, b = np.where(ok[:, None], x[:-1], 0.0), np.where(ok[:, None], x[1:], 0.0)
        return np.where(ok, np.asarray(_path_jit(self.arrays, a, b)), 0.0)

    def at_states_only(self) -> Cost:
        """This cost without the penalties along the moves: the paper's, at the states."""
        return Cost(
            self.target, self.widths, self.obstacles, self.controls, exploration=self.exploration
        )

    def with_target(self, target: ArrayLike) -> Cost:
        return Cost(target, self.widths, self.obstacles, self.controls, self.path, self.exploration)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "target": self.target,
            "widths": self.widths,
            "obstacles": [(c.tolist(), S.tolist(), w) for c, S, w in self.obstacles],
        }
        if self.controls is not None:
            out["controls"] = [self.ctrl_map.tolist(), self.ctrl_offset.tolist()]
        if len(self.path):
            out["path"] = self.path.tolist()
        if self.exploration:
            out["exploration"] = self.exploration
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Cost:
        return cls(
            d["target"],
            d["widths"],
            d.get("obstacles", ()),
            d.get("controls"),
            d.get("path", ()),
            d.get("exploration", 0.0),
        )

    def __repr__(self) -> str:
        return (
            f"Cost(target={np.round(self.target, 4).tolist()}, "
            f"widths={self.widths.tolist()}, obstacles={len(self.obstacles)}, "
            f"control coordinates={len(self.ctrl_map)}, path={self.path.tolist()}, "
            f"exploration={self.exploration})"
        )
