"""Policies with exact moments: linear ``u = A x + b`` and the RBF policy (the original ``congp``),
both optionally squashed by the sine saturation ``u = c + h (9 sin v + sin 3v) / 8`` into
per-control ranges ``[u_min, u_max]`` (c the centre, h the half range).

With ``u_min = -maxU, u_max = maxU`` the squashed linear policy is the original code's
``conCat(@conlin, @gSat)``. A policy is a value: its parameters are a dict of arrays, and
``with_params`` returns a new policy. The pure jax parts (``raw_moments``, ``raw_point``) are
static functions so that compiled trajectory code is shared by every policy of a kind.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar, TypeAlias

import jax
import jax.numpy as jnp
import numpy as np

from . import _jax  # float64, and the compiler options of every jit
from .arrays import Array, ArrayLike, Params
from .moments import MMArrays, gp_moments, sin_saturation

Moments: TypeAlias = tuple[Array, Array, Array]
RawMoments: TypeAlias = Callable[[Params, Array, Array], Moments]
RawPoint: TypeAlias = Callable[[Params, Array], Array]
OutputMap: TypeAlias = tuple[Array, Array]  # (E (U, W), e (U,)): u = E w + e
# (centre, half range) of the saturation and the fixed output map (None: u = w)
Bounds: TypeAlias = tuple[Array, Array, OutputMap | None]

RBF_NOISE_STD = 0.01  # congp: a GP with signal std 1 and noise std 0.01


def saturate(v: Array, center: Array, halfrange: Array) -> Array:
    """``center + halfrange * (9 sin v + sin 3v) / 8``: maps R onto [center - h, center + h]."""
    return center + halfrange * (9 * jnp.sin(v) + jnp.sin(3 * v)) / 8


def policy_moments(
    raw_moments: RawMoments, squash: bool, params: Params, bounds: Bounds, m: Array, s: Array
) -> Moments:
    """Moments of u at x ~ N(m, s): M (U), S (U, U), C = cov[x, u] (D, U)."""
    M, S, C = raw_moments(params, m, s)
    if squash:
        M, S, r = sin_saturation(M, S, bounds[0], bounds[1])
        C = C * r[None, :]
    if bounds[2] is None:
        return M, S, C
    E, e = bounds[2]  # an affine map: exact moments
    return E @ M + e, E @ S @ E.T, C @ E.T


def policy_point(
    raw_point: RawPoint, squash: bool, params: Params, bounds: Bounds, x: Array
) -> Array:
    w = raw_point(params, x)
    w = saturate(w, bounds[0], bounds[1]) if squash else w
    if bounds[2] is None:
        return w
    E, e = bounds[2]
    return E @ w + e


class Policy:
    """Common part of the policies: bounds, squashing, numpy-facing moments and evaluation.

    ``output_map = (E, e)`` (optional): the controls are ``u = E w + e``, w the policy's W
    (squashed) outputs and E (U, W) fixed, so that the controls keep to an affine subspace
    (a wrist that follows the other joints); ``u_min``, ``u_max`` bound w."""

    kind: ClassVar[str]
    param_names: ClassVar[tuple[str, ...]]

    def __init__(
        self,
        params: Mapping[str, ArrayLike],
        control_dim: int,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
        output_map: tuple[ArrayLike, ArrayLike] | None = None,
    ):
        self.params: dict[str, np.ndarray] = {
            k: np.asarray(params[k], dtype=float) for k in self.param_names
        }
        if (u_min is None) != (u_max is None):
            raise ValueError("give both u_min and u_max, or neither")
        self.u_min: np.ndarray | None = None
        self.u_max: np.ndarray | None = None
        if u_min is not None and u_max is not None:
            self.u_min = np.broadcast_to(np.asarray(u_min, float), (control_dim,)).copy()
            self.u_max = np.broadcast_to(np.asarray(u_max, float), (control_dim,)).copy()
            if np.any(self.u_max <= self.u_min):
                raise ValueError("u_max must exceed u_min")
        self.free_dim = control_dim  # W, the outputs before the map
        self.output_map: tuple[np.ndarray, np.ndarray] | None = None
        if output_map is not None:
            E = np.atleast_2d(np.asarray(output_map[0], float))
            e = np.asarray(output_map[1], float).reshape(len(E))
            if E.shape[1] != control_dim:
                raise ValueError(f"the output map takes {E.shape[1]} outputs, not {control_dim}")
            self.output_map = (E, e)
        self.control_dim = control_dim if self.output_map is None else len(E)

    @property
    def squashed(self) -> bool:
        return self.u_min is not None

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
        """(centre, half range) of the saturation, (0, 1) when not squashed (unused then), and
        the output map."""
        if self.u_min is None or self.u_max is None:
            return np.zeros(self.free_dim), np.ones(self.free_dim), self.output_map
        return (self.u_max + self.u_min) / 2, (self.u_max - self.u_min) / 2, self.output_map

    def with_params(self, params: Mapping[str, ArrayLike]) -> Policy:
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.params = {
            k: np.asarray(params[k], dtype=float).reshape(self.params[k].shape)
            for k in self.param_names
        }
        return new

    def perturbed(self, rng: np.random.Generator, scale: float = 0.5) -> Policy:
        """A copy with N(0, scale^2) added to every parameter (restarts of the policy search)."""
        return self.with_params(
            {k: v + scale * rng.standard_normal(v.shape) for k, v in self.params.items()}
        )

    def moments(self, m: ArrayLike, s: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact moments of u for x ~ N(m, s): mean (U), covariance (U, U), cov[x, u] (D, U)."""
        m = np.asarray(m, float).reshape(-1)
        s = np.asarray(s, float).reshape(len(m), len(m))
        out = _moments_jit(
            type(self).raw_moments, self.squashed, self.jax_params(), self.bounds, m, s
        )
        M, S, C = (np.asarray(a) for a in out)
        return M, S, C

    def __call__(self, x: ArrayLike) -> np.ndarray:
        """The control at state x (D,) or at a batch of states (N, D)."""
        x = np.asarray(x, float)
        u = np.asarray(
            _points_jit(
                type(self).raw_point,
                self.squashed,
                self.jax_params(),
                self.bounds,
                np.atleast_2d(x),
            )
        )
        return u[0] if x.ndim == 1 else u

    def saturation(self, x: ArrayLike) -> np.ndarray:
        """How far each squashed output at the state x (D,) is from its range's centre, in
        half ranges: 0 at the centre, 1 at a limit (before the output map; zeros unsquashed).
        Near 1 the squashing's gradient vanishes: ``sat'(v) = 0`` at ``v = +-pi/2``."""
        if not self.squashed:
            return np.zeros(self.free_dim)
        centre, half, _ = self.bounds
        w = _points_jit(
            type(self).raw_point,
            True,
            self.jax_params(),
            (centre, half, None),
            np.atleast_2d(np.asarray(x, float)),
        )
        return np.abs(np.asarray(w)[0] - centre) / half

    def jax_params(self) -> Params:
        return {k: jnp.asarray(v) for k, v in self.params.items()}

    def to_dict(self) -> dict[str, Any]:
        """Everything needed to rebuild the policy (see ``policy_from_dict``)."""
        return {
            "kind": self.kind,
            "u_min": self.u_min,
            "u_max": self.u_max,
            "control_dim": self.free_dim,
            "map_E": None if self.output_map is None else self.output_map[0],
            "map_e": None if self.output_map is None else self.output_map[1],
            **self.params,
        }

    @staticmethod
    def raw_moments(params: Params, m: Array, s: Array) -> Moments:
        """Moments of the unsquashed output v at x ~ N(m, s): M, S, cov[x, v] (pure jax)."""
        raise NotImplementedError

    @staticmethod
    def raw_point(params: Params, x: Array) -> Array:
        """The unsquashed output v at the state x (pure jax)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        shapes = {k: v.shape for k, v in self.params.items()}
        return f"{type(self).__name__}({shapes}, squashed={self.squashed})"


_moments_jit = _jax.jit(policy_moments, static_argnums=(0, 1))
_points_jit = _jax.jit(
    jax.vmap(policy_point, in_axes=(None, None, None, None, 0)), static_argnums=(0, 1)
)


class LinearPolicy(Policy):
    """``u = A x + b`` (A is U x D), squashed into [u_min, u_max] when bounds are given."""

    kind = "linear"
    param_names = ("A", "b")

    def __init__(
        self,
        A: ArrayLike,
        b: ArrayLike,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
        output_map: tuple[ArrayLike, ArrayLike] | None = None,
    ):
        A = np.atleast_2d(np.asarray(A, float))
        b = np.asarray(b, float).reshape(A.shape[0])
        super().__init__({"A": A, "b": b}, A.shape[0], u_min, u_max, output_map)

    @classmethod
    def zeros(
        cls,
        state_dim: int,
        control_dim: int,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
    ) -> LinearPolicy:
        """The paper's initialisation psi = 0 (the centre of the control range)."""
        return cls(np.zeros((control_dim, state_dim)), np.zeros(control_dim), u_min, u_max)

    @property
    def A(self) -> np.ndarray:
        return self.params["A"]

    @property
    def b(self) -> np.ndarray:
        return self.params["b"]

    @staticmethod
    def raw_moments(params: Params, m: Array, s: Array) -> Moments:
        A, b = params["A"], params["b"]
        return A @ m + b, A @ s @ A.T, s @ A.T

    @staticmethod
    def raw_point(params: Params, x: Array) -> Array:
        return params["A"] @ x + params["b"]


class RBFPolicy(Policy):
    """The mean of a GP (signal std 1, noise std 0.01) with learnable basis inputs ``centres``
    (N, D), ``targets`` (N, U) and log length-scales ``log_ell`` (D, U), one GP per control."""

    kind = "rbf"
    param_names = ("centres", "targets", "log_ell")

    def __init__(
        self,
        centres: ArrayLike,
        targets: ArrayLike,
        log_ell: ArrayLike | None = None,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
        output_map: tuple[ArrayLike, ArrayLike] | None = None,
    ):
        centres = np.atleast_2d(np.asarray(centres, float))
        targets = np.asarray(targets, float).reshape(len(centres), -1)
        if log_ell is None:
            log_ell = np.zeros((centres.shape[1], targets.shape[1]))
        log_ell = np.asarray(log_ell, float).reshape(centres.shape[1], targets.shape[1])
        super().__init__(
            {"centres": centres, "targets": targets, "log_ell": log_ell},
            targets.shape[1],
            u_min,
            u_max,
            output_map,
        )

    @classmethod
    def random(
        cls,
        m0: ArrayLike,
        S0: ArrayLike,
        n_basis: int,
        control_dim: int,
        rng: np.random.Generator,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
    ) -> RBFPolicy:
        """The original code's start: centres drawn from p(x0), targets 0.1 N(0, 1), and
        length-scales the initial state std."""
        m0 = np.asarray(m0, float)
        centres = rng.multivariate_normal(m0, np.asarray(S0, float), size=n_basis)
        ell = np.sqrt(np.maximum(np.diag(S0), 1e-12))
        log_ell = np.repeat(np.log(ell)[:, None], control_dim, 1)
        return cls(
            centres, 0.1 * rng.standard_normal((n_basis, control_dim)), log_ell, u_min, u_max
        )

    @classmethod
    def holding(
        cls,
        v: ArrayLike,
        centres: ArrayLike,
        ell: ArrayLike,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
        output_map: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> RBFPolicy:
        """Every basis function's target is ``v`` (W,), the unsquashed output to hold, with
        length-scales ``ell`` (D,) for every control: among the ``centres`` (N, D) the GP mean
        interpolates the constant ``v``, not exactly (the noise std 0.01 and the gaps between
        centres: about 1% of the range where they are spread less than a length-scale), and
        farther than a few length-scales from them it falls back to 0."""
        centres = np.atleast_2d(np.asarray(centres, float))
        v = np.asarray(v, float).reshape(-1)
        log_ell = np.repeat(np.log(np.asarray(ell, float).reshape(-1, 1)), len(v), 1)
        targets = np.tile(v, (len(centres), 1))
        return cls(centres, targets, log_ell, u_min, u_max, output_map)

    def perturbed(self, rng: np.random.Generator, scale: float = 0.5) -> Policy:
        """A copy for a restart: N(0, scale^2) added to the targets (unsquashed outputs, as a
        linear policy's b), the centres moved by N(0, (scale ell)^2) in their own
        length-scales (the geometric mean over the controls), the length-scales kept. Adding
        N(0, scale^2) metres to a centre, as to a linear policy's A, would throw it out of
        the workspace."""
        ell = np.exp(self.params["log_ell"].mean(1))
        centres = self.params["centres"]
        targets = self.params["targets"]
        return self.with_params(
            {
                "centres": centres + scale * ell * rng.standard_normal(centres.shape),
                "targets": targets + scale * rng.standard_normal(targets.shape),
                "log_ell": self.params["log_ell"],
            }
        )

    @staticmethod
    def _mm_arrays(params: Params) -> MMArrays:
        X, Y, lell = params["centres"], params["targets"], params["log_ell"]
        n, U = Y.shape
        lh = jnp.concatenate([lell, jnp.zeros((1, U)), jnp.full((1, U), np.log(RBF_NOISE_STD))])
        Xs = X[None] / jnp.exp(lell.T)[:, None, :]  # (U, n, D)
        sq = jnp.sum((Xs[:, :, None, :] - Xs[:, None, :, :]) ** 2, -1)
        K = jnp.exp(-sq / 2) + RBF_NOISE_STD**2 * jnp.eye(n)
        beta = jax.vmap(lambda K, y: jnp.linalg.solve(K, y), in_axes=(0, 1), out_axes=1)(K, Y)
        return MMArrays(X, beta, jnp.zeros((U, n, n)), lh)

    @staticmethod
    def raw_moments(params: Params, m: Array, s: Array) -> Moments:
        return gp_moments(RBFPolicy._mm_arrays(params), m, s, model_variance=False)

    @staticmethod
    def raw_point(params: Params, x: Array) -> Array:
        M, _, _ = gp_moments(RBFPolicy._mm_arrays(params), x, jnp.zeros((len(x), len(x))), False)
        return M


POLICY_KINDS: dict[str, type[Policy]] = {"linear": LinearPolicy, "rbf": RBFPolicy}


def policy_from_dict(d: dict[str, Any]) -> Policy:
    """Inverse of ``Policy.to_dict``."""
    cls = POLICY_KINDS[str(d["kind"])]
    policy = object.__new__(cls)
    Policy.__init__(
        policy,
        {k: d[k] for k in cls.param_names},
        int(d["control_dim"]),
        d.get("u_min"),
        d.get("u_max"),
        None if d.get("map_E") is None else (d["map_E"], d["map_e"]),
    )
    return policy
