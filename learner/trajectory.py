"""Long-term prediction by cascaded moment matching and the objective J (PILCO's propagate).

From ``p(x_{t-1}) = N(m, s)``: the policy's moments give the joint Gaussian of (x, u); moment
matching through the GP gives f = x_t - x_{t-1}; then ``m_t = m + M_f`` and
``S_t = s + S_f + cov[x, f] + cov[x, f]^T``, where ``cov[x, f]`` is the first D rows of
``cov[(x, u), f]`` and so includes the path through u. ``J = sum_{t=1..T} E[c(x_t, u_{t-1})]``:
the control that led to x_t enters only a cost with costed control coordinates (``cost.py``),
through ``cov[x_t, u_{t-1}] = cov[x, u] + cov[u, f]^T``. A cost with path points also charges
its obstacle penalties along the move x_{t-1} -> x_t, through ``cov[x_{t-1}, x_t] = s +
cov[x, f]`` (``cost.expected_path_penalty``), in the cost of step t. A cost with
``exploration`` b adds ``b sum_t target_spread(x_t)`` to the search's objective only.

The compiled functions are module-level and take the model, policy parameters and cost as
arguments, so jax compiles once per (policy kind, data-size bucket, horizon) and reuses it.
Time is a ``lax.scan``: compile time does not grow with the horizon.

With a ``StepLimit`` the prediction also does what the arm's driver does with the policy's
output: it moves every servo at most ``max_step`` from the last command sent. The state of the
rollout is then z = (x, p), p the last command sent (``start`` at x_0, no spread); per step the
policy's output u has ``cov[z, u] = cov[z, x] s^-1 cov[x, u]`` (exact for the linear policy,
the original code's rule for an augmented state), the wanted change d = u - p is cut by
``moments.clip_moments`` and the command sent is ``p + clip(d)``. The GP then predicts from
(x, sent command): a model learned on the commands as sent. The costed control coordinates
see the command sent.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from typing import NamedTuple, TypeAlias

import jax
import jax.numpy as jnp
import numpy as np

from . import _jax  # float64, and the compiler options of every jit
from .arrays import Array, ArrayLike, Params
from .cost import Cost, CostArrays, expected_cost, expected_path_penalty, target_spread
from .gp import GP
from .moments import MMArrays, clip_moments, gp_moments
from .policies import Bounds, Moments, Policy, RawMoments, policy_moments

Spec: TypeAlias = tuple[tuple[str, tuple[int, ...]], ...]  # ((name, shape), ...) of a policy


#: m_t, S_t, mu, Su, cov[x_t, u_{t-1}], cov[x_{t-1}, x_t]
Step: TypeAlias = tuple[Array, Array, Array, Array, Array, Array]


class StepLimit(NamedTuple):
    """The driver's cut of every command to ``max_step`` from the last one (see the module
    docstring): ``start`` (U,) is the command held at x_0, ``max_step`` (U,) the largest change
    per command. A jax pytree: a rollout with one compiles apart from one without."""

    start: Array
    max_step: Array

    @classmethod
    def of(cls, start: ArrayLike, max_step: ArrayLike) -> StepLimit:
        u0 = np.asarray(start, float).reshape(-1)
        return cls(jnp.asarray(u0), jnp.asarray(np.broadcast_to(max_step, u0.shape), float))


def propagate(
    raw_moments: RawMoments,
    squash: bool,
    params: Params,
    bounds: Bounds,
    model: MMArrays,
    m: Array,
    s: Array,
) -> Step:
    """One step ``p(x_{t-1}) -> p(x_t)`` (pure jax), with the moments of the control u_{t-1},
    ``cov[x_t, u_{t-1}]`` and ``cov[x_{t-1}, x_t]``."""
    Mu, Su, Cxu = policy_moments(raw_moments, squash, params, bounds, m, s)
    m1, S1, C1u, Cxx1 = _through_gp(model, m, s, Mu, Su, Cxu)
    return m1, S1, Mu, Su, C1u, Cxx1


def _through_gp(
    model: MMArrays, m: Array, s: Array, Mu: Array, Su: Array, Cxu: Array
) -> tuple[Array, Array, Array, Array]:
    """``p(x_t)`` from the joint Gaussian of (x_{t-1}, u_{t-1}) by moment matching through the
    GP (f = x_t - x_{t-1}); also ``cov[x_t, u_{t-1}]`` and ``cov[x_{t-1}, x_t]``."""
    D = m.shape[0]
    mj = jnp.concatenate([m, Mu])
    Sj = jnp.block([[s, Cxu], [Cxu.T, Su]])
    Mf, Sf, Cjf = gp_moments(model, mj, Sj)
    Cxf = Cjf[:D]
    S1 = s + Sf + Cxf + Cxf.T
    return m + Mf, (S1 + S1.T) / 2, Cxu + Cjf[D:].T, s + Cxf


def propagate_cut(
    raw_moments: RawMoments,
    squash: bool,
    params: Params,
    bounds: Bounds,
    model: MMArrays,
    max_step: Array,
    mz: Array,
    sz: Array,
) -> tuple[Array, Array, Step]:
    """One step ``p(z_{t-1}) -> p(z_t)`` of the rollout with the driver's cut, z = (x, p) the
    state and the last command sent (module docstring); also the step in x alone, as
    ``propagate`` gives it, with the command sent as u_{t-1}."""
    U = max_step.shape[0]
    D = mz.shape[0] - U
    m, s = mz[:D], sz[:D, :D]
    Mu, Su, Cxu = policy_moments(raw_moments, squash, params, bounds, m, s)
    Czu = sz[:, :D] @ jnp.linalg.solve(s, Cxu)  # cov[z, u]; rows :D are Cxu
    Czd = Czu - sz[:, D:]  # cov[z, d], d = u - p
    Sd = Su - Czu[D:] - Czu[D:].T + sz[D:, D:]
    Mc, Sc, r = clip_moments(Mu - mz[D:], Sd, max_step)
    Czc = Czd * r[None, :]
    Ms = mz[D:] + Mc  # the command sent, p + clip(d)
    Czs = sz[:, D:] + Czc
    Ss = sz[D:, D:] + Czc[D:] + Czc[D:].T + Sc
    Ss = (Ss + Ss.T) / 2
    m1, S1, C1s, Cxx1 = _through_gp(model, m, s, Ms, Ss, Czs[:D])  # C1s: cov[x_t, sent]
    mz1 = jnp.concatenate([m1, Ms])
    sz1 = jnp.block([[S1, C1s], [C1s.T, Ss]])
    return mz1, sz1, (m1, S1, Ms, Ss, C1s, Cxx1)


def rollout(
    raw_moments: RawMoments,
    squash: bool,
    params: Params,
    bounds: Bounds,
    model: MMArrays,
    m0: Array,
    S0: Array,
    horizon: int,
    cut: StepLimit | None = None,
) -> Step:
    """Means (T, D) and covariances (T, D, D) of x_1..x_T, and per step the moments of the
    control u_{t-1}, ``cov[x_t, u_{t-1}]`` and ``cov[x_{t-1}, x_t]`` (pure jax); with ``cut``,
    the driver's cut predicted and u_{t-1} the command sent."""
    if cut is not None:
        D, U = m0.shape[0], cut.start.shape[0]
        mz0 = jnp.concatenate([m0, cut.start])
        sz0 = jnp.zeros((D + U, D + U)).at[:D, :D].set(S0)

        def step_cut(carry: tuple[Array, Array], _: None) -> tuple[tuple[Array, Array], Step]:
            mz, sz, out = propagate_cut(
                raw_moments, squash, params, bounds, model, cut.max_step, *carry
            )
            return (mz, sz), out

        _, out = jax.lax.scan(step_cut, (mz0, sz0), None, length=horizon)
        return out

    def step(carry: tuple[Array, Array], _: None) -> tuple[tuple[Array, Array], Step]:
        nxt = propagate(raw_moments, squash, params, bounds, model, *carry)
        return nxt[:2], nxt

    _, out = jax.lax.scan(step, (m0, S0), None, length=horizon)
    return out


_state_costs = jax.vmap(expected_cost, in_axes=(None, 0, 0, 0, 0, 0))
_path_costs = jax.vmap(expected_path_penalty, in_axes=(None, 0, 0, 0, 0, 0))
_spreads = jax.vmap(target_spread, in_axes=(None, 0, 0, 0, 0, 0))


def _costs(
    cost: CostArrays, m0: Array, S0: Array, steps: Step, noise: Array | None = None
) -> Array:
    """E[c] of each step t = 1..T: the state's cost and, with path points, the penalties along
    the move from x_{t-1}; with ``noise`` (D,) those of the observed states (pure jax)."""
    ms, Ss, mu, su, cxu, cprev = steps
    if noise is not None:
        Ss = Ss + jnp.diag(noise)
    out = _state_costs(cost, ms, Ss, mu, su, cxu)
    if cost.path.shape[0] == 0 or cost.obs_centres.shape[0] == 0:
        return out
    m_prev = jnp.concatenate([m0[None], ms[:-1]])
    S_prev = jnp.concatenate([(S0 if noise is None else S0 + jnp.diag(noise))[None], Ss[:-1]])
    return out + _path_costs(cost, m_prev, S_prev, ms, Ss, cprev)


def unflatten(flat: Array, spec: Spec) -> Params:
    """Split a flat parameter vector into the named arrays of ``spec = ((name, shape), ...)``."""
    out: Params = {}
    i = 0
    for name, shape in spec:
        size = int(np.prod(shape))
        out[name] = flat[i : i + size].reshape(shape)
        i += size
    return out


def flatten(params: Mapping[str, ArrayLike], spec: Spec) -> np.ndarray:
    return np.concatenate([np.asarray(params[name], float).ravel() for name, _ in spec])


def param_spec(policy: Policy) -> Spec:
    return tuple((k, policy.params[k].shape) for k in policy.param_names)


def _objective(
    raw_moments: RawMoments,
    squash: bool,
    spec: Spec,
    horizon: int,
    flat: Array,
    bounds: Bounds,
    model: MMArrays,
    cost: CostArrays,
    m0: Array,
    S0: Array,
    cut: StepLimit | None = None,
) -> Array:
    """J, plus b times the target terms' spread with an exploring cost (``cost.exploration``)."""
    params = unflatten(flat, spec)
    steps = rollout(raw_moments, squash, params, bounds, model, m0, S0, horizon, cut)
    J = jnp.sum(_costs(cost, m0, S0, steps))
    if cost.exploration.shape[0] == 0:
        return J
    ms, Ss, mu, su, cxu, _ = steps
    return J + cost.exploration[0] * jnp.sum(_spreads(cost, ms, Ss, mu, su, cxu))


_rollout_jit = _jax.jit(rollout, static_argnums=(0, 1, 7))
objective_and_grad = _jax.jit(
    jax.value_and_grad(_objective, argnums=4), static_argnums=(0, 1, 2, 3)
)


@partial(_jax.jit, static_argnums=(0, 1, 7))
def _rollout_costs(
    raw_moments: RawMoments,
    squash: bool,
    params: Params,
    bounds: Bounds,
    model: MMArrays,
    m0: Array,
    S0: Array,
    horizon: int,
    cost: CostArrays,
    noise: Array,
    cut: StepLimit | None,
) -> Moments:
    steps = rollout(raw_moments, squash, params, bounds, model, m0, S0, horizon, cut)
    return steps[0], steps[1], _costs(cost, m0, S0, steps, noise)


def _check(gp: GP, policy: Policy, m0: ArrayLike) -> tuple[np.ndarray, int]:
    m = np.asarray(m0, float).reshape(-1)
    D = len(m)
    if gp.output_dim != D or gp.input_dim != D + policy.control_dim:
        raise ValueError(
            f"the GP must map (state, control) of dimension {D + policy.control_dim}"
            f" to {D} state differences; it maps {gp.input_dim} to {gp.output_dim}"
        )
    return m, D


def predict_trajectory(
    gp: GP,
    policy: Policy,
    m0: ArrayLike,
    S0: ArrayLike,
    horizon: int,
    cut: StepLimit | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted state distributions p(x_1), ..., p(x_T): means (T, D), covariances (T, D, D);
    ``cut``: with the driver's cut of the commands predicted."""
    m, D = _check(gp, policy, m0)
    ms, Ss, *_ = _rollout_jit(
        type(policy).raw_moments,
        policy.squashed,
        policy.jax_params(),
        policy.bounds,
        gp.mm_arrays(),
        m,
        np.asarray(S0, float).reshape(D, D),
        int(horizon),
        cut,
    )
    return np.asarray(ms), np.asarray(Ss)


def predict_costs(
    gp: GP,
    policy: Policy,
    cost: Cost,
    m0: ArrayLike,
    S0: ArrayLike,
    horizon: int,
    noise: ArrayLike | None = None,
    cut: StepLimit | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Means, covariances and expected costs E[c(x_t, u_{t-1})] (T,) of the predicted
    trajectory; with ``noise`` (D,), a variance, the costs are those of the observed state
    ``x_t + eps``, ``eps ~ N(0, diag(noise))`` (what a trial's tracked states are scored on);
    ``cut``: with the driver's cut of the commands predicted."""
    m, D = _check(gp, policy, m0)
    ms, Ss, cs = _rollout_costs(
        type(policy).raw_moments,
        policy.squashed,
        policy.jax_params(),
        policy.bounds,
        gp.mm_arrays(),
        m,
        np.asarray(S0, float).reshape(D, D),
        int(horizon),
        cost.arrays,
        np.zeros(D) if noise is None else np.asarray(noise, float).reshape(D),
        cut,
    )
    return np.asarray(ms), np.asarray(Ss), np.asarray(cs)


def expected_return(
    gp: GP,
    policy: Policy,
    cost: Cost,
    m0: ArrayLike,
    S0: ArrayLike,
    horizon: int,
    cut: StepLimit | None = None,
) -> float:
    """J(psi) = sum_{t=1..T} E[c(x_t, u_{t-1})] (the initial state is not costed)."""
    return float(np.sum(predict_costs(gp, policy, cost, m0, S0, horizon, cut=cut)[2]))
