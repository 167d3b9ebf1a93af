"""A policy search that stalls is detected, and searches from the initial policy rescue it."""

from dataclasses import replace

import numpy as np
import pytest

from learner import Cost, Learner, LearnerConfig, LinearPolicy
from learner.search import PolicySearchResult, SearchRun, saturated, stalled
from learner.toy import U_MAX, U_MIN, ToyArm, random_walk_policy

from .helpers import PLANE_MAP


def _result(iterations: int, stopped: bool = False) -> PolicySearchResult:
    run = SearchRun([9.9] * (iterations + 1), 9.9, iterations + 1, "CONVERGENCE", stopped)
    return PolicySearchResult(None, run.history, 9.9, 9.9, [run], 0)


def test_a_search_that_ends_early_by_itself_is_stalled():
    assert stalled(_result(3), maxiter=150).startswith("ended after 3 of 150 iterations")
    assert stalled(_result(150), maxiter=150) is None
    assert stalled(_result(3, stopped=True), maxiter=150) is None  # the caller stopped it


def _toy_learner(stall_restarts: int, start: LinearPolicy) -> Learner:
    """The toy arm after one random trial, its policy started deep in saturation (where the
    squashing's gradient vanishes)."""
    rng = np.random.default_rng(0)
    arm = ToyArm()
    u0 = np.full(4, 1.5)
    target = arm.forward(np.array([1.8, 1.7, 1.3, 1.5]))
    m0 = arm.step(u0, rng)[1]
    config = LearnerConfig(noise_floor=0.003, policy_maxiter=60, stall_restarts=stall_restarts)
    learner = Learner(
        LinearPolicy.zeros(3, 4, U_MIN * np.ones(4), U_MAX * np.ones(4)),
        Cost(target, [0.01, 0.02, 0.04, 0.08]),
        m0,
        1e-4 * np.eye(3),
        config,
    )
    states, controls, _ = arm.rollout(random_walk_policy(u0, rng), u0, 10, rng)
    learner.add_trial(states, controls)
    learner.fit_model()
    learner.policy = start
    return learner


def test_a_stalled_search_is_rescued_from_the_initial_policy():
    saturated = LinearPolicy(
        np.zeros((4, 3)), np.full(4, np.pi / 2), U_MIN * np.ones(4), U_MAX * np.ones(4)
    )
    plain = _toy_learner(0, saturated).improve_policy()
    assert plain.stall is not None and not plain.rescued
    rescued_learner = _toy_learner(3, saturated)
    rescued = rescued_learner.improve_policy()
    assert rescued.stall == plain.stall
    assert rescued.rescued and rescued.J < plain.J - 0.5
    assert len(rescued.runs) == 1 + 3 and rescued.best_run >= 1
    assert rescued_learner.policy is rescued.policy


def test_saturation_is_the_distance_from_the_centre_in_half_ranges():
    """sat(v) = (9 sin v + sin 3v) / 8: 1 at v = pi/2, 0 at 0, 11/16 at pi/6."""
    lo, hi = np.full(4, 0.75), np.full(4, 2.25)
    b = np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi / 6])
    policy = LinearPolicy(np.zeros((4, 3)), b, lo, hi)
    assert policy.saturation(np.ones(3)) == pytest.approx([1, 0, 1, 11 / 16])
    A = np.zeros((4, 3))
    A[1, 0] = np.pi / 2  # the second output reaches its limit at x = (1, 0, 0)
    assert LinearPolicy(A, np.zeros(4), lo, hi).saturation([1, 0, 0])[1] == pytest.approx(1)
    # with an output map: the free outputs, before the map
    mapped = LinearPolicy(np.zeros((3, 3)), b[:3], lo[:3], hi[:3], output_map=PLANE_MAP)
    assert mapped.saturation(np.zeros(3)) == pytest.approx([1, 0, 1])
    assert np.all(LinearPolicy(np.zeros((4, 3)), b).saturation(np.zeros(3)) == 0)  # unsquashed
    why = saturated(policy, np.zeros(3), 0.95)
    assert why is not None and why.startswith("output 0 at 1.000 of its half range")
    assert saturated(LinearPolicy(np.zeros((4, 3)), b / 2, lo, hi), np.zeros(3), 0.95) is None


def test_a_search_that_runs_all_its_iterations_at_a_limit_is_stalled_and_rescued():
    """One output held at its limit (v = pi/2, where the squashing's gradient is 0): the
    search moves the other outputs for all its iterations, so it does not end early, but the
    policy stays at the limit and J stays high. The saturation counts as a stall, and the
    searches from the initial policy find a lower J."""
    b = np.array([np.pi / 2, 0.0, 0.0, 0.0])
    at_limit = LinearPolicy(np.zeros((4, 3)), b, U_MIN * np.ones(4), U_MAX * np.ones(4))

    def learner(stall_restarts: int, saturation_stall: float | None = 0.95) -> Learner:
        out = _toy_learner(stall_restarts, at_limit)
        out.config = replace(out.config, policy_maxiter=10, saturation_stall=saturation_stall)
        return out

    plain = learner(0).improve_policy()
    assert len(plain.runs[0].history) - 1 == 10 and stalled(plain, 10) is None
    assert plain.stall is not None and "output 0 at 1.000 of its half range" in plain.stall
    assert learner(0, None).improve_policy().stall is None  # the rule off: early ends only
    rescuing = learner(3)
    rescued = rescuing.improve_policy()
    assert rescued.stall == plain.stall and rescued.rescued
    assert rescued.J < plain.J - 0.5  # here 9.12 -> 7.85
    assert rescuing.policy.saturation(rescuing.m0).max() < 0.95


def test_saturation_stall_is_a_fraction_of_the_half_range():
    with pytest.raises(ValueError, match="saturation_stall"):
        LearnerConfig(saturation_stall=0)
    with pytest.raises(ValueError, match="saturation_stall"):
        LearnerConfig(saturation_stall=1.5)


def _obstacle_learner(path_continuation: bool, path=(1 / 3, 2 / 3)) -> Learner:
    """The toy arm after one random trial, its target 6 cm from the start with a Gaussian
    penalty of weight 3 half-way between them: the states can jump over it, the moves cross
    it, and the direct search stops before it."""
    learner = _toy_learner(0, LinearPolicy.zeros(3, 4, U_MIN * np.ones(4), U_MAX * np.ones(4)))
    target = learner.cost.target
    middle = (learner.m0 + target) / 2
    penalty = [(middle, 0.015**2 * np.eye(3), 3.0)]
    learner.cost = Cost(target, learner.cost.widths, penalty, None, path)
    learner.config = LearnerConfig(
        noise_floor=0.003, policy_maxiter=60, stall_restarts=0, path_continuation=path_continuation
    )
    return learner


def test_the_path_continuation_keeps_the_lowest_J_of_the_whole_cost():
    """The continuation adds a search on the states' cost and one on the whole cost from its
    end; what it returns is priced on the whole cost (the predicted costs, path included), and
    is never worse than the direct search."""
    plain = _obstacle_learner(False).improve_policy()
    learner = _obstacle_learner(True)
    result = learner.improve_policy()
    assert len(result.runs) == len(plain.runs) + 2
    assert result.J <= plain.J + 1e-12
    assert np.isclose(result.J, np.sum(learner.predict()[2]), rtol=1e-6)
    states_only = learner.cost.at_states_only()
    assert not states_only.path.size and len(states_only.obstacles) == 1
    # here the direct search ends at J 9.18 and the continuation at 8.88
    assert result.continued and result.J < plain.J - 0.1
    assert result.best_run == len(result.runs) - 1 and learner.policy is result.policy


def test_without_path_penalties_the_continuation_changes_nothing():
    a = _obstacle_learner(False, path=()).improve_policy()
    b = _obstacle_learner(True, path=()).improve_policy()
    assert len(b.runs) == len(a.runs) and not b.continued
    assert all(np.array_equal(a.policy.params[k], b.policy.params[k]) for k in a.policy.params)


def test_a_stop_in_the_continuation_runs_no_second_search():
    """A caller that stops the search (a cancelled job) during the continuation's first search
    gets no search on the whole cost after it."""
    learner = _obstacle_learner(True)
    direct = len(learner.improve_policy().runs) - 2  # the searches before the continuation
    learner = _obstacle_learner(True)
    result = learner.improve_policy(progress=lambda r, i, J: r >= direct)
    assert len(result.runs) == direct + 1 and result.stopped and not result.continued
