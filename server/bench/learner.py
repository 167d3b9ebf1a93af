"""``pilco-lab bench learner``: the learner's speed on the arm's shape (D = 7, E = 3, T = 10).

For each data size it measures compile time (cold, and from jax's persistent cache in a fresh
process), J, J + gradient, one whole policy optimisation and one GP fit, plus the plain-numpy
forward pass of J (learner.reference) as a yardstick, both timed alike (best of 7 batches).
Wall and CPU time are both reported; pin to one core (``taskset -c 0`` or ``--cpu 0``) for
numbers that mean something on a VM.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIZES = (50, 100, 200, 400)
HORIZON = 10


def _data(n: int, seed: int = 0):
    """n transitions of the toy arm from random-walk trials (the learner's real input shape)."""
    from learner.toy import ToyArm, random_walk_policy

    rng = np.random.default_rng(seed)
    arm, X, Y = ToyArm(), [], []
    while sum(len(x) for x in X) < n:
        states, controls, _ = arm.rollout(
            random_walk_policy([1.5] * 4, rng), [1.5] * 4, HORIZON, rng
        )
        X.append(np.hstack([states[:-1], controls]))
        Y.append(np.diff(states, axis=0))
    return np.vstack(X)[:n], np.vstack(Y)[:n]


def _problem(n: int, sparse_threshold: int = 400, n_inducing: int = 200):
    from learner import Cost, LinearPolicy, block_widths, fit_dynamics, start_covariance

    X, Y = _data(n)
    t0 = time.perf_counter()
    gp = fit_dynamics(
        X, Y, sparse_threshold=sparse_threshold, n_inducing=n_inducing, noise_floor=0.003
    )
    first_fit = time.perf_counter() - t0
    policy = LinearPolicy.zeros(3, 4, 0.75 * np.ones(4), 2.25 * np.ones(4))
    target = np.array([0.12, 0.08, 0.1])
    cost = Cost(
        target, block_widths(0.04), [(target - [0, 0, 0.04], (0.75 * 0.04) ** 2 * np.eye(3), 1.0)]
    )
    m0 = np.array([0.187, 0.0, 0.124])
    return X, Y, gp, policy, cost, m0, start_covariance(0.04), first_fit


def _timed(f, repeat: int, batches: int = 7):
    """Wall and CPU seconds per call: the fastest of ``batches`` batches of ``repeat`` calls
    (as ``timeit`` advises: on a shared VM the slower batches measure the neighbours)."""
    f()
    best = (float("inf"), float("inf"))
    for _ in range(batches):
        w, c = time.perf_counter(), time.process_time()
        for _ in range(repeat):
            f()
        best = min(best, ((time.perf_counter() - w) / repeat, (time.process_time() - c) / repeat))
    return best


def _compile_seconds(n: int, problem=None) -> float:
    """Time to the first J + gradient of a fresh shape (compilation dominates)."""
    import jax.numpy as jnp

    from learner.trajectory import flatten, objective_and_grad, param_spec

    _, _, gp, policy, cost, m0, S0, _ = problem or _problem(n)
    spec = param_spec(policy)
    t0 = time.perf_counter()
    _, g = objective_and_grad(
        type(policy).raw_moments,
        True,
        spec,
        HORIZON,
        jnp.asarray(flatten(policy.params, spec)),
        policy.bounds,
        gp.mm_arrays(),
        cost.arrays,
        m0,
        S0,
    )
    g.block_until_ready()
    return time.perf_counter() - t0


def _cached_compile_seconds(n: int, cache: str) -> float:
    """The same in a new process that finds the shape in the persistent cache."""
    code = (
        "import sys; from learner import enable_compilation_cache as e; e(sys.argv[1]);"
        "from server.bench.learner import _compile_seconds as c; print(c(int(sys.argv[2])))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, cache, str(n)],
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ},
    )
    return float(out.stdout.strip().splitlines()[-1])


def measure(n: int, cache: str, repeat: int = 20) -> dict:
    import jax.numpy as jnp

    from learner import StepLimit, optimize_policy, reference
    from learner._jax import jit
    from learner.trajectory import _objective, flatten, objective_and_grad, param_spec

    problem = _problem(n)
    X, Y, gp, policy, cost, m0, S0, _ = problem
    cold = _compile_seconds(n, problem)
    cached = _cached_compile_seconds(n, cache)
    spec = param_spec(policy)
    args = (type(policy).raw_moments, True, spec, HORIZON)
    x = jnp.asarray(flatten(policy.params, spec))
    rest = (policy.bounds, gp.mm_arrays(), cost.arrays, jnp.asarray(m0), jnp.asarray(S0))
    forward = jit(_objective, static_argnums=(0, 1, 2, 3))
    J = _timed(lambda: forward(*args, x, *rest).block_until_ready(), repeat)
    JG = _timed(lambda: objective_and_grad(*args, x, *rest)[1].block_until_ready(), repeat)
    cut = StepLimit.of(policy(m0), 0.3)  # the driver's cut predicted (model_controls "cut")
    objective_and_grad(*args, x, *rest, cut)[1].block_until_ready()  # compiled apart
    JGc = _timed(lambda: objective_and_grad(*args, x, *rest, cut)[1].block_until_ready(), repeat)
    w, c = time.perf_counter(), time.process_time()
    result = optimize_policy(gp, policy, cost, m0, S0, HORIZON, maxiter=150)
    opt = (time.perf_counter() - w, time.process_time() - c)
    w, c = time.perf_counter(), time.process_time()
    type(gp).fit(
        X,
        Y,
        init=gp.log_hyp,
        noise_floor=0.003,
        **({"inducing": gp.inducing} if hasattr(gp, "inducing") else {}),
    )
    fit = (time.perf_counter() - w, time.process_time() - c)
    mm = gp.mm_arrays()
    arrays = tuple(np.asarray(a) for a in (mm.centres, mm.beta, mm.iK, mm.log_hyp))
    centre, half, _ = policy.bounds

    def numpy_j():
        reference.expected_return(
            arrays,
            policy.A,
            policy.b,
            half,
            cost.target,
            cost.widths,
            cost.obstacles,
            m0,
            S0,
            HORIZON,
            u_center=centre,
        )

    ref = _timed(numpy_j, max(2, repeat // 5))
    return {
        "n": n,
        "model": type(gp).__name__,
        "centres": int(mm.centres.shape[0]),
        "compile_cold_s": cold,
        "compile_cached_s": cached,
        "J_ms": 1e3 * J[0],
        "J_cpu_ms": 1e3 * J[1],
        "J_grad_ms": 1e3 * JG[0],
        "J_grad_cpu_ms": 1e3 * JG[1],
        "J_grad_cut_ms": 1e3 * JGc[0],
        "optimize_s": opt[0],
        "optimize_cpu_s": opt[1],
        "optimize_iterations": len(result.history) - 1,
        "optimize_evaluations": result.runs[result.best_run].evaluations,
        "gp_fit_s": fit[0],
        "gp_fit_cpu_s": fit[1],
        "numpy_J_ms": 1e3 * ref[0],
        "numpy_J_cpu_ms": 1e3 * ref[1],
    }


COLUMNS = [
    ("n", "n"),
    ("model", "model"),
    ("centres", "points in moments"),
    ("compile_cold_s", "compile cold (s)"),
    ("compile_cached_s", "compile cached (s)"),
    ("J_ms", "J (ms)"),
    ("J_grad_ms", "J+grad (ms)"),
    ("J_grad_cpu_ms", "J+grad CPU (ms)"),
    ("J_grad_cut_ms", "J+grad with the cut (ms)"),
    ("numpy_J_ms", "numpy J (ms)"),
    ("optimize_s", "policy opt (s)"),
    ("optimize_iterations", "opt iters"),
    ("gp_fit_s", "GP fit (s)"),
]


def table(rows: list[dict]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    head = "| " + " | ".join(h for _, h in COLUMNS) + " |"
    sep = "|" + "---|" * len(COLUMNS)
    body = ["| " + " | ".join(fmt(r[k]) for k, _ in COLUMNS) + " |" for r in rows]
    return "\n".join([head, sep, *body])


def run(out: Path, sizes=SIZES, cpu: int | None = None) -> list[dict]:
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    rows = []
    with tempfile.TemporaryDirectory(prefix="pilco-bench-cache-") as cache:
        from learner import enable_compilation_cache

        enable_compilation_cache(cache)  # cold here, then cached for the subprocess
        for n in sizes:
            rows.append(measure(n, cache))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    text = table(rows)
    meta = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "horizon": HORIZON,
        "D": 7,
        "E": 3,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "learner.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    (out / "learner.md").write_text(text + "\n")
    print("\n" + text)
    print(f"\nwritten to {out / 'learner.json'} and {out / 'learner.md'}")
    return rows
