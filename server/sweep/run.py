"""One run of a sweep, in its own process: a headless session (``pilco-lab run``'s, which is
the service's learning iteration) with the run's settings, then test runs of its final policy."""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any


def run_sweep_job(
    block: int,
    setup: int,
    seed: int,
    changes: list[list[Any]],
    iterations: int,
    test_runs: int,
) -> dict[str, Any]:
    """The random trial, ``iterations`` learning iterations (fit, improve, run), then
    ``test_runs`` runs of the final policy that are not added to the data."""
    from ..headless import next_trial, start_run
    from ..pilco_rig import default_learner_config, outcome, trial
    from ..robot.tasks import Task
    from .grid import apply

    t0 = time.perf_counter()
    rig, episode, learner_changes = apply(dict((p, v) for p, v in changes))
    config = default_learner_config(episode, seed, **learner_changes)
    run = start_run(Task(block, setup), seed, settings=rig, config=config, episode=episode)
    try:
        reports = [asdict(next_trial(run)) for _ in range(iterations + 1)]
        tests = []
        for _ in range(test_runs):
            rec = trial(
                run.robot,
                run.tracker,
                run.task,
                run.episode,
                run.learner.policy,
                kind="test",
                rng=run.rng,
                model=run.learner.model,
            )
            which = run.episode.model_controls
            tests.append(outcome(rec, run.learner, run.true_target, which).as_dict())
    finally:
        run.robot.__exit__(None, None, None)
    return {
        "block": block,
        "setup": setup,
        "seed": seed,
        "changes": {p: v for p, v in changes},
        "trials": reports,
        "distance_cm": [r["distance_cm"] for r in reports],
        "collisions": [r["collisions"] for r in reports],
        "tower_displaced": [r["tower_displaced"] for r in reports],
        "coverage": [r["coverage"] for r in reports],
        "tests": tests,
        "test_distance_cm": [t["distance_cm"] for t in tests],
        "deposits": [t["deposit"] for t in tests],
        "test_collisions": [t["collisions"] for t in tests],
        "test_tower_displaced": [t["tower_displaced"] for t in tests],
        "test_tilt_deg": [t["tilt_deg"] for t in tests],
        "seconds": time.perf_counter() - t0,
        **({"camera_survey": run.survey} if run.survey else {}),
    }
