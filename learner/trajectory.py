"""Long-term prediction by cascaded moment matching and the objective J (PILCO's propagate).

From ``p(x_{t-1}) = N(m, s)``: the policy's moments give the joint Gaussian of (x, u); moment
matching through the GP gives f = x_t - x_{t-1}; then ``m_t = m + M_f`` and
``S_t = s + S_f + cov[x, f] + cov[x, f]^T``, where ``cov[x, f]`` is the first D rows of
``cov[(x, u), f]`` and so includes the path through u. ``J = sum_{t=1..T} E[c(x_t)]``.

The compiled functions are module-level and take the model, policy parameters and cost as
arguments, so jax compiles once per (policy kind, data-size bucket, horizon) and reuses it.
Time is a ``lax.scan``: compile time does not grow with the horizon.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import _jax  # float64, and the compiler options of every jit
from .cost import Cost, expected_cost
from .gp import GP
from .moments import gp_moments
from .policies import Policy, policy_moments


def propagate(raw_moments, squash, params, bounds, model, m, s):
    """One step ``p(x_{t-1}) -> p(x_t)`` (pure jax)."""
    D = m.shape[0]
    Mu, Su, Cxu = policy_moments(raw_moments, squash, params, bounds, m, s)
    mj = jnp.concatenate([m, Mu])
    Sj = jnp.block([[s, Cxu], [Cxu.T, Su]])
    Mf, Sf, Cjf = gp_moments(model, mj, Sj)
    Cxf = Cjf[:D]
    S1 = s + Sf + Cxf + Cxf.T
    return m + Mf, (S1 + S1.T) / 2


def rollout(raw_moments, squash, params, bounds, model, m0, S0, horizon: int):
    """Means (T, D) and covariances (T, D, D) of x_1..x_T (pure jax)."""

    def step(carry, _):
        nxt = propagate(raw_moments, squash, params, bounds, model, *carry)
        return nxt, nxt

    _, (ms, Ss) = jax.lax.scan(step, (m0, S0), None, length=horizon)
    return ms, Ss


def unflatten(flat, spec):
    """Split a flat parameter vector into the named arrays of ``spec = ((name, shape), ...)``."""
    out, i = {}, 0
    for name, shape in spec:
        size = int(np.prod(shape))
        out[name] = flat[i : i + size].reshape(shape)
        i += size
    return out


def flatten(params: dict, spec) -> np.ndarray:
    return np.concatenate([np.asarray(params[name], float).ravel() for name, _ in spec])


def param_spec(policy: Policy):
    return tuple((k, policy.params[k].shape) for k in policy.param_names)


def _objective(raw_moments, squash, spec, horizon, flat, bounds, model, cost, m0, S0):
    ms, Ss = rollout(raw_moments, squash, unflatten(flat, spec), bounds, model, m0, S0, horizon)
    return jnp.sum(jax.vmap(expected_cost, in_axes=(None, 0, 0))(cost, ms, Ss))


_rollout_jit = _jax.jit(rollout, static_argnums=(0, 1, 7))
objective_and_grad = _jax.jit(
    jax.value_and_grad(_objective, argnums=4), static_argnums=(0, 1, 2, 3)
)


@partial(_jax.jit, static_argnums=(0, 1, 7))
def _rollout_costs(raw_moments, squash, params, bounds, model, m0, S0, horizon, cost):
    ms, Ss = rollout(raw_moments, squash, params, bounds, model, m0, S0, horizon)
    return ms, Ss, jax.vmap(expected_cost, in_axes=(None, 0, 0))(cost, ms, Ss)


def _check(gp: GP, policy: Policy, m0) -> tuple[np.ndarray, int]:
    m0 = np.asarray(m0, float).reshape(-1)
    D = len(m0)
    if gp.output_dim != D or gp.input_dim != D + policy.control_dim:
        raise ValueError(
            f"the GP must map (state, control) of dimension {D + policy.control_dim}"
            f" to {D} state differences; it maps {gp.input_dim} to {gp.output_dim}"
        )
    return m0, D


def predict_trajectory(gp: GP, policy: Policy, m0, S0, horizon: int):
    """Predicted state distributions p(x_1), ..., p(x_T): means (T, D), covariances (T, D, D)."""
    m0, D = _check(gp, policy, m0)
    ms, Ss = _rollout_jit(
        type(policy).raw_moments,
        policy.squashed,
        policy.jax_params(),
        policy.bounds,
        gp.mm_arrays(),
        m0,
        np.asarray(S0, float).reshape(D, D),
        int(horizon),
    )
    return np.asarray(ms), np.asarray(Ss)


def predict_costs(gp: GP, policy: Policy, cost: Cost, m0, S0, horizon: int):
    """Means, covariances and expected costs E[c(x_t)] (T,) of the predicted trajectory."""
    m0, D = _check(gp, policy, m0)
    ms, Ss, cs = _rollout_costs(
        type(policy).raw_moments,
        policy.squashed,
        policy.jax_params(),
        policy.bounds,
        gp.mm_arrays(),
        m0,
        np.asarray(S0, float).reshape(D, D),
        int(horizon),
        cost.arrays,
    )
    return np.asarray(ms), np.asarray(Ss), np.asarray(cs)


def expected_return(gp: GP, policy: Policy, cost: Cost, m0, S0, horizon: int) -> float:
    """J(psi) = sum_{t=1..T} E[c(x_t)] (the initial state is not costed)."""
    return float(np.sum(predict_costs(gp, policy, cost, m0, S0, horizon)[2]))
