"""The driver's cut of the commands in the prediction (``trajectory.StepLimit``) against Monte
Carlo: the clipped Gaussian's moments, and a rollout whose policy asks for more than one step."""

import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from learner import GP, Cost, Learner, LinearPolicy, StepLimit, block_widths
from learner.moments import clip_moments
from learner.trajectory import predict_trajectory, rollout

from .helpers import random_cov, sample


def test_clip_moments_match_monte_carlo():
    """Means, variances and cov[w, clip(d)] are exact; the covariances between coordinates
    are the linearisation r_i r_j s_ij, within 15% of the largest Monte Carlo value here."""
    rng = np.random.default_rng(3)
    s, F = random_cov(rng, 4, scale=0.3)
    m = np.array([0.5, -0.1, 0.0, -0.9])  # cut mostly above, rarely, half the time, always below
    a = np.full(4, 0.3)
    M, S, r = (np.asarray(v) for v in clip_moments(jnp.asarray(m), jnp.asarray(s), a))
    d = sample(rng, m, F, 1_000_000)
    c = np.clip(d, -a, a)
    np.testing.assert_allclose(M, c.mean(0), atol=1e-3)
    np.testing.assert_allclose(np.diag(S), c.var(0), rtol=1e-2, atol=1e-5)
    np.testing.assert_allclose(r, np.mean(np.abs(d) < a, 0), atol=2e-3)
    w = d @ np.array([1.0, -2.0, 0.5, 1.0])  # jointly Gaussian with d
    cwc = (w - w.mean()) @ (c - c.mean(0)) / len(w)
    cwd = (w - w.mean()) @ (d - d.mean(0)) / len(w)
    np.testing.assert_allclose(cwc, cwd * r, atol=3e-3 * np.abs(cwc).max())
    off = ~np.eye(4, dtype=bool)
    mc = np.cov(c.T)
    np.testing.assert_allclose(S[off], mc[off], atol=0.15 * np.abs(mc[off]).max())


def _model(rng, n=60):
    """A GP on (x, u) -> dx in the arm's units: the block moves 0.1 m per ms of servo 1-3."""
    X = np.hstack([0.05 * rng.standard_normal((n, 3)), 1.5 + 0.4 * rng.standard_normal((n, 4))])
    Y = 0.1 * (X[:, 3:6] - 1.5) - 0.5 * X[:, :3] + 0.002 * rng.standard_normal((n, 3))
    return GP.fit(X, Y, maxiter=100)


def _jumping_policy():
    """At x = 0 it asks for +0.7 ms on servo 1 and -0.5 ms on servo 2 from 1.5 ms, at once."""
    want = np.array([0.7, -0.5, 0.0, 0.0]) / 0.75  # of the half range, around the centre 1.5
    b = [brentq(lambda v, w=w: (9 * np.sin(v) + np.sin(3 * v)) / 8 - w, -1.5, 1.5) for w in want]
    return LinearPolicy(0.5 * np.eye(4, 3), np.array(b), [0.75] * 4, [2.25] * 4)


def test_a_rollout_with_the_cut_matches_a_driver_that_cuts():
    """Three steps of x ~ N(m0, S0), u = pi(x), sent = p + clip(u - p, +-a), x' = x + f(x,
    sent), sampled, against the rollout with the cut: the command sent (mean, variance), the
    state's mean and cov[x_t, sent]; the rollout without the cut predicts the wanted jump."""
    rng = np.random.default_rng(7)
    gp = _model(rng)
    policy = _jumping_policy()
    start, a = 1.5 * np.ones(4), 0.3
    u0 = policy(np.zeros(3))
    np.testing.assert_allclose(u0, [2.2, 1.0, 1.5, 1.5], atol=1e-9)
    m0, S0 = np.zeros(3), 0.01**2 * np.eye(3)
    cut = StepLimit.of(start, a)
    args = (type(policy).raw_moments, True, policy.jax_params(), policy.bounds, gp.mm_arrays())
    ms, Ss, mu, su, cxu, _ = (np.asarray(v) for v in rollout(*args, m0, S0, 3, cut))

    n = 200_000
    x = rng.multivariate_normal(m0, S0, n)
    p = np.tile(start, (n, 1))
    for t in range(3):
        sent = p + np.clip(policy(x) - p, -a, a)
        mean, var = gp.predict(np.hstack([x, sent]))
        x = x + mean + np.sqrt(var) * rng.standard_normal(mean.shape)
        np.testing.assert_allclose(mu[t], sent.mean(0), atol=2e-3)
        np.testing.assert_allclose(np.diag(su[t]), sent.var(0), rtol=0.05, atol=1e-7)
        np.testing.assert_allclose(ms[t], x.mean(0), atol=1e-3)
        np.testing.assert_allclose(np.diag(Ss[t]), x.var(0), rtol=0.1, atol=1e-6)
        mc = (x - x.mean(0)).T @ (sent - sent.mean(0)) / n
        np.testing.assert_allclose(cxu[t], mc, atol=1e-6 + 0.1 * np.abs(mc).max())
        p = sent
    np.testing.assert_allclose(mu[0][:2], [1.8, 1.2], atol=1e-3)  # one step of 0.3 ms each
    wanted = np.asarray(rollout(*args, m0, S0, 3)[2])
    assert wanted[0][0] > 2.15 and wanted[0][1] < 1.05  # without it, the jump at once
    np.testing.assert_allclose(predict_trajectory(gp, policy, m0, S0, 3, cut)[0], ms)


def test_the_learner_keeps_its_cut_through_save_load_and_transfer(tmp_path):
    rng = np.random.default_rng(1)
    gp = _model(rng)
    cost = Cost([0.02, 0.0, 0.0], block_widths(0.04))
    cut = StepLimit.of(1.5 * np.ones(4), 0.3)
    learner = Learner(_jumping_policy(), cost, np.zeros(3), 0.01**2 * np.eye(3), cut=cut)
    learner.model = gp
    learner.add_trial(np.zeros((3, 3)), 1.5 * np.ones((2, 4)))
    path = tmp_path / "learner.npz"
    learner.save(path)
    loaded = Learner.load(path)
    assert loaded.cut is not None
    np.testing.assert_array_equal(np.asarray(loaded.cut.start), np.asarray(cut.start))
    np.testing.assert_array_equal(np.asarray(loaded.cut.max_step), np.full(4, 0.3))
    assert learner.transfer().cut is cut
    other = StepLimit.of(1.2 * np.ones(4), 0.3)
    assert learner.transfer(cut=other).cut is other
    without = Learner(_jumping_policy(), cost, np.zeros(3), 0.01**2 * np.eye(3))
    without.model = gp
    assert not np.allclose(without.predict()[0], learner.predict()[0], atol=1e-3)
