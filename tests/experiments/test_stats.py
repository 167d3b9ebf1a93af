"""The bootstrap interval of a difference between two settings, against closed forms."""

import numpy as np
import pytest

from server.experiments.stats import bootstrap_diff, describe


def test_a_constant_shift_has_a_zero_width_paired_interval():
    a = np.array([0.4, 4.5, 1.2, 0.8])
    d = bootstrap_diff(a, a + 0.5, paired=True)
    assert (d.mean, d.low, d.high) == pytest.approx((0.5, 0.5, 0.5))
    assert d.significant


def test_identical_settings_differ_by_nothing():
    a = [0.4, 4.5, 1.2, 0.8]
    d = bootstrap_diff(a, a, paired=True)
    assert d.mean == d.low == d.high == 0 and not d.significant


def test_unpaired_interval_matches_the_normal_theory_width():
    """Large normal samples: the 95% interval of a difference of means is about
    +-1.96 sigma sqrt(2 / n) wide (the bootstrap's and the closed form's agree to 10%)."""
    rng = np.random.default_rng(1)
    n, sigma = 400, 2.0
    a, b = rng.normal(0, sigma, n), rng.normal(0.3, sigma, n)
    d = bootstrap_diff(a, b, paired=False)
    half = 1.96 * np.sqrt(a.var(ddof=1) / n + b.var(ddof=1) / n)
    assert (d.high - d.low) / 2 == pytest.approx(half, rel=0.1)
    assert d.mean == pytest.approx(b.mean() - a.mean())


def test_pairing_removes_what_the_seeds_share():
    """Seeds that differ a lot among themselves but shift by the same small amount: only the
    paired interval sees the shift."""
    seeds = np.array([0.4, 4.5, 1.2, 0.8, 2.9, 0.6, 3.3, 1.7])
    shift = 0.2 + np.random.default_rng(2).normal(0, 0.02, len(seeds))
    assert bootstrap_diff(seeds, seeds + shift, paired=True).significant
    assert not bootstrap_diff(seeds, seeds + shift, paired=False).significant


def test_describe_leaves_out_what_is_not_finite():
    s = describe([1.0, 2.0, float("nan"), 4.0])
    assert s["n"] == 3 and s["median"] == 2.0 and s["mean"] == pytest.approx(7 / 3)
    assert describe([])["mean"] is None
