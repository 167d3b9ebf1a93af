"""Moment matching against Monte Carlo and against the literal numpy transcription of gp0.m."""

import numpy as np
import pytest

from learner import GP, SparseGP
from learner import reference as ref

from .helpers import assert_moments_close, mc_gp_moments, random_cov, random_gp_data, random_log_hyp

CASES = [  # (D, E, n, rank of s): full, singular and zero input covariances
    (1, 1, 15, 1),
    (2, 3, 30, 2),
    (4, 2, 40, 2),
    (7, 3, 50, 7),
    (7, 3, 50, 3),
    (5, 2, 25, 0),
]


def _gp(seed, D, E, n):
    rng = np.random.default_rng(seed)
    X, Y = random_gp_data(rng, n, D, E)
    return rng, GP(X, Y, random_log_hyp(rng, D, E))


@pytest.mark.parametrize(("D", "E", "n", "rank"), CASES)
def test_gp_moments_match_monte_carlo(D, E, n, rank):
    rng, gp = _gp(100 + D * 10 + rank, D, E, n)
    m = 0.5 * rng.standard_normal(D)
    s, F = random_cov(rng, D, rank, scale=0.5)
    M, S, C = gp.moments(m, s)
    Mmc, Smc, Cmc = mc_gp_moments(gp, m, F, rng)
    assert_moments_close((M, S, C), (Mmc, Smc, Cmc), s)
    assert np.allclose(S, S.T)
    assert np.all(np.linalg.eigvalsh(S) > -1e-12)


@pytest.mark.parametrize(("D", "E", "n", "rank"), CASES)
def test_gp_moments_equal_gp0_transcription(D, E, n, rank):
    rng, gp = _gp(200 + D + rank, D, E, n)
    m = rng.standard_normal(D)
    s, _ = random_cov(rng, D, rank)
    M, S, C = gp.moments(m, s)
    Mr, Sr, Vr = ref.gp0(gp.X, gp.Y, gp.log_hyp, m, s)
    np.testing.assert_allclose(M, Mr, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(S, Sr, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(C, s @ Vr, rtol=1e-9, atol=1e-12)


def test_zero_input_covariance_is_the_posterior_without_noise():
    rng, gp = _gp(3, 4, 3, 30)
    x = rng.standard_normal(4)
    M, S, C = gp.moments(x, np.zeros((4, 4)))
    mu, var = gp.predict(x[None])
    np.testing.assert_allclose(M, mu[0], rtol=1e-10)
    np.testing.assert_allclose(S, np.diag(var[0]), atol=1e-12)  # diagonal, latent, no sn^2
    assert np.all(C == 0)
    _, var_noisy = gp.predict(x[None], include_noise=True)
    np.testing.assert_allclose(var_noisy - var, gp.noise_std[None] ** 2)


@pytest.mark.parametrize("rank", [4, 2, 0])
def test_fitc_moments_match_monte_carlo(rank):
    rng = np.random.default_rng(7 + rank)
    D, E, n, m_ind = 4, 2, 120, 15
    X, Y = random_gp_data(rng, n, D, E)
    sgp = SparseGP(X, Y, random_log_hyp(rng, D, E), X[rng.choice(n, m_ind, replace=False)])
    m = 0.3 * rng.standard_normal(D)
    s, F = random_cov(rng, D, rank, scale=0.5)
    M, S, C = sgp.moments(m, s)
    Mmc, Smc, Cmc = mc_gp_moments(sgp, m, F, rng)
    assert_moments_close((M, S, C), (Mmc, Smc, Cmc), s)


def test_fitc_with_inducing_at_the_data_is_the_full_gp():
    """FITC with pseudo-inputs equal to the training inputs reproduces the full GP (up to the
    1e-6 ridge, negligible with short length-scales, where K_mm is well conditioned)."""
    rng = np.random.default_rng(11)
    X, Y = random_gp_data(rng, 20, 3, 2)
    lh = random_log_hyp(rng, 3, 2)
    lh[:3] = np.log(0.4)
    full, sparse = GP(X, Y, lh), SparseGP(X, Y, lh, X)
    m, (s, _) = rng.standard_normal(3), random_cov(rng, 3)
    for a, b in zip(full.moments(m, s), sparse.moments(m, s)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-8)


def test_trajectory_and_J_equal_the_propagate_transcription():
    """Cascaded moment matching and J for the arm's shape (u = 1.5 + 0.75 sat(Ax + b)) against
    the loop-for-loop numpy transcription of propagate.m and the cost."""
    from learner import Cost, LinearPolicy, block_widths, expected_return, predict_trajectory

    rng = np.random.default_rng(4)
    n = 30
    X = np.hstack([0.05 * rng.standard_normal((n, 3)), 1.5 + 0.3 * rng.standard_normal((n, 4))])
    Y = 0.1 * np.tanh(X[:, 3:6] - 1.5) - 0.3 * X[:, :3] + 0.005 * rng.standard_normal((n, 3))
    lh = np.vstack(
        [
            np.log(np.std(X, 0))[:, None].repeat(3, 1),
            np.log(np.std(Y, 0))[None],
            np.log(np.std(Y, 0) / 10)[None],
        ]
    )
    gp = GP(X, Y, lh)
    A, b = rng.standard_normal((4, 3)), 0.3 * rng.standard_normal(4)
    policy = LinearPolicy(A, b, 0.75 * np.ones(4), 2.25 * np.ones(4))
    edge = 0.04
    obstacles = [(np.array([0.02, 0.0, -0.03]), (0.75 * edge) ** 2 * np.eye(3), 1.0)]
    cost = Cost([0.03, -0.02, 0.02], block_widths(edge), obstacles)
    m0, S0 = np.zeros(3), 1e-4 * np.eye(3)
    arrays = (X, *ref.gp0_factor(X, Y, lh), lh)
    m, s = m0, S0
    ms, Ss = predict_trajectory(gp, policy, m0, S0, 10)
    for t in range(10):
        m, s = ref.propagate(arrays, A, b, 0.75 * np.ones(4), m, s, u_center=1.5)
        np.testing.assert_allclose(ms[t], m, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(Ss[t], s, rtol=1e-8, atol=1e-13)
    J_ref = ref.expected_return(
        arrays,
        A,
        b,
        0.75 * np.ones(4),
        cost.target,
        cost.widths,
        obstacles,
        m0,
        S0,
        10,
        u_center=1.5,
    )
    assert expected_return(gp, policy, cost, m0, S0, 10) == pytest.approx(J_ref, rel=1e-10)
    # the costs of the observed states: the same moments with the noise added to each S_t
    from learner import predict_costs

    noise = np.array([1e-4, 4e-4, 9e-4])
    ms, Ss, cs = predict_costs(gp, policy, cost, m0, S0, 10, noise)
    want = [cost.expected(m, S + np.diag(noise)) for m, S in zip(ms, Ss)]
    np.testing.assert_allclose(cs, want, rtol=1e-12)
    assert np.all(cs > predict_costs(gp, policy, cost, m0, S0, 10)[2])  # blurred near the target


def test_rollout_gives_the_covariance_of_the_next_state_with_the_control_and_the_last_state():
    """cov[x_1, u_0] and cov[x_0, x_1] of the rollout against Monte Carlo: x_0 ~ N(m, s),
    u_0 = pi(x_0), x_1 = x_0 + E[f | x_0, u_0] (the GP's posterior variance adds noise
    independent of u and of x_0)."""
    import jax.numpy as jnp

    from learner import LinearPolicy
    from learner.trajectory import rollout

    rng = np.random.default_rng(5)
    n = 40
    X = np.hstack([0.05 * rng.standard_normal((n, 3)), 1.5 + 0.3 * rng.standard_normal((n, 4))])
    Y = 0.1 * np.tanh(X[:, 3:6] - 1.5) - 0.3 * X[:, :3] + 0.005 * rng.standard_normal((n, 3))
    gp = GP.fit(X, Y, maxiter=100)
    policy = LinearPolicy(
        3 * rng.standard_normal((4, 3)), 0.3 * rng.standard_normal(4), [0.75] * 4, [2.25] * 4
    )
    m0, S0 = np.zeros(3), 0.03**2 * np.eye(3)
    out = rollout(
        type(policy).raw_moments,
        True,
        policy.jax_params(),
        policy.bounds,
        gp.mm_arrays(),
        jnp.asarray(m0),
        jnp.asarray(S0),
        1,
    )
    mu, su, cxu, cxx = (np.asarray(a)[0] for a in out[2:])
    xs = rng.multivariate_normal(m0, S0, 200_000)
    us = policy(xs)
    x1 = xs + gp.predict(np.hstack([xs, us]))[0]
    np.testing.assert_allclose(mu, us.mean(0), atol=2e-3)
    np.testing.assert_allclose(su, np.cov(us.T), atol=2e-3)
    mc = (x1 - x1.mean(0)).T @ (us - us.mean(0)) / len(us)
    np.testing.assert_allclose(cxu, mc, atol=2e-4 + 0.02 * np.abs(mc).max())
    mc = (xs - xs.mean(0)).T @ (x1 - x1.mean(0)) / len(xs)
    np.testing.assert_allclose(cxx, mc, atol=2e-6 + 0.02 * np.abs(mc).max())


@pytest.mark.parametrize(("sparse", "rank"), [(False, 4), (False, 0), (True, 3)])
def test_a_linear_prior_mean_adds_its_exact_moments(sparse, rank):
    """``f = W x + w + g(x)``: the closed form against Monte Carlo of the model's own
    predictions (mean and variance at each sample), full GP and FITC."""
    rng = np.random.default_rng(31 + rank + sparse)
    D, E, n = 4, 3, 40
    X, Y = random_gp_data(rng, n, D, E)
    mean = (rng.standard_normal((E, D)), rng.standard_normal(E))
    lh = random_log_hyp(rng, D, E)
    gp = (
        SparseGP(X, Y, lh, X[rng.choice(n, 12, replace=False)], mean=mean)
        if sparse
        else GP(X, Y, lh, mean=mean)
    )
    m = 0.3 * rng.standard_normal(D)
    s, F = random_cov(rng, D, rank, scale=0.5)
    M, S, C = gp.moments(m, s)
    assert_moments_close((M, S, C), mc_gp_moments(gp, m, F, rng), s)
    if not sparse:  # the zero-mean part's mean, plus the prior's
        W, w = mean
        np.testing.assert_allclose(M, W @ m + w + GP(X, Y, lh).moments(m, s)[0], atol=1e-12)


def _sinusoidal_mean(rng, E, D, K, scale=1.0):
    return (
        rng.standard_normal((E, D)),
        rng.standard_normal(E),
        rng.standard_normal((E, K)),
        scale * rng.standard_normal((K, D)),
        rng.uniform(-np.pi, np.pi, K),
    )


@pytest.mark.parametrize("rank", [4, 2, 0])
def test_a_sinusoidal_prior_mean_has_its_exact_moments(rank):
    """``h(x) = W x + w + B sin(Omega x + phi)`` alone (targets on h: the zero-mean part's
    posterior mean is zero, its variance remains): its closed-form moments
    (``moments._prior_moments``) against Monte Carlo, wide inputs where the sines are far
    from linear."""
    rng = np.random.default_rng(41 + rank)
    D, E, K, n = 4, 3, 6, 30
    mean = _sinusoidal_mean(rng, E, D, K)
    X = rng.standard_normal((n, D))
    gp = GP(X, np.zeros((n, E)), random_log_hyp(rng, D, E), mean=mean)
    m = 0.3 * rng.standard_normal(D)
    s, F = random_cov(rng, D, rank, scale=1.0)
    assert_moments_close(gp.moments(m, s), mc_gp_moments(gp, m, F, rng), s)


@pytest.mark.parametrize("sparse", [False, True])
def test_a_sinusoidal_prior_mean_with_the_gp_matches_monte_carlo(sparse):
    """The prior plus a fitted zero-mean part (``cov[h, g]`` as ``E[dh/dx] cov[x, g]``, exact
    for jointly Gaussian x and g) against Monte Carlo of the model's own predictions, at the
    input spreads of a rollout (a few per cent of the sines' period)."""
    rng = np.random.default_rng(43 + sparse)
    D, E, K, n = 4, 3, 6, 40
    X, Y = random_gp_data(rng, n, D, E)
    mean = _sinusoidal_mean(rng, E, D, K)
    lh = random_log_hyp(rng, D, E)
    gp = (
        SparseGP(X, Y, lh, X[rng.choice(n, 12, replace=False)], mean=mean)
        if sparse
        else GP(X, Y, lh, mean=mean)
    )
    m = 0.3 * rng.standard_normal(D)
    s, F = random_cov(rng, D, D, scale=0.1)
    assert_moments_close(gp.moments(m, s), mc_gp_moments(gp, m, F, rng), s)


def test_a_linear_prior_is_a_sinusoidal_one_without_sines():
    rng = np.random.default_rng(47)
    D, E, n = 4, 3, 30
    X, Y = random_gp_data(rng, n, D, E)
    W, w, B, Omega, phi = _sinusoidal_mean(rng, E, D, 5)
    lh = random_log_hyp(rng, D, E)
    m, (s, _) = 0.3 * rng.standard_normal(D), random_cov(rng, D, D, scale=0.5)
    linear = GP(X, Y, lh, mean=(W, w)).moments(m, s)
    zero_amp = GP(X, Y, lh, mean=(W, w, 0 * B, Omega, phi)).moments(m, s)
    for a, b in zip(linear, zero_amp):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_far_from_the_data_a_fitted_model_predicts_its_prior_mean():
    """Fitted on the targets less the prior (``GP.fit(..., mean=)``), the model predicts the
    data where they are and the prior mean where no data are."""
    from learner.sparse import fit_dynamics

    rng = np.random.default_rng(5)
    D, E, n = 3, 2, 60
    X = rng.uniform(-1, 1, (n, D))
    W, w = rng.standard_normal((E, D)), rng.standard_normal(E)
    Y = X @ W.T + w + 0.3 * np.sin(3 * X[:, :E]) + 0.01 * rng.standard_normal((n, E))
    gp = fit_dynamics(X, Y, mean=(W, w), maxiter=100)
    mu, _ = gp.predict(X[:5])
    np.testing.assert_allclose(mu, Y[:5], atol=0.05)
    far = np.array([[6.0, -7.0, 5.0]])
    np.testing.assert_allclose(gp.predict(far)[0], far @ W.T + w, atol=1e-6)
    without = GP.fit(X, Y, maxiter=100).predict(far)[0]  # a zero mean knows no trend there
    assert np.min(np.abs(without - far @ W.T - w)) > 1.0


@pytest.mark.parametrize("kind", ["linear", "sines"])
def test_the_learner_keeps_its_prior_mean_through_save_and_load(tmp_path, kind):
    from learner import Cost, Learner, LinearPolicy
    from learner.cost import block_widths

    rng = np.random.default_rng(53)
    W, w, *sines = _sinusoidal_mean(rng, 3, 7, 4, scale=0.3)
    prior = (W, w) if kind == "linear" else (W, w, *sines)
    policy = LinearPolicy(rng.standard_normal((4, 3)), np.zeros(4), [0.75] * 4, [2.25] * 4)
    learner = Learner(
        policy, Cost([0.02, 0, 0], block_widths(0.04)), np.zeros(3), 1e-4 * np.eye(3), prior=prior
    )
    for _ in range(2):
        learner.add_trial(0.02 * rng.standard_normal((6, 3)), rng.uniform(1, 2, (5, 4)))
    learner.fit_model()
    learner.save(tmp_path / "learner.npz")
    loaded = Learner.load(tmp_path / "learner.npz")
    assert len(loaded.prior) == len(prior)
    for a, b in zip(loaded.prior, prior):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(loaded.predict(), learner.predict()):
        np.testing.assert_allclose(a, b, atol=1e-12)
