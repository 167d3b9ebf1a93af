"""The trial forecast (server/forecast.py) against closed forms and plain Monte Carlo."""

import numpy as np
from scipy.stats import norm, rice

from server.forecast import FINGER, PLACEMENT, Tower, forecast

EDGE = 0.04
UP = np.array([0.1, -0.9, 0.3]) / np.linalg.norm([0.1, -0.9, 0.3])  # a camera frame's "up"
TARGET = np.array([0.05, -0.02, 1.1])


def _tower(n=1):
    return Tower.under(TARGET, UP, EDGE, n)


def _horizontal(v):
    a = np.cross(UP, [1.0, 0, 0])
    return v * a / np.linalg.norm(a)


def test_tower_under_the_target_is_stacked_along_up():
    t = _tower(3)
    assert np.allclose(t.centres[0], TARGET - EDGE * UP)
    assert np.allclose(np.diff(t.centres, axis=0), -EDGE * UP)


def test_step_probability_matches_the_closed_form_of_an_isotropic_gaussian():
    """x ~ N(m, s^2 I): P(|height| < H) P(radial < R), the radial distance being Rice."""
    tower = _tower()
    c = tower.centres[0]
    s = 0.012
    R, H = EDGE + FINGER, EDGE - PLACEMENT
    for off_h, off_up in [(0.0, 0.0), (0.03, 0.02), (0.045, -0.01), (0.01, 0.035)]:
        m = c + _horizontal(off_h) + off_up * UP
        f = forecast([m], [s**2 * np.eye(3)], [0.0], TARGET, tower)
        want = (norm.cdf((H - off_up) / s) - norm.cdf((-H - off_up) / s)) * rice.cdf(
            R / s, abs(off_h) / s
        )
        assert abs(f.step_collision[0] - want) < 0.01, (off_h, off_up)


def test_step_probability_of_a_correlated_gaussian_matches_monte_carlo():
    rng = np.random.default_rng(3)
    tower = _tower(2)
    A = rng.normal(size=(3, 3))
    S = 1e-4 * (A @ A.T + 0.5 * np.eye(3))
    m = tower.centres[1] + _horizontal(0.035) + 0.01 * UP
    f = forecast([m], [S], [0.0], TARGET, tower)
    x = rng.multivariate_normal(m, S, size=400_000)
    assert abs(f.step_collision[0] - tower.entered(x).mean()) < 0.01


def test_a_placement_is_not_a_collision_and_pressing_through_the_top_is():
    tower = _tower(2)
    S = [0.001**2 * np.eye(3)]
    on_top = forecast([TARGET], S, [0.0], TARGET, tower)
    assert on_top.collision_probability < 0.01  # 3 sigma above the placement tolerance
    inside = forecast([TARGET - 0.025 * UP], S, [0.0], TARGET, tower)
    assert inside.collision_probability > 0.999
    beside = forecast([tower.centres[0] + _horizontal(0.06)], S, [0.0], TARGET, tower)
    assert beside.collision_probability < 1e-3  # beyond the block and the fingers


def test_a_path_that_crosses_a_block_between_two_steps_enters_it():
    """Two states on either side of the top block, at its height: neither enters, the straight
    path between them does; from p(x_0), the first step's path counts too."""
    tower = _tower(2)
    c, S = tower.centres[1], [0.002**2 * np.eye(3)] * 2
    left, right = c + _horizontal(-0.07), c + _horizontal(0.07)
    assert not tower.entered(np.array([left, right])).any()
    crossing = forecast([left, right], S, [0.0, 0.0], TARGET, tower)
    assert crossing.step_collision[0] < 1e-3 and crossing.step_collision[1] > 0.999
    above = right + 0.1 * UP
    f = forecast([right, above], S, [0.0, 0.0], TARGET, tower, start=(left[None], S[0][None]))
    assert f.step_collision[0] > 0.999 and f.step_collision[1] < 1e-3
    assert f.risky_steps == [1]


def test_the_trial_probability_lies_between_its_bounds():
    tower = _tower(2)
    c = tower.centres[1]
    path = [c + _horizontal(0.07 - 0.01 * t) + 0.005 * t * UP for t in range(6)]
    covs = [(0.006 + 0.002 * t) ** 2 * np.eye(3) for t in range(6)]
    f = forecast(path, covs, np.ones(6), TARGET, tower)
    lo, hi = f.collision_bounds
    assert lo <= f.collision_probability <= hi
    assert lo == max(f.step_collision) and np.isclose(hi, min(1, sum(f.step_collision)))
    assert f.cost == 6.0
    assert f.risky_steps == [t + 1 for t, p in enumerate(f.step_collision) if p > 0.01]
    # the same state at every step: the coupled estimate is exact, P = p_t
    same = forecast([path[3]] * 4, [covs[3]] * 4, np.zeros(4), TARGET, tower)
    assert np.isclose(same.collision_probability, same.step_collision[0])


def test_distance_at_T_matches_monte_carlo():
    rng = np.random.default_rng(5)
    m = TARGET + np.array([0.01, -0.004, 0.006])
    S = np.diag([0.004, 0.007, 0.003]) ** 2
    f = forecast([TARGET, m], [S, S], [0.0, 0.0], TARGET, None)
    d = 100 * np.linalg.norm(rng.multivariate_normal(m, S, 400_000) - TARGET, axis=1)
    assert abs(f.distance_cm - d.mean()) < 0.01
    lo, hi = f.distance_interval_cm
    assert abs(lo - np.quantile(d, 0.025)) < 0.02 and abs(hi - np.quantile(d, 0.975)) < 0.02
    assert f.collision_probability is None and f.collision_bounds is None
