"""``pilco-lab bench sweep``: how fast the executor runs a sweep on this machine, on the local
pool with 1 and 2 processes and on a local Ray cluster, and what one task costs on each.

- Runs per minute: one small sweep (B2, setup 1, seeds 0-3, 2 learning iterations, 1 test run;
  four runs), each backend from a jax compile cache warmed by one run beforehand, so that every
  backend pays the same compilation.
- Overhead per task: ``NOOP_TASKS`` jobs that do nothing, one at a time, wall time per job:
  a fresh process (Python and the executor's imports), and the same with jax imported and its
  compile cache opened, as every run does before it starts; for Ray also the start and stop of
  the cluster, once per command.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

from ..experiments.executor import Backend, Job, ResultStore, execute

NOOP_TASKS = 10
SEEDS = (0, 1, 2, 3)


def _sweep(out: Path, backend: Backend, env: dict[str, str]) -> float:
    from ..sweep import jobs, make_plan

    plan = make_plan([2], [1], SEEDS, 2, 1, [])
    t0 = time.perf_counter()
    outcome = execute(jobs(plan), ResultStore(out / "runs"), backend, env=env, desc="bench")
    minutes = (time.perf_counter() - t0) / 60
    if outcome.failed:
        raise RuntimeError(f"bench runs failed: {outcome.failed}")
    return len(outcome.done) / minutes


def _noop(out: Path, backend: Backend, env: dict[str, str]) -> float:
    jobs = [Job(f"noop-{i}", "server.experiments.executor:noop") for i in range(NOOP_TASKS)]
    t0 = time.perf_counter()
    execute(jobs, ResultStore(out), backend, env=env, desc="no-op tasks")
    return (time.perf_counter() - t0) / NOOP_TASKS


def _ray_start_stop(cpus: int) -> float:
    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
    ray.shutdown()
    return time.perf_counter() - t0


def measure(work: Path) -> dict:
    env = {"PILCO_JAX_CACHE": str(work / "jax-cache")}
    from ..sweep import jobs, make_plan

    warm = make_plan([2], [1], [9], 2, 1, [])
    execute(jobs(warm), ResultStore(work / "warm"), Backend(processes=1), env=env, desc="warm-up")
    rows = []
    backends = [
        ("local pool, 1 process", Backend(processes=1)),
        ("local pool, 2 processes", Backend(processes=2)),
    ]
    try:
        import ray  # noqa: F401

        backends.append(("Ray (local cluster, 2 CPUs)", Backend(processes=2, ray="local")))
    except ImportError:
        pass
    for i, (label, backend) in enumerate(backends):
        runs_per_minute = _sweep(work / f"sweep-{i}", backend, env)
        one = Backend(processes=1, ray=backend.ray)
        row = {
            "backend": label,
            "runs_per_minute": runs_per_minute,
            "task_seconds": _noop(work / f"noop-{i}", one, {"PILCO_JAX_CACHE": ""}),
            "task_with_jax_seconds": _noop(work / f"noop-jax-{i}", one, env),
        }
        if backend.ray is not None:
            row["cluster_start_stop_seconds"] = _ray_start_stop(2)
        rows.append(row)
    return {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "sweep": f"B2 setup 1, seeds {SEEDS[0]}-{SEEDS[-1]}, 2 iterations, 1 test run",
        "rows": rows,
    }


def table(result: dict) -> str:
    lines = [
        f"Sweep throughput ({result['sweep']}; {result['machine']})",
        "",
        "| backend | runs per minute | empty task (s) | task importing jax (s) | "
        "cluster start + stop (s) |",
        "|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        start = r.get("cluster_start_stop_seconds")
        lines.append(
            f"| {r['backend']} | {r['runs_per_minute']:.2f} | {r['task_seconds']:.2f} | "
            f"{r['task_with_jax_seconds']:.2f} | {'-' if start is None else f'{start:.1f}'} |"
        )
    return "\n".join(lines)


def run(out: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="pilco-bench-sweep-") as tmp:
        result = measure(Path(tmp))
    text = table(result)
    print(text)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(result, indent=1))
    (out / "sweep.md").write_text(text + "\n")
    print(f"written to {out / 'sweep.json'} and {out / 'sweep.md'}")
