"""``pilco-lab sweep``: headless sessions on the simulated arm over a grid of settings, seeds,
blocks and setups, to tell whether a change helps across seeds or stays inside their spread.

Each run (``run.run_sweep_job``) is one process on the local pool or one Ray task
(``server/experiments/executor.py``) and is stored under ``<out>/runs/`` when it finishes, so a
rerun of the same command resumes. Then ``results.json``, ``summary.md`` and ``summary.png``
(``summary.py``) are written from what is stored.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..experiments.executor import Backend, Job, Outcome, ResultStore, execute
from .grid import RunSpec, SettingError, SweepPlan, make_plan, parse_set
from .summary import write

__all__ = ["RunSpec", "SettingError", "SweepPlan", "jobs", "main", "make_plan", "parse_set"]


def jobs(plan: SweepPlan) -> list[Job]:
    return [
        Job(
            spec.name,
            "server.sweep.run:run_sweep_job",
            {
                "block": spec.block,
                "setup": spec.setup,
                "seed": spec.seed,
                "changes": [list(c) for c in spec.changes],
                "iterations": plan.iterations,
                "test_runs": plan.test_runs,
            },
        )
        for spec in plan.runs()
    ]


def main(
    plan: SweepPlan, out: Path, backend: Backend, env: dict[str, str] | None = None
) -> tuple[Path, Outcome]:
    """Run what is not stored yet, then write the summary of everything stored."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_text(json.dumps(plan.to_json(), indent=1))
    store = ResultStore(out / "runs")
    outcome = execute(jobs(plan), store, backend, env=env, desc="sweep")
    return write(plan, out, store), outcome
