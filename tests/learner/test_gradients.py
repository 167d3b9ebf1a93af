"""Exact gradients (jax) of J and of the evidence against central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from learner import GP, Cost, LinearPolicy, RBFPolicy, block_widths
from learner.gp import neg_log_evidence
from learner.moments import _cross_sums, _exp_matrix, _symmetric_sums, _unit_shifted_inverse
from learner.sparse import fitc_neg_log_evidence
from learner.trajectory import StepLimit, flatten, objective_and_grad, param_spec

from .helpers import PLANE_MAP, random_gp_data, random_log_hyp


def central_differences(f, x, h=1e-6):
    g = np.zeros_like(x)
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h
        g[i] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def _arm_like_model(rng, n=40, prior=None):
    """A GP on (x, u) -> dx with the arm's shape: D = 3 state, U = 4 servos (ms); ``prior``:
    "linear", a linear prior mean, a step towards a point linear in u, as the kinematic prior
    linearized; "sines", a step towards a point that is a sum of sines of u, as the exact one."""
    X = np.hstack([0.05 * rng.standard_normal((n, 3)), 1.5 + 0.3 * rng.standard_normal((n, 4))])
    Y = 0.1 * np.tanh(X[:, 3:6] - 1.5) - 0.3 * X[:, :3] + 0.005 * rng.standard_normal((n, 3))
    mean = None
    if prior:
        mean = (np.hstack([-np.eye(3), 0.05 * np.ones((3, 4))]), -0.3 * np.ones(3))
    if prior == "sines":
        freq = np.hstack([np.zeros((5, 3)), 1.5 * rng.standard_normal((5, 4))])
        mean += (0.05 * rng.standard_normal((3, 5)), freq, rng.uniform(-np.pi, np.pi, 5))
    return GP.fit(X, Y, maxiter=100, mean=mean)


@pytest.mark.parametrize(
    "kind",
    [
        "linear",
        "rbf",
        "linear-tilt",
        "linear-path",
        "linear-explore",
        "linear-cut",
        "linear-level",
        "linear-prior",
        "linear-prior-sines",
    ],
)
def test_policy_gradient_matches_finite_differences(kind):
    rng = np.random.default_rng(0)
    gp = _arm_like_model(
        rng, prior={"linear-prior": "linear", "linear-prior-sines": "sines"}.get(kind)
    )
    m0, S0 = np.zeros(3), (0.01**2) * np.eye(3)
    lo, hi = 0.75 * np.ones(4), 2.25 * np.ones(4)
    if kind == "linear-level":  # three outputs, the fourth control follows: u3 = 4.5 - u1 - u2
        A, b0 = rng.standard_normal((3, 3)), 0.3 * rng.standard_normal(3)
        policy = LinearPolicy(A, b0, lo[:3], hi[:3], output_map=PLANE_MAP)
    elif kind.startswith("linear"):
        policy = LinearPolicy(rng.standard_normal((4, 3)), 0.3 * rng.standard_normal(4), lo, hi)
    else:
        policy = RBFPolicy.random(m0, 25 * S0, 5, 4, rng, lo, hi)
    b = 0.04
    cost = Cost(
        [0.03, -0.02, 0.02],
        block_widths(b),
        [([0.03, -0.02, -0.02], (0.75 * b) ** 2 * np.eye(3), 1.0)],
        controls=([[0.0, 0.1, 0.1, 0.1]], [-0.45]) if kind == "linear-tilt" else None,
        path=(1 / 3, 2 / 3) if kind == "linear-path" else (),
        exploration=-0.3 if kind.endswith("explore") else 0.0,
    )
    spec = param_spec(policy)
    args = (type(policy).raw_moments, True, spec, 10)
    # the driver's cut, binding: the policy's first output is 0.7 ms from the start on servo 2
    cut = StepLimit.of(1.5 * np.ones(4), 0.3) if kind == "linear-cut" else None

    def J(x):
        return float(
            objective_and_grad(
                *args, jnp.asarray(x), policy.bounds, gp.mm_arrays(), cost.arrays, m0, S0, cut
            )[0]
        )

    x = flatten(policy.params, spec)
    _, g = objective_and_grad(
        *args, jnp.asarray(x), policy.bounds, gp.mm_arrays(), cost.arrays, m0, S0, cut
    )
    # J is a sum of ~1e-12-accurate terms: not 1e-6. With the linear prior mean J's rounding
    # is larger (finite differences at 1e-4 are off by 5e-6 of the largest element, at 1e-3 by
    # 3e-6, at 1e-5 by 1.4e-4): h = 1e-3, to 1e-5 of the largest. With the sines J curves more
    # (at 1e-3 the differences' truncation, O(h^2), is 4e-4 of an element, at 3e-4 4e-5):
    # h = 1e-4
    prior = kind.startswith("linear-prior")
    fd = central_differences(J, x, h=1e-3 if kind == "linear-prior" else 1e-4)
    atol = (1e-5 if prior else 1e-6) * np.abs(fd).max()
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-5, atol=atol)
    assert np.abs(fd).max() > 1e-4  # the test point is not flat
    if kind == "linear-path":  # the objective charges the penalties along the moves
        states_only = Cost(cost.target, cost.widths, cost.obstacles).arrays
        J0 = objective_and_grad(
            *args, jnp.asarray(x), policy.bounds, gp.mm_arrays(), states_only, m0, S0
        )[0]
        assert abs(J(x) - float(J0)) > 1e-3
    if kind == "linear-cut":  # the cut changes the prediction
        J0 = objective_and_grad(
            *args, jnp.asarray(x), policy.bounds, gp.mm_arrays(), cost.arrays, m0, S0
        )[0]
        assert abs(J(x) - float(J0)) > 1e-3
    if kind.endswith("explore"):  # the objective is J + b sum_t spread_t, J as predicted
        from learner.cost import target_spread
        from learner.trajectory import predict_costs, rollout

        _, _, costs = predict_costs(gp, policy, cost, m0, S0, 10)
        raw = type(policy).raw_moments
        steps = rollout(raw, True, policy.jax_params(), policy.bounds, gp.mm_arrays(), m0, S0, 10)
        spreads = [float(target_spread(cost.arrays, *(a[t] for a in steps[:5]))) for t in range(10)]
        assert J(x) == pytest.approx(costs.sum() - 0.3 * sum(spreads), rel=1e-10)
        assert sum(spreads) > 0.05  # b times it is far above the tolerance


def test_evidence_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    X, Y = random_gp_data(rng, 30, 4, 2)
    lh = random_log_hyp(rng, 4, 2)
    mask = np.ones(len(X))

    def f(flat):
        return float(neg_log_evidence(jnp.asarray(flat.reshape(lh.shape)), X, Y, mask))

    import jax

    g = jax.grad(lambda fl: neg_log_evidence(fl.reshape(lh.shape), X, Y, mask))(
        jnp.asarray(lh.ravel())
    )
    np.testing.assert_allclose(
        np.asarray(g), central_differences(f, lh.ravel()), rtol=1e-6, atol=1e-7
    )
    # and the value is the textbook log marginal likelihood
    gp = GP(X, Y, lh)
    ref = 0.0
    for e in range(2):
        K = np.linalg.cholesky(gp_matrix(X, lh[:, e]))
        a = np.linalg.solve(K.T, np.linalg.solve(K, Y[:, e]))
        ref += 0.5 * Y[:, e] @ a + np.log(np.diag(K)).sum() + 0.5 * len(X) * np.log(2 * np.pi)
    assert -gp.log_evidence() == pytest.approx(ref, rel=1e-12)


def gp_matrix(X, lh):
    D = X.shape[1]
    d = (X[:, None] - X[None]) / np.exp(lh[:D])
    return np.exp(2 * lh[D] - 0.5 * (d**2).sum(-1)) + np.exp(2 * lh[D + 1]) * np.eye(len(X))


def test_fitc_evidence_gradient_matches_finite_differences():
    import jax

    rng = np.random.default_rng(2)
    X, Y = random_gp_data(rng, 60, 3, 2)
    lh = random_log_hyp(rng, 3, 2)
    Z = X[:8] + 0.1
    mask = np.ones(len(X))
    flat = np.concatenate([lh.ravel(), Z.ravel()])

    def nle(fl):
        return fitc_neg_log_evidence(
            fl[: lh.size].reshape(lh.shape), fl[lh.size :].reshape(Z.shape), X, Y, mask
        )

    g = jax.grad(nle)(jnp.asarray(flat))
    fd = central_differences(lambda fl: float(nle(jnp.asarray(fl))), flat)
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-5, atol=1e-6)
    # FITC's evidence equals the dense Gaussian log density with Q_nn + Lambda
    from learner.sparse import RIDGE

    total = 0.0
    D = 3
    for e in range(2):

        def k(A, B, lh_e=lh[:, e]):
            d = (A[:, None] - B[None]) / np.exp(lh_e[:D])
            return np.exp(2 * lh_e[D] - 0.5 * (d**2).sum(-1))

        Kmm = k(Z, Z) + RIDGE * np.eye(len(Z))
        Qnn = k(X, Z) @ np.linalg.solve(Kmm, k(Z, X))
        C = Qnn + np.diag(np.diag(k(X, X) - Qnn) + np.exp(2 * lh[D + 1, e]))
        _, logdet = np.linalg.slogdet(C)
        total += (
            0.5 * Y[:, e] @ np.linalg.solve(C, Y[:, e])
            + 0.5 * logdet
            + 0.5 * len(X) * np.log(2 * np.pi)
        )
    assert float(nle(jnp.asarray(flat))) == pytest.approx(total, rel=1e-9)


def _plain_cross(qa, qb, Q, Xa, Xb, ba, bb):
    return jnp.einsum("pi,pij,pj->p", ba, _exp_matrix(qa, qb, Q, Xa, Xb), bb)


def _plain_symmetric(q, Q, X, b, iK):
    return jnp.sum((b[:, :, None] * b[:, None, :] - iK) * _exp_matrix(q, q, Q, X, X), (1, 2))


def _sym(a):
    return (a + np.swapaxes(a, -1, -2)) / 2


@pytest.mark.parametrize("which", ["cross", "symmetric"])
def test_pair_sum_jvp_rules_match_autodiff_of_the_plain_sums(which):
    """The hand-written JVP rules of the second moments' O(n^2) core, tangent by tangent,
    against jax's own derivative of the plain expression (every argument, also those only the
    RBF policy moves)."""
    rng = np.random.default_rng(3)
    P, n, D = 3, 17, 5
    vec, mat = (lambda: 0.3 * rng.standard_normal((P, n))), (lambda: rng.standard_normal((P, n, D)))
    Q = _sym(0.02 * rng.standard_normal((P, D, D)))  # symmetric, as gp_moments makes it
    if which == "cross":
        primals = (vec(), vec(), Q, mat(), mat(), vec(), vec())
        fast, plain = _cross_sums, _plain_cross
    else:
        iK = _sym(rng.standard_normal((P, n, n)))
        primals = (vec(), Q, mat(), vec(), iK)
        fast, plain = _symmetric_sums, _plain_symmetric
    primals = tuple(jnp.asarray(p) for p in primals)
    np.testing.assert_allclose(fast(*primals), plain(*primals), rtol=1e-13)
    for i, p in enumerate(primals):
        t = rng.standard_normal(p.shape)
        t = _sym(t) if p.ndim == 3 and p.shape[1] == p.shape[2] else t  # Q, iK stay symmetric
        tangents = tuple(
            jnp.asarray(t) if j == i else jnp.zeros_like(q) for j, q in enumerate(primals)
        )
        got = jax.jvp(fast, primals, tangents)[1]
        want = jax.jvp(plain, primals, tangents)[1]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        grad = jax.grad(lambda *a: jnp.sum(fast(*a)), argnums=i)(*primals)
        assert np.isclose(np.sum(np.asarray(grad) * t), np.sum(want), rtol=1e-12)


def test_unit_shifted_inverse_jvp_matches_autodiff_of_inv_and_det():
    """``inv(diag(w) s diag(w) + I)`` and ``det(...)^-1/2`` with their JVP rule, against
    jax's derivatives of ``jnp.linalg.inv`` and ``det``, for tangents in w and in s."""
    rng = np.random.default_rng(4)
    w = jnp.asarray(np.exp(rng.standard_normal((5, 4))))
    F = rng.standard_normal((4, 2))
    s = jnp.asarray(F @ F.T)  # singular, as input covariances may be

    def plain(w, s):
        A = w[:, :, None] * s * w[:, None, :] + jnp.eye(4)
        return jnp.linalg.inv(A), jnp.linalg.det(A) ** -0.5

    for tangents in [
        (jnp.asarray(rng.standard_normal(w.shape)), jnp.zeros_like(s)),
        (jnp.zeros_like(w), jnp.asarray(_sym(rng.standard_normal((4, 4))))),
    ]:
        (inv, rdet), (dinv, drdet) = jax.jvp(_unit_shifted_inverse, (w, s), tangents)
        (inv0, rdet0), (dinv0, drdet0) = jax.jvp(plain, (w, s), tangents)
        for got, want in [(inv, inv0), (rdet, rdet0), (dinv, dinv0), (drdet, drdet0)]:
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
