"""GP and FITC fitting: noise recovery, the noise floor, jitter only on failure, sparse switch,
and the learner's data handling (exclusion, lost tracks, transfer, save/load of FITC + RBF)."""

import numpy as np
import pytest

from learner import GP, Cost, Learner, LearnerConfig, RBFPolicy, SparseGP, fit_dynamics
from learner.gp import cholesky_with_jitter


def _sine_data(rng, n, noise):
    X = rng.uniform(-3, 3, (n, 2))
    Y = np.c_[np.sin(X[:, 0]) * np.cos(X[:, 1]), 0.5 * np.sin(2 * X[:, 1])]
    return X, Y + noise * rng.standard_normal(Y.shape)


def test_evidence_maximisation_recovers_the_noise_level():
    rng = np.random.default_rng(0)
    X, Y = _sine_data(rng, 200, 0.05)
    gp = GP.fit(X, Y)
    np.testing.assert_allclose(gp.noise_std, 0.05, rtol=0.2)
    assert np.all(gp.snr > 5)
    Xt, Yt = _sine_data(rng, 100, 0.0)
    mean, var = gp.predict(Xt)
    assert np.sqrt(np.mean((mean - Yt) ** 2)) < 0.03
    assert gp.log_evidence() > GP(X, Y, gp.log_hyp + 0.3).log_evidence()


def test_noise_floor_holds_with_few_points():
    rng = np.random.default_rng(1)
    X, Y = _sine_data(rng, 8, 0.0)
    assert np.all(GP.fit(X, Y).noise_std < 0.01)  # without a floor the noise collapses
    np.testing.assert_allclose(GP.fit(X, Y, noise_floor=0.02).noise_std, 0.02, rtol=1e-6)


def test_jitter_only_when_the_factorisation_fails():
    K = np.eye(3)
    assert np.array_equal(cholesky_with_jitter(K), np.eye(3))
    ones = np.ones((3, 3))  # singular
    L = cholesky_with_jitter(ones)
    assert np.allclose(L @ L.T, ones, atol=1e-6)


def test_fitc_recovers_noise_and_is_chosen_above_the_threshold():
    rng = np.random.default_rng(2)
    X, Y = _sine_data(rng, 300, 0.05)
    small = fit_dynamics(X[:100], Y[:100], sparse_threshold=200)
    assert type(small) is GP
    sgp = fit_dynamics(X, Y, sparse_threshold=200, n_inducing=40, seed=0)
    assert isinstance(sgp, SparseGP) and sgp.inducing.shape == (40, 2)
    # FITC is known to under-estimate the noise where the pseudo-inputs cannot represent the
    # function (Bauer, van der Wilk & Rasmussen, NeurIPS 2016); the smooth output recovers it.
    assert sgp.noise_std[1] == pytest.approx(0.05, rel=0.15)
    assert 0.01 < sgp.noise_std[0] < 0.06
    Xt, Yt = _sine_data(rng, 100, 0.0)
    assert np.sqrt(np.mean((sgp.predict(Xt)[0] - Yt) ** 2)) < 0.04
    # the pseudo-inputs were optimised, not left at the data subset they started from
    init = X[np.random.default_rng(0).choice(300, 40, replace=False)]
    assert np.abs(sgp.inducing - init).max() > 1e-3


def _toy_learner(policy):
    cost = Cost([0.2, 0.0, 0.1], [0.01, 0.02, 0.04, 0.08])
    return Learner(
        policy,
        cost,
        [0.18, 0.0, 0.12],
        1e-4 * np.eye(3),
        LearnerConfig(noise_floor=0.003, sparse_threshold=30, n_inducing=12),
    )


def test_exclusion_lost_tracks_transfer_and_sparse_rbf_persistence(tmp_path):
    rng = np.random.default_rng(3)
    policy = RBFPolicy.random([0.18, 0, 0.12], 1e-3 * np.eye(3), 6, 4, rng, 0.75, 2.25)
    learner = _toy_learner(policy)
    for _ in range(4):
        u = 1.5 + 0.2 * rng.standard_normal((10, 4))
        x = np.cumsum(0.01 * rng.standard_normal((11, 3)), 0) + [0.18, 0, 0.12]
        learner.add_trial(x, u)
    learner.trials[1].states[4] = np.nan  # a lost track: two steps drop out
    assert learner.training_data()[0].shape == (38, 7)
    learner.exclude(2)
    assert learner.training_data()[0].shape == (28, 7)
    learner.exclude(2, False)
    model = learner.fit_model()
    assert isinstance(model, SparseGP)
    learner.config = LearnerConfig(**{**learner.config.__dict__, "policy_maxiter": 5})
    learner.improve_policy()
    nxt = learner.transfer(cost=learner.cost.with_target([0.2, 0.0, 0.14]))
    assert nxt.model is learner.model and len(nxt.trials) == 4
    assert nxt.cost.target[2] == pytest.approx(0.14)
    path = tmp_path / "sparse.npz"
    learner.save(path)
    loaded = Learner.load(path)
    assert isinstance(loaded.model, SparseGP) and isinstance(loaded.policy, RBFPolicy)
    for a, b in zip(learner.predict(), loaded.predict()):
        np.testing.assert_array_equal(a, b)
    assert [t.excluded for t in loaded.trials] == [t.excluded for t in learner.trials]
