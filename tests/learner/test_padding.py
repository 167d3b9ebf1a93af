"""Padding to size buckets changes nothing but the compiled shape, and compiled functions are
reused across data sets of one bucket."""

import jax.numpy as jnp
import numpy as np

from learner import GP, Cost, LinearPolicy, block_widths, optimize_policy, predict_trajectory
from learner.gp import _fit_objective, fit_log_hyp, neg_log_evidence, pad_rows
from learner.trajectory import flatten, objective_and_grad, param_spec


def _data(rng, n):
    X = np.hstack([0.05 * rng.standard_normal((n, 3)), 1.5 + 0.3 * rng.standard_normal((n, 4))])
    Y = 0.1 * np.tanh(X[:, 3:6] - 1.5) - 0.3 * X[:, :3] + 0.005 * rng.standard_normal((n, 3))
    return X, Y


def assert_same(a, b, tol=1e-12):
    """Equal up to summation order: max |a - b| <= tol max |b|."""
    a, b = np.asarray(a), np.asarray(b)
    assert np.max(np.abs(a - b)) <= tol * max(np.max(np.abs(b)), 1e-300)


def _setup(seed=0, n=37):
    rng = np.random.default_rng(seed)
    X, Y = _data(rng, n)
    lh = fit_log_hyp(X, Y, maxiter=50, bucket=None)
    policy = LinearPolicy(
        rng.standard_normal((4, 3)), rng.standard_normal(4), 0.75 * np.ones(4), 2.25 * np.ones(4)
    )
    cost = Cost([0.03, -0.02, 0.02], block_widths(0.04))
    return X, Y, lh, policy, cost, np.zeros(3), 1e-4 * np.eye(3)


def test_padded_model_gives_identical_moments_trajectory_and_gradient():
    X, Y, lh, policy, cost, m0, S0 = _setup()
    exact, padded = GP(X, Y, lh, bucket=None), GP(X, Y, lh, bucket=64)
    assert exact.mm_arrays().centres.shape[0] == 37
    assert padded.mm_arrays().centres.shape[0] == 64
    rng = np.random.default_rng(1)
    m, F = rng.standard_normal(7), rng.standard_normal((7, 7))
    for a, b in zip(exact.moments(m, F @ F.T), padded.moments(m, F @ F.T)):
        assert_same(a, b)
    # S_f = E[f f^T] - M M^T cancels about two digits (M^2 >> S here), and ten steps compound
    # it: summation-order rounding then shows at ~1e-10 of the covariances.
    for a, b in zip(
        predict_trajectory(exact, policy, m0, S0, 10),
        predict_trajectory(padded, policy, m0, S0, 10),
    ):
        assert_same(a, b, tol=1e-9)
    spec = param_spec(policy)
    x = jnp.asarray(flatten(policy.params, spec))
    args = (type(policy).raw_moments, True, spec, 10, x, policy.bounds)
    Je, ge = objective_and_grad(*args, exact.mm_arrays(), cost.arrays, m0, S0)
    Jp, gp = objective_and_grad(*args, padded.mm_arrays(), cost.arrays, m0, S0)
    assert_same(Jp, Je)
    assert_same(gp, ge, tol=1e-9)


def test_masked_evidence_equals_unpadded_and_fit_agrees():
    X, Y, lh, *_ = _setup(2, 45)
    full = float(neg_log_evidence(jnp.asarray(lh), X, Y, np.ones(45)))
    padded = float(
        neg_log_evidence(
            jnp.asarray(lh), pad_rows(X, 64, X[0]), pad_rows(Y, 64), pad_rows(np.ones(45), 64)
        )
    )
    assert abs(full - padded) <= 1e-12 * abs(full)
    np.testing.assert_allclose(
        fit_log_hyp(X, Y, maxiter=60, bucket=None),
        fit_log_hyp(X, Y, maxiter=60, bucket=64),
        rtol=1e-6,
        atol=1e-6,
    )


def test_second_policy_search_in_the_same_bucket_compiles_nothing():
    _, _, _, policy, cost, m0, S0 = _setup()
    rng = np.random.default_rng(3)
    X1, Y1 = _data(rng, 70)
    X2, Y2 = _data(rng, 110)  # other data, other size, same bucket (128)
    gp1 = GP.fit(X1, Y1, maxiter=30)
    optimize_policy(gp1, policy, cost, m0, S0, 10, maxiter=3)
    compiled = (objective_and_grad._cache_size(), _fit_objective._cache_size())
    gp2 = GP.fit(X2, Y2, maxiter=30)
    optimize_policy(gp2, policy, cost, m0, S0, 10, maxiter=3)
    assert (objective_and_grad._cache_size(), _fit_objective._cache_size()) == compiled
