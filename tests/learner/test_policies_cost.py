"""Saturation, policy and expected-cost moments against Monte Carlo and the original code."""

import numpy as np
import pytest

from learner import Cost, LinearPolicy, RBFPolicy, block_widths
from learner import reference as ref
from learner.policies import policy_from_dict

from .helpers import PLANE_MAP, assert_moments_close, random_cov, sample

N_MC = 400_000


def _mc_policy(policy, m, F, rng):
    xs = sample(rng, m, F, N_MC)
    us = policy(xs)
    return us.mean(0), np.cov(us.T, bias=True), (xs - xs.mean(0)).T @ (us - us.mean(0)) / N_MC


def test_sine_saturation_is_the_original_not_a_single_sine():
    p = LinearPolicy(np.zeros((1, 1)), [0.7], u_min=[-2.0], u_max=[2.0])
    v = 0.7
    assert p(np.zeros(1))[0] == pytest.approx(2.0 * (9 * np.sin(v) + np.sin(3 * v)) / 8)
    assert p.with_params({"A": [[0.0]], "b": [np.pi / 2]})(np.zeros(1))[0] == pytest.approx(2.0)


@pytest.mark.parametrize("rank", [3, 1, 0])
def test_squashed_linear_policy_matches_monte_carlo(rank):
    rng = np.random.default_rng(rank)
    D, U = 3, 4
    policy = LinearPolicy(
        rng.standard_normal((U, D)),
        rng.standard_normal(U),
        u_min=0.75 * np.ones(U),
        u_max=2.25 * np.ones(U),
    )
    m = rng.standard_normal(D)
    s, F = random_cov(rng, D, rank, scale=0.6)
    M, S, C = policy.moments(m, s)
    Mmc, Smc, Cmc = _mc_policy(policy, m, F, rng)
    np.testing.assert_allclose(M, Mmc, atol=3e-3)
    np.testing.assert_allclose(S, Smc, atol=3e-3)
    np.testing.assert_allclose(C, Cmc, atol=3e-3)


@pytest.mark.parametrize("kind", ["linear", "rbf"])
def test_an_output_map_keeps_the_controls_on_its_subspace_with_exact_moments(kind):
    """``output_map = (E, e)``: u = E w + e for the squashed outputs w; the moments against
    Monte Carlo, the controls on the plane u3 = 4.5 - u1 - u2 at every state, and the map
    kept by ``with_params`` and ``policy_from_dict``."""
    rng = np.random.default_rng(11)
    D, W = 3, 3
    E, e = PLANE_MAP
    lo, hi = 0.75 * np.ones(W), 2.25 * np.ones(W)
    if kind == "linear":
        policy = LinearPolicy(rng.standard_normal((W, D)), rng.standard_normal(W), lo, hi, (E, e))
    else:
        m0, S0 = np.zeros(D), 0.3 * np.eye(D)
        policy = RBFPolicy.random(m0, S0, 6, W, rng, lo, hi)
        policy = RBFPolicy(*(policy.params[k] for k in policy.param_names), lo, hi, (E, e))
    assert (policy.control_dim, policy.free_dim) == (4, 3)
    m = rng.standard_normal(D)
    s, F = random_cov(rng, D, 3, scale=0.6)
    Mmc, Smc, Cmc = _mc_policy(policy, m, F, rng)
    assert_moments_close(policy.moments(m, s), (Mmc, Smc, Cmc), s)
    us = policy(sample(rng, m, F, 1000))
    np.testing.assert_allclose(us[:, 3], 4.5 - us[:, 1] - us[:, 2], atol=1e-12)
    for copy in (policy.perturbed(rng), policy_from_dict(policy.to_dict())):
        np.testing.assert_allclose(copy.output_map[0], E)
        np.testing.assert_allclose(copy.output_map[1], e)
    x = rng.standard_normal(D)
    np.testing.assert_allclose(policy_from_dict(policy.to_dict())(x), policy(x), atol=1e-12)


def test_squashed_linear_policy_equals_concat_conlin_gsat():
    rng = np.random.default_rng(5)
    D, U = 3, 4
    A, b, max_u = rng.standard_normal((U, D)), rng.standard_normal(U), np.array([1, 2, 0.5, 3.0])
    policy = LinearPolicy(A, b, u_min=-max_u, u_max=max_u)
    for rank in (3, 2, 0):
        m = rng.standard_normal(D)
        s, _ = random_cov(rng, D, rank)
        M, S, C = policy.moments(m, s)
        Mr, Sr, Vr = ref.conlin_gsat(A, b, max_u, m, s)
        np.testing.assert_allclose(M, Mr, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(S, Sr, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(C, s @ Vr, rtol=1e-12, atol=1e-14)


def test_unsquashed_linear_moments_are_exact():
    rng = np.random.default_rng(2)
    A, b = rng.standard_normal((2, 3)), rng.standard_normal(2)
    m, (s, _) = rng.standard_normal(3), random_cov(rng, 3)
    M, S, C = LinearPolicy(A, b).moments(m, s)
    np.testing.assert_allclose(M, A @ m + b)
    np.testing.assert_allclose(S, A @ s @ A.T)
    np.testing.assert_allclose(C, s @ A.T)


@pytest.mark.parametrize("rank", [3, 1])
def test_rbf_policy_matches_monte_carlo(rank):
    rng = np.random.default_rng(10 + rank)
    D, U = 3, 2
    policy = RBFPolicy(
        rng.standard_normal((12, D)), rng.standard_normal((12, U)), np.log(0.8) * np.ones((D, U))
    )
    m = 0.3 * rng.standard_normal(D)
    s, F = random_cov(rng, D, rank, scale=0.4)
    M, S, C = policy.moments(m, s)
    Mmc, Smc, Cmc = _mc_policy(policy, m, F, rng)
    assert_moments_close((M, S, C), (Mmc, Smc, Cmc), s)


def test_squashed_rbf_policy_saturates_the_gaussian_of_its_raw_output():
    """As in the original code, the squashing treats the RBF output v as jointly Gaussian with x:
    sample (x, v) from that Gaussian, squash v, and compare."""
    rng = np.random.default_rng(3)
    D, U = 3, 2
    raw = RBFPolicy(
        rng.standard_normal((12, D)), rng.standard_normal((12, U)), np.log(0.8) * np.ones((D, U))
    )
    lo, hi = -np.ones(U), 2 * np.ones(U)
    squashed = RBFPolicy(*raw.params.values(), u_min=lo, u_max=hi)
    m = 0.3 * rng.standard_normal(D)
    s, _ = random_cov(rng, D, scale=0.4)
    Mv, Sv, Cv = raw.moments(m, s)
    joint = rng.multivariate_normal(np.r_[m, Mv], np.block([[s, Cv], [Cv.T, Sv]]), N_MC)
    xs, v = joint[:, :D], joint[:, D:]
    us = (hi + lo) / 2 + (hi - lo) / 2 * (9 * np.sin(v) + np.sin(3 * v)) / 8
    M, S, C = squashed.moments(m, s)
    np.testing.assert_allclose(M, us.mean(0), atol=3e-3)
    np.testing.assert_allclose(S, np.cov(us.T, bias=True), atol=3e-3)
    np.testing.assert_allclose(C, (xs - xs.mean(0)).T @ (us - us.mean(0)) / N_MC, atol=3e-3)


@pytest.mark.parametrize("rank", [3, 1, 0])
def test_expected_cost_matches_monte_carlo_and_loss_sat(rank):
    rng = np.random.default_rng(20 + rank)
    b = 0.04
    target = np.array([0.3, 0.1, 0.2])
    obstacles = [
        (target + [0.0, 0.0, -b], (0.75 * b) ** 2 * np.eye(3), 1.0),
        (target + [0.02, 0.0, -2 * b], np.diag([1e-4, 4e-4, 2e-4]), 0.5),
    ]
    cost = Cost(target, block_widths(b), obstacles)
    m = target + 0.03 * rng.standard_normal(3)
    s, F = random_cov(rng, 3, rank, scale=0.03)
    xs = sample(rng, m, F, N_MC)
    mc = cost(xs)
    assert cost.expected(m, s) == pytest.approx(mc.mean(), abs=4 * mc.std() / np.sqrt(N_MC) + 1e-12)
    assert cost.expected(m, s) == pytest.approx(
        ref.loss_sat_mixture(target, block_widths(b), obstacles, m, s), rel=1e-12
    )


def test_cost_is_zero_at_the_target_without_obstacles_and_near_one_far_away():
    cost = Cost(np.zeros(3), block_widths(0.04))
    assert cost(np.zeros(3)) == pytest.approx(0.0, abs=1e-15)
    assert cost(np.array([1.0, 0, 0])) == pytest.approx(1.0, abs=1e-12)
    assert cost.expected(np.zeros(3), np.zeros((3, 3))) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("obstacles", [False, True])
def test_cost_with_control_coordinates_matches_monte_carlo(obstacles):
    """The target term sees y = P u + q beside x (the arm's tilt): E[c(x, u)] over a joint
    Gaussian (x, u) against sampling it."""
    rng = np.random.default_rng(31 + obstacles)
    b = 0.04
    target = np.array([0.3, 0.1, 0.2])
    obs = [(target + [0.0, 0.0, -b], (0.75 * b) ** 2 * np.eye(3), 1.0)] if obstacles else []
    P = 0.08 * np.array([[0.0, 1.7, 1.7, 1.7]])  # m per ms: 2 edges per radian of tilt
    cost = Cost(target, block_widths(b), obs, controls=(P, -P @ np.full(4, 1.5)))
    m = np.r_[target + 0.02 * rng.standard_normal(3), 1.5 + 0.05 * rng.standard_normal(4)]
    S, F = random_cov(rng, 7, scale=0.03)
    joint = sample(rng, m, F, N_MC)
    mc = cost(joint[:, :3], joint[:, 3:])
    got = cost.expected(m[:3], S[:3, :3], m[3:], S[3:, 3:], S[:3, 3:])
    assert got == pytest.approx(mc.mean(), abs=4 * mc.std() / np.sqrt(N_MC))
    assert got > cost.expected(
        m[:3], S[:3, :3], np.full(4, 1.5), np.zeros((4, 4)), np.zeros((3, 4))
    )


def test_the_exploration_spread_matches_monte_carlo():
    """``target_spread``: the mean over the widths of each target term's standard deviation,
    under a joint Gaussian (x, u) with a costed control coordinate, against sampling it; and
    the exploring cost round-trips and costs the same as the plain one."""
    import jax.numpy as jnp

    from learner.cost import target_spread

    rng = np.random.default_rng(37)
    b = 0.04
    target = np.array([0.3, 0.1, 0.2])
    P = 0.08 * np.array([[0.0, 1.7, 1.7, 1.7]])
    cost = Cost(target, block_widths(b), controls=(P, -P @ np.full(4, 1.5)), exploration=-0.3)
    m = np.r_[target + 0.03 * rng.standard_normal(3), 1.5 + 0.05 * rng.standard_normal(4)]
    S, F = random_cov(rng, 7, scale=0.03)
    joint = sample(rng, m, F, N_MC)
    d2 = ((joint[:, :3] - target) ** 2).sum(1) + (
        (joint[:, 3:] @ P.T - P @ np.full(4, 1.5)) ** 2
    ).sum(1)
    g = np.exp(-0.5 * d2[:, None] / block_widths(b) ** 2)  # (N, K)
    args = (m[:3], S[:3, :3], m[3:], S[3:, 3:], S[:3, 3:])
    got = float(target_spread(cost.arrays, *map(jnp.asarray, args)))
    assert got == pytest.approx(g.std(0).mean(), rel=5e-3)
    assert 0.05 < got < 0.5  # not a degenerate test point
    far = (target + 1.0, np.zeros((3, 3)), np.full(4, 1.5), np.zeros((4, 4)), np.zeros((3, 4)))
    assert float(target_spread(cost.arrays, *map(jnp.asarray, far))) == 0.0
    again = Cost.from_dict(cost.to_dict())
    assert again.exploration == -0.3
    plain = Cost(target, block_widths(b), controls=(P, -P @ np.full(4, 1.5)))
    assert cost.expected(*args) == plain.expected(*args)  # predicted costs stay E[c]


def test_cost_with_control_coordinates_round_trips_and_is_level_without_controls():
    P = np.array([[0.0, 1.0, 1.0, 1.0]])
    cost = Cost(np.zeros(3), block_widths(0.04), controls=(P, [-4.5]))
    again = Cost.from_dict(cost.to_dict())
    np.testing.assert_array_equal(again.ctrl_map, P)
    assert cost(np.zeros(3)) == pytest.approx(0.0, abs=1e-15)  # y at its target
    assert cost(np.zeros(3), np.full(4, 1.5)) == pytest.approx(0.0, abs=1e-15)
    assert cost(np.zeros(3), [1.5, 1.6, 1.5, 1.5]) > 0.0


def test_a_cost_without_control_coordinates_ignores_the_controls():
    cost = Cost(np.zeros(3), block_widths(0.04))
    xs = np.full((10, 3), 0.01)
    np.testing.assert_array_equal(cost(xs, np.full((10, 4), 1.5)), cost(xs))


def test_the_penalties_along_a_move_match_monte_carlo_and_the_observed_moves():
    """``path``: what the straight move x0 -> x1 adds to the cost of x1, the step's penalty
    being the mean over the move's points and its end, for jointly Gaussian (x0, x1), against
    sampling the pair; and ``Cost.path_penalties`` of observed states, against the penalties
    evaluated at the interpolated points by hand."""
    import jax.numpy as jnp

    from learner.cost import expected_path_penalty

    rng = np.random.default_rng(41)
    b = 0.04
    target = np.array([0.3, 0.1, 0.2])
    top, cov = target + [0.0, 0.0, -b], (0.75 * b) ** 2 * np.eye(3)
    path = (0.25, 0.5, 0.75)
    cost = Cost(target, block_widths(b), [(top, cov, 1.0)], path=path)
    m = np.r_[top + [-0.06, -0.04, 0.0], top + [0.06, 0.04, 0.0]]  # through the top block
    S, F = random_cov(rng, 6, scale=0.02)
    pairs = sample(rng, m, F, N_MC)

    def pen(x):
        d = x - top
        return np.exp(-0.5 * np.einsum("nd,nd->n", d, d) / cov[0, 0])

    def by_hand(x0, x1):  # the mean over the move's points and its end, less the end's
        points = [pen((1 - lam) * x0 + lam * x1) for lam in path]
        return (np.sum(points, 0) + pen(x1)) / (len(path) + 1) - pen(x1)

    mc = by_hand(pairs[:, :3], pairs[:, 3:])
    got = float(
        expected_path_penalty(
            cost.arrays, *(jnp.asarray(a) for a in (m[:3], S[:3, :3], m[3:], S[3:, 3:], S[:3, 3:]))
        )
    )
    assert got == pytest.approx(mc.mean(), abs=4 * mc.std() / np.sqrt(N_MC))
    assert got > 0.1  # the move passes the tower: not a vacuous comparison
    states = np.vstack([m[:3], target, target + 0.01, [np.nan] * 3, target])
    want = by_hand(states[:-1], states[1:])
    want[2:] = 0.0  # the moves to and from the lost state are not seen
    np.testing.assert_allclose(cost.path_penalties(states), want, rtol=1e-12)
    again = Cost.from_dict(cost.to_dict())
    np.testing.assert_array_equal(again.path, path)
    assert not Cost(target, block_widths(b), [(top, cov, 1.0)]).path_penalties(states).any()
    with pytest.raises(ValueError):
        Cost(target, block_widths(b), path=(0.0, 0.5))


def test_a_block_at_rest_pays_the_states_penalty_whatever_the_path_points():
    """A step's penalty is the mean over the move's points and its end: a block that does not
    move costs what it costs at the states only (the paper's), with 1 or 4 path points; a
    move through an obstacle costs more, as its points' mean. (A sum over the points made a
    block at rest beside an obstacle pay L+1 times the penalty.)"""
    import jax.numpy as jnp

    from learner.cost import expected_path_penalty

    b = 0.04
    target = np.array([0.3, 0.1, 0.2])
    top, cov = target + [0.0, 0.0, -b], (0.75 * b) ** 2 * np.eye(3)
    paper = Cost(target, block_widths(b), [(top, cov, 1.0)])
    rest = np.vstack([target, target, target])
    S = 1e-4 * np.eye(3)
    for path in ((0.5,), (0.2, 0.4, 0.6, 0.8)):
        cost = Cost(target, block_widths(b), [(top, cov, 1.0)], path=path)
        assert cost(target) == paper(target) > 0.3  # the penalty at the target is not small
        np.testing.assert_allclose(cost.path_penalties(rest), 0.0, atol=1e-15)
        at_rest = expected_path_penalty(cost.arrays, *map(jnp.asarray, (target, S, target, S, S)))
        assert abs(float(at_rest)) < 1e-15
        through = np.vstack([top + [-2 * b, 0, 0], top + [2 * b, 0, 0]])  # straight through it
        points = [(1 - lam) * through[0] + lam * through[1] for lam in (*path, 1.0)]
        pen = [float(np.exp(-0.5 * (p - top) @ (p - top) / cov[0, 0])) for p in points]
        step = paper(through[1]) + cost.path_penalties(through)[0]
        assert step == pytest.approx(paper(through[1]) - pen[-1] + np.mean(pen), rel=1e-12)
        assert step > paper(through[1]) + 0.4  # the middle of the move is inside the block


def test_holding_rbf_policy_holds_among_its_centres_and_lets_go_far_away():
    """``RBFPolicy.holding``: the squashed output of v among centres spread less than a
    length-scale (the GP mean of a constant: here off by up to 1.5% of the range), the
    range's centre (v = 0) far from them."""
    rng = np.random.default_rng(4)
    lo, hi = np.full(4, 0.5), np.full(4, 2.5)
    v = np.array([0.3, -0.6, 1.0, 0.0])
    centres = 0.05 * rng.standard_normal((10, 3))
    policy = RBFPolicy.holding(v, centres, np.full(3, 0.1), lo, hi)
    held = 1.5 + (9 * np.sin(v) + np.sin(3 * v)) / 8
    inside = centres[:5] + 0.01 * rng.standard_normal((5, 3))
    np.testing.assert_allclose(policy(inside), np.tile(held, (5, 1)), atol=0.03)
    np.testing.assert_allclose(policy(np.array([1.0, 1.0, 1.0])), np.full(4, 1.5), atol=1e-9)


def test_rbf_restarts_move_centres_in_their_length_scales():
    """A restart perturbs the targets by N(0, scale^2) and each centre by N(0, (scale ell)^2):
    the sample std of 4000 displacements per coordinate is within 5% of that."""
    ell = np.array([0.02, 0.05, 0.1])
    policy = RBFPolicy.holding(np.zeros(2), np.zeros((4000, 3)), ell)
    moved = policy.perturbed(np.random.default_rng(5), 0.5)
    np.testing.assert_allclose(moved.params["centres"].std(0), 0.5 * ell, rtol=0.05)
    np.testing.assert_allclose(moved.params["targets"].std(0), [0.5, 0.5], rtol=0.05)
    np.testing.assert_array_equal(moved.params["log_ell"], policy.params["log_ell"])


def test_a_learner_file_keeps_the_policys_output_map(tmp_path):
    from learner import Learner

    E, e = PLANE_MAP
    rng = np.random.default_rng(2)
    policy = LinearPolicy(
        rng.standard_normal((3, 3)), rng.standard_normal(3), [1.0] * 3, [2.0] * 3, (E, e)
    )
    learner = Learner(policy, Cost(np.zeros(3), block_widths(0.04)), np.zeros(3), 1e-4 * np.eye(3))
    learner.add_trial(rng.standard_normal((3, 3)), policy(rng.standard_normal((2, 3))))
    learner.save(tmp_path / "l.npz")
    loaded = Learner.load(tmp_path / "l.npz")
    x = rng.standard_normal(3)
    np.testing.assert_array_equal(loaded.policy(x), policy(x))
    assert loaded.policy.control_dim == 4
    np.testing.assert_array_equal(loaded.trials[0].controls, learner.trials[0].controls)
