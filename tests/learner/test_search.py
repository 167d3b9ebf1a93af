"""Policy search: J decreases, restarts keep the best run, the progress callback can stop it."""

import numpy as np

from learner import GP, expected_return, optimize_policy

from .test_padding import _setup


def test_policy_search_improves_keeps_the_best_restart_and_can_be_stopped():
    X, Y, lh, policy, cost, m0, S0 = _setup(seed=5, n=40)
    gp = GP(X, Y, lh)
    result = optimize_policy(gp, policy, cost, m0, S0, 10, maxiter=20, restarts=2, seed=1)
    assert len(result.runs) == 3
    assert result.J == min(r.J for r in result.runs) == result.runs[result.best_run].J
    for run in result.runs:
        assert np.all(np.diff(run.history) <= 1e-12)  # L-BFGS-B only accepts descent steps
    assert result.J < result.initial_J
    J = expected_return(gp, result.policy, cost, m0, S0, 10)
    assert abs(J - result.J) <= 1e-8 * J  # another compiled program: rounding differs

    seen = []

    def progress(restart, iteration, J):
        seen.append((restart, iteration, J))
        return iteration >= 3

    stopped = optimize_policy(
        gp, policy, cost, m0, S0, 10, maxiter=50, restarts=2, progress=progress
    )
    assert stopped.stopped and len(stopped.runs) == 1
    assert [s[1] for s in seen] == [1, 2, 3] and len(stopped.history) == 4
    assert stopped.J == min(stopped.history)
