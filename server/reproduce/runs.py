"""Running the plan: one headless run per process (the local pool or Ray), each stored as JSON
by the command's process the moment it comes back."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..experiments import folder
from ..experiments.executor import Backend, Job, Outcome, ResultStore
from ..experiments.executor import execute as run_jobs
from .plan import Plan, run_name


def _outcome(record, true_target) -> dict:
    from ..pilco_rig import outcome

    o = outcome(record, None, true_target)
    return {
        "distance_cm": o.distance_cm,
        "collisions": int(o.collisions),
        "deposit": bool(o.deposit),
        "tower_displaced": bool(o.tower_displaced),
        "tilt_deg": o.tilt_deg,
        "lost_steps": o.lost_steps,
    }


def _start(task, seed: int, changes, obstacles: bool | None = None):
    """A headless session with the plan's changed settings (``sweep.grid.apply``)."""
    from ..headless import start_run
    from ..pilco_rig import default_learner_config
    from ..sweep.grid import apply

    rig, episode, learner = apply(dict(changes))
    config = default_learner_config(episode, seed, **learner)
    return start_run(task, seed, rig, config, episode, obstacles=obstacles)


def _shared_random(seed: int, setup: int, changes=()):
    from ..pilco_rig import trial
    from ..robot.tasks import Task

    run = _start(Task(2, setup), seed, changes)
    rec = trial(run.robot, run.tracker, run.task, run.episode, None, rng=run.rng)
    run.robot.__exit__(None, None, None)
    return rec


class _Session:
    """A learner on one task's simulated world (tracker seeded, start and target captured)."""

    def __init__(
        self,
        block: int,
        setup: int,
        seed: int,
        obstacles: bool | None = None,
        learner=None,
        changes=(),
        rescue: str = "holding",
        policy: str = "previous",
    ):
        from ..robot.tasks import Task

        self.run = _start(Task(block, setup), seed, changes, obstacles)
        self.up = None  # the table's normal in the camera frame (pilco_rig.table_up)
        if learner is not None:  # transfer: this task's cost and p(x0), the old data, model and
            new = self.run.learner  # policy; stalled searches start again from this task's
            self.run.learner = learner.transfer(  # holding policy, as in a transferred session
                cost=new.cost,  # (``rescue="holding"``), or from the old policy ("previous")
                m0=new.m0,
                S0=new.S0,
                initial_policy=new.initial_policy if rescue == "holding" else None,
                cut=new.cut,
                prior=new.prior,
            )
            if policy == "holding":  # the data and the model only (Plan.transfer_policy)
                self.run.learner.policy = new.policy

    def trial(self, policy, kind: str):
        from ..pilco_rig import trial

        run = self.run
        return trial(
            run.robot,
            run.tracker,
            run.task,
            run.episode,
            policy,
            kind=kind,
            rng=run.rng,
            model=run.learner.model,
        )

    def learn(self) -> dict:
        """One learning iteration: fit, improve, one training trial (added to the data), with
        the calibration of its prediction: the coverage of the predicted 95% ellipsoids of the
        observed state (``pilco_rig.coverage``) and the observed against the predicted cost."""
        from ..db import arr
        from ..pilco_rig import coverage, improve, outcome, table_up, tower_of, trial_forecast

        learner, run = self.run.learner, self.run
        t0 = time.perf_counter()
        means, covs, costs = improve(learner)  # fit, improve, predict
        seconds = time.perf_counter() - t0
        if self.up is None:  # the table, fitted once: the camera stands still
            self.up = table_up(run.robot.camera.latest())
        tower = tower_of(  # the task's tower under the target, with or without penalties
            run.task, run.robot.settings.block.edge, run.target, [], self.up
        )
        told = trial_forecast(learner, tower, (means, covs, costs))
        predicted_observed = float(np.sum(learner.predict(observed=True)[2]))
        rec = self.trial(learner.policy, "policy")
        noise = learner.model.noise_std**2
        observed = outcome(rec, learner, controls=run.episode.model_controls).cost
        self.add_trial(rec)
        search = learner.last_search
        return {
            **_outcome(rec, self.run.true_target),
            "learn_seconds": seconds,
            "search": {  # the policy search: stalled (why), rescued (learner.improve_policy)
                "J": search.J,
                "initial_J": search.initial_J,
                "stall": search.stall,
                "rescued": search.rescued,
                "continued": search.continued,  # learner.path_continuation won
            },
            "predicted_cost": float(np.sum(costs)),
            "observed_cost": observed,
            "predicted_observed_cost": predicted_observed,
            "coverage": coverage(rec.states[1:], means, covs, noise),
            "forecast": {  # server/forecast.py, before the trial
                "collision_probability": told.collision_probability,
                "collision_bounds": told.collision_bounds,
                "distance_cm": told.distance_cm,
                "distance_interval_cm": told.distance_interval_cm,
                "tower": None  # its geometry: the report checks the observed path against it
                if tower is None
                else {"centres": arr(tower.centres), "up": arr(tower.up), "edge": tower.edge},
            },
            "n": int(len(learner.model.X)),
            "states": arr(rec.states),
        }

    def add_trial(self, rec) -> None:
        """``rec`` into the learner's data, with the controls its model learns from."""
        self.run.learner.add_trial(rec.states, rec.model_controls(self.run.episode.model_controls))

    def tests(self, n: int) -> list[dict]:
        return [
            _outcome(self.trial(self.run.learner.policy, "test"), self.run.true_target)
            for _ in range(n)
        ]

    def close(self) -> None:
        self.run.robot.__exit__(None, None, None)


def run_one(spec: tuple, plan: Plan) -> dict:
    t0 = time.perf_counter()
    kind = spec[0]
    if kind == "independent":
        _, block, seed = spec
        shared = _shared_random(seed, 1, plan.changes)
        s = _Session(block, 1, seed, changes=plan.changes)
        s.add_trial(shared)
        iterations = []
        for _ in range(plan.iterations):
            it = s.learn()
            it["tests"] = s.tests(plan.test_runs)
            iterations.append(it)
        s.close()
        out = {
            "block": block,
            "seed": seed,
            "random": _outcome(shared, s.run.true_target),
            "iterations": iterations,
            "trials": 1 + plan.iterations,
        }
    elif kind == "sequential":
        _, seed = spec
        shared = _shared_random(seed, 1, plan.changes)
        blocks, learner, trials = [], None, 1
        for block in plan.blocks:
            s = _Session(
                block,
                1,
                seed,
                learner=learner,
                changes=plan.changes,
                rescue=plan.transfer_rescue,
                policy=plan.transfer_policy,
            )
            if learner is None:
                s.add_trial(shared)
            its = []
            while len(its) < plan.iterations and not (its and plan.meets(its[-1]["tests"])):
                it = s.learn()
                it["tests"] = s.tests(plan.test_runs)
                its.append(it)
            trials += len(its)
            blocks.append(
                {
                    "block": block,
                    "iterations": its,
                    "tests": its[-1]["tests"],
                    "trials": len(its),
                    "met": plan.meets(its[-1]["tests"]),
                    "trials_so_far": trials,
                }
            )
            learner = s.run.learner
            s.close()
        out = {"seed": seed, "blocks": blocks, "trials": trials}
    else:
        _, block, seed, with_obstacles = spec
        shared = _shared_random(seed, 2, plan.changes)
        s = _Session(block, 2, seed, obstacles=with_obstacles, changes=plan.changes)
        s.add_trial(shared)
        training = [s.learn() for _ in range(plan.collision_trials)]
        out = {
            "block": block,
            "seed": seed,
            "obstacles": with_obstacles,
            "training": training,
            "tests": s.tests(plan.test_runs),
            "trials": 1 + plan.collision_trials,
        }
        s.close()
    return {"kind": kind, "name": run_name(spec), **out, "wall_seconds": time.perf_counter() - t0}


def run_reproduction_job(spec: list, plan: dict) -> dict:
    """One run in its own process (``server/experiments/executor.py``)."""
    return run_one(tuple(spec), Plan.from_dict(plan))


def execute(
    plan: Plan,
    out: Path,
    processes: int | None = None,
    backend: Backend | None = None,
    env: dict[str, str] | None = None,
) -> list[str]:
    """Run what is not stored yet, on the local pool of ``processes`` (or on ``backend``);
    returns the names of the runs done now. Failed runs are in ``runs/failed.json``."""
    return execute_plan(plan, out, backend or Backend(processes=processes), env).done


def execute_plan(
    plan: Plan, out: Path, backend: Backend, env: dict[str, str] | None = None
) -> Outcome:
    stored = out / "plan.json"
    settings = folder.resolved_settings(plan.changes)  # the defaults with the plan's changes
    held = plan  # what the folder was asked for, over every command into it
    if stored.exists() and any((out / "runs").glob("*.json")):
        d = json.loads(stored.read_text())
        before = Plan.from_dict(d)
        held = plan.joined(before)
        if before.protocol() != plan.protocol():
            raise ValueError(
                f"{out} holds runs made with {before.protocol()}, not {plan.protocol()}: "
                "give another --out"
            )
        changed = folder.changed_since(d, settings)
        if changed:
            raise ValueError(
                f"{out} holds runs made with other settings ({'; '.join(changed)}): a default "
                "changed since; give another --out, or --set the old values"
            )
    (out / "runs").mkdir(parents=True, exist_ok=True)
    stored.write_text(json.dumps({**asdict(held), "settings": settings}))
    jobs = [
        Job(
            run_name(s),
            "server.reproduce.runs:run_reproduction_job",
            {"spec": list(s), "plan": asdict(plan)},
        )
        for s in plan.runs()
    ]
    return run_jobs(jobs, ResultStore(out / "runs"), backend, env=env, desc="reproduce")


# -- aggregation and the report ----------------------------------------------------------------
