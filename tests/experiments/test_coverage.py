"""The 95% ellipsoid coverage of predicted states, against Monte Carlo samples."""

import numpy as np
import pytest

from server.pilco_rig import coverage


def _gaussians(rng, T):
    means = rng.normal(0, 0.1, (T, 3))
    A = rng.normal(0, 0.02, (T, 3, 3))
    return means, A @ np.swapaxes(A, 1, 2) + 1e-6 * np.eye(3)


def test_samples_of_the_prediction_are_covered_95_percent():
    rng = np.random.default_rng(0)
    T = 20_000
    means, covs = _gaussians(rng, T)
    noise = np.array([1e-4, 4e-4, 2.5e-5])
    latent = means + np.einsum("tij,tj->ti", np.linalg.cholesky(covs), rng.normal(size=(T, 3)))
    observed = latent + rng.normal(size=(T, 3)) * np.sqrt(noise)
    assert coverage(latent, means, covs) == pytest.approx(0.95, abs=0.005)
    assert coverage(observed, means, covs, noise) == pytest.approx(0.95, abs=0.005)
    # without the noise the observations fall outside more often: over-confidence shows
    assert coverage(observed, means, covs) < 0.9


def test_lost_steps_and_short_trials():
    rng = np.random.default_rng(1)
    means, covs = _gaussians(rng, 10)
    states = means.copy()
    states[3] = np.nan
    assert coverage(states, means, covs) == 1.0
    assert coverage(states[:4], means, covs) == 1.0  # a trial stopped after 4 states
    assert coverage(np.full((10, 3), np.nan), means, covs) is None
    far = means + 10.0
    assert coverage(far, means, covs) == 0.0
