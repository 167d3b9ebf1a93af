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
from ..experiments.folder import changed_since, resolved_settings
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


def check_folder(plan: SweepPlan, out: Path, settings: dict) -> None:
    """A folder with stored runs takes more only of its own iterations and test runs and with
    the defaults its runs had (each run's own changes are in its name): else ``SettingError``,
    before anything runs."""
    stored = out / "plan.json"
    if not (stored.exists() and any((out / "runs").glob("*.json"))):
        return
    d = json.loads(stored.read_text())
    if (d["iterations"], d["test_runs"]) != (plan.iterations, plan.test_runs):
        raise SettingError(
            f"{out} holds runs of {d['iterations']} iterations and {d['test_runs']} test runs, "
            f"not {plan.iterations} and {plan.test_runs}: give another --out"
        )
    changed = changed_since(d, settings)
    if changed:
        raise SettingError(
            f"{out} holds runs made with other defaults ({'; '.join(changed)}): a default "
            "changed since; give another --out"
        )


def main(
    plan: SweepPlan, out: Path, backend: Backend, env: dict[str, str] | None = None
) -> tuple[Path, Outcome]:
    """Run what is not stored yet, then write the summary of everything stored."""
    settings = resolved_settings()
    check_folder(plan, out, settings)
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_text(json.dumps({**plan.to_json(), "settings": settings}, indent=1))
    store = ResultStore(out / "runs")
    outcome = execute(jobs(plan), store, backend, env=env, desc="sweep")
    return write(plan, out, store), outcome
