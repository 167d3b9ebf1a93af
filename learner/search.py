"""Gradient-based policy search: scipy's L-BFGS-B on J(psi) with exact jax gradients.

Warm start from the given policy, optional random restarts (the start perturbed by N(0, scale^2)
on every parameter; the run with the lowest predicted J wins), a history of J per L-BFGS
iteration, and a progress callback that may stop the search early (return True).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np
import scipy.optimize as sopt

from .arrays import ArrayLike
from .cost import Cost
from .gp import GP, finite_or_penalty
from .policies import Policy
from .trajectory import StepLimit, _check, flatten, objective_and_grad, param_spec

#: ``progress(restart, iteration, J) -> stop?`` called after every L-BFGS iteration.
Progress = Callable[[int, int, float], bool | None]
Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]  # x -> (J, dJ/dx)


@dataclass
class SearchRun:
    """One L-BFGS-B run: J at the start and after each iteration, and how it ended."""

    history: list[float]
    J: float
    evaluations: int
    message: str
    stopped: bool = False


@dataclass
class PolicySearchResult:
    policy: Policy
    history: list[float]  # J before the first and after each L-BFGS iteration of the best run
    J: float
    initial_J: float
    runs: list[SearchRun] = field(default_factory=list)
    best_run: int = 0
    stall: str | None = None  # why the search from the current policy looked stuck (if it did)
    rescued: bool = False  # a search from the initial policy found a lower J
    continued: bool = False  # the path continuation found it (Learner's path_continuation)

    @property
    def stopped(self) -> bool:
        return any(r.stopped for r in self.runs)


#: A search that ends by itself before this fraction of its iterations is suspected stuck:
#: L-BFGS-B stopping on a zero projected gradient with the policy saturated and J on the
#: saturating cost's plateau. Converged searches on the arm use all their iterations.
STALL_FRACTION = 0.5


def stalled(result: PolicySearchResult, maxiter: int) -> str | None:
    """Why ``result`` looks like a stuck search, or None."""
    run = result.runs[result.best_run]
    iterations = len(run.history) - 1
    if run.stopped or iterations >= STALL_FRACTION * maxiter:
        return None
    return f"ended after {iterations} of {maxiter} iterations ({run.message}), J = {result.J:.3g}"


def saturated(policy: Policy, state: ArrayLike, limit: float) -> str | None:
    """Why ``policy`` looks held at its limits, or None: an output at ``state`` (the predicted
    mean of x_{T-1}, whose control sets x_T) beyond ``limit`` of its half range from the
    centre (``Policy.saturation``). The search cannot leave such a policy (the squashing's
    gradient vanishes at the limit) even where it runs all its iterations. On the arm no
    target needs a servo near a limit; a task whose goal does needs a ``limit`` nearer 1."""
    level = policy.saturation(state)
    worst = int(np.argmax(level))
    if level[worst] < limit:
        return None
    return f"output {worst} at {level[worst]:.3f} of its half range at the last step"


class _Stop(Exception):
    pass


def _run(
    f: Objective, x0: np.ndarray, maxiter: int, progress: Progress | None, restart: int
) -> tuple[np.ndarray, SearchRun]:
    evals = [0]

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        evals[0] += 1
        return f(x)

    J0 = fun(x0)[0]
    history = [J0]
    best_x, best_J = x0, J0

    def cb(intermediate_result: sopt.OptimizeResult) -> None:
        nonlocal best_x, best_J
        J = float(intermediate_result.fun)
        history.append(J)
        if best_J > J:
            best_x, best_J = np.array(intermediate_result.x), J
        if progress is not None and progress(restart, len(history) - 1, J):
            raise _Stop

    try:
        res = sopt.minimize(
            fun, x0, jac=True, method="L-BFGS-B", callback=cb, options={"maxiter": maxiter}
        )
        if res.fun <= best_J:
            best_x, best_J = res.x, float(res.fun)
        return best_x, SearchRun(history, best_J, evals[0], str(res.message))
    except _Stop:
        return best_x, SearchRun(history, best_J, evals[0], "stopped by caller", True)


def optimize_policy(
    gp: GP,
    policy: Policy,
    cost: Cost,
    m0: ArrayLike,
    S0: ArrayLike,
    horizon: int,
    *,
    maxiter: int = 150,
    restarts: int = 0,
    restart_scale: float = 1.5,
    seed: int = 0,
    progress: Progress | None = None,
    cut: StepLimit | None = None,
) -> PolicySearchResult:
    """Minimise J(psi) = sum_t E[c(x_t)] over the policy parameters, starting from ``policy``.

    ``restarts`` extra runs start from ``policy.perturbed(rng, restart_scale)``; the policy
    with the lowest predicted J over all runs is returned. ``cut``: J predicted with the
    driver's cut of the commands (``trajectory.StepLimit``).
    """
    m, D = _check(gp, policy, m0)
    S0j = jnp.asarray(np.asarray(S0, float).reshape(D, D))
    spec = param_spec(policy)
    kind, squash, bounds = type(policy).raw_moments, policy.squashed, policy.bounds
    model, carr, m0j = gp.mm_arrays(), cost.arrays, jnp.asarray(m)

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        return finite_or_penalty(
            *objective_and_grad(
                kind,
                squash,
                spec,
                int(horizon),
                jnp.asarray(x),
                bounds,
                model,
                carr,
                m0j,
                S0j,
                cut,
            )
        )

    rng = np.random.default_rng(seed)
    starts = [policy] + [policy.perturbed(rng, restart_scale) for _ in range(restarts)]
    best_x: np.ndarray | None = None
    best_i, runs = 0, []
    for i, start in enumerate(starts):
        x, run = _run(f, flatten(start.params, spec), maxiter, progress, i)
        runs.append(run)
        if best_x is None or run.J < runs[best_i].J:
            best_x, best_i = x, i
        if run.stopped:
            break
    assert best_x is not None  # starts holds at least the policy itself
    sizes = [int(np.prod(s)) for _, s in spec]
    parts = np.split(best_x, np.cumsum(sizes)[:-1])
    best = policy.with_params({name: p.reshape(shape) for (name, shape), p in zip(spec, parts)})
    return PolicySearchResult(
        best, runs[best_i].history, runs[best_i].J, runs[0].history[0], runs, best_i
    )
