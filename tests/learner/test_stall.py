"""A policy search that stalls is detected, and searches from the initial policy rescue it."""

import numpy as np

from learner import Cost, Learner, LearnerConfig, LinearPolicy
from learner.search import PolicySearchResult, SearchRun, stalled
from learner.toy import U_MAX, U_MIN, ToyArm, random_walk_policy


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
