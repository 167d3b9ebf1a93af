"""A whole PILCO session on the simulated arm, without the web service: the paper's
Algorithm 1 on one stacking task (``pilco-lab run``).

1. Seed the tracker at the block's pixel (the simulation's projection of the block, as if the
   operator clicked it) at the start pose: the start state x_0 (the mean of p(x_0)).
2. Capture the target: the block is put on the tower's top, clicked and tracked there.
3. One random trial, then learning iterations: fit the GP, improve the policy on the model,
   run the policy on the arm. Each trial reports the true distance to the target at T,
   collisions with the tower, deposit success, and the predicted and the observed cost.

The pieces are those of ``server/pilco_rig.py``, which the service's worker runs too.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from learner import Learner, LearnerConfig

from .pilco_rig import (
    capture_start_and_target,
    coverage,
    improve,
    make_learner,
    outcome,
    trial,
)
from .robot.config import EpisodeSettings, RigSettings, TrackerSettings
from .robot.episode import TrialRecord
from .robot.sim import SimRobot
from .robot.survey import CameraPose, run_survey
from .robot.tasks import Task
from .robot.tracker import Tracker


@dataclass
class TrialReport:
    trial: int
    kind: str
    distance_cm: float  # true distance of the block centre to the target at T
    collisions: int
    deposit: bool | None
    predicted_cost: float | None  # J predicted for this trial's policy (None: random)
    observed_cost: float | None  # sum_t c(x_t, u_t-1) on the tracked states (None: none)
    lost_steps: int
    seconds: float
    # the policy trials' calibration (pilco_rig.coverage): the tracked states in the predicted
    # 95% ellipsoids of the observation (GP noise included), the true states in the latent ones
    coverage: float | None = None
    coverage_true: float | None = None
    # the policy search before the trial: L-BFGS-B iterations of the best run, and how it ended
    search_iterations: int | None = None
    search_message: str | None = None
    search_stall: str | None = None  # why the search from the current policy looked stuck
    search_rescued: bool | None = None  # a search from the initial policy did better
    search_continued: bool | None = None  # the path continuation did better (path_continuation)
    tower_displaced: bool | None = None  # a tower block moved > 3 mm or 3 deg
    # J of the observed states (the model's noise added): what observed_cost estimates
    predicted_observed_cost: float | None = None
    # the model this trial's policy was learned on: its noise std per axis and sf / sn
    model_noise_cm: list[float] | None = None
    model_snr: list[float] | None = None
    tilt_deg: float | None = None  # the held block's tilt from level at T
    clamped: int = 0  # steps whose command the driver's limits cut (unmodelled dynamics)

    def line(self) -> str:
        pred = "   -  " if self.predicted_cost is None else f"{self.predicted_cost:6.2f}"
        dep = {True: "yes", False: "no", None: "-"}[self.deposit]
        moved = {True: "moved", False: "still", None: "-"}[self.tower_displaced]
        cov = "  -  " if self.coverage is None else f"{100 * self.coverage:3.0f}%"
        obs = "   -  " if self.observed_cost is None else f"{self.observed_cost:6.2f}"
        return (
            f"trial {self.trial:2d} {self.kind:6s}  distance {self.distance_cm:5.2f} cm  "
            f"collisions {self.collisions:3d}  tower {moved:5s}  deposit {dep:3s}  "
            f"cost predicted {pred}  "
            f"observed {obs}  in 95% ellipsoids {cov}  "
            f"lost {self.lost_steps}  [{self.seconds:5.1f} s]"
        )


@dataclass
class HeadlessRun:
    task: Task
    learner: Learner
    robot: SimRobot
    target: np.ndarray  # measured target (camera frame)
    true_target: np.ndarray
    trials: list[TrialRecord] = field(default_factory=list)
    reports: list[TrialReport] = field(default_factory=list)
    survey: dict | None = None  # the camera survey's report (episode.prior_camera = "survey")


def start_run(
    task: Task,
    seed: int = 0,
    settings: RigSettings | None = None,
    config: LearnerConfig | None = None,
    episode: EpisodeSettings | None = None,
    obstacles: bool | None = None,
) -> HeadlessRun:
    settings = settings or RigSettings()
    episode = episode or EpisodeSettings()
    robot = SimRobot(settings, task.n_tower, seed).__enter__()
    tracker = Tracker(settings.block.edge, TrackerSettings())
    x0, target = capture_start_and_target(robot, task, tracker, episode)
    survey = None
    if episode.prior_camera == "survey":  # as the real arm would: the tracker is seeded
        survey = run_survey(
            robot.arm,
            robot.camera,
            robot.clock,
            tracker,
            task,
            settings,
            episode.ramp,
            episode.observe,
        )
    if obstacles is None:
        obstacles = episode.tower_penalties
    use_obstacles = task.setup == 2 if obstacles is None else obstacles
    centres = [robot.to_camera(c) for c in task.obstacles(settings)] if use_obstacles else []
    camera = None if survey is None else survey.pose
    learner = make_learner(task, settings, x0, target, centres, seed, episode, config, camera)
    run = HeadlessRun(task, learner, robot, target, robot.target_state())
    run.tracker, run.episode, run.rng = tracker, episode, np.random.default_rng(seed)
    run.survey = None if survey is None else survey.report(CameraPose.of_settings(settings))
    return run


def next_trial(run: HeadlessRun) -> TrialReport:
    """The random trial first, then one learning iteration (fit, improve, run) per call."""
    t0 = time.perf_counter()
    learner, robot = run.learner, run.robot
    predicted, policy, prediction = None, None, None
    if run.trials:
        prediction = improve(learner)
        predicted = float(np.sum(prediction[2]))
        policy = learner.policy
    record = trial(
        robot, run.tracker, run.task, run.episode, policy, rng=run.rng, model=learner.model
    )
    calibration: dict = {}
    if prediction is not None:
        means, covs, _ = prediction
        search = learner.last_search
        calibration = {
            "coverage": coverage(record.states[1:], means, covs, learner.model.noise_std**2),
            "coverage_true": None
            if record.true_states is None
            else coverage(record.true_states[1:], means, covs),
            "search_iterations": len(search.history) - 1,
            "search_message": search.runs[search.best_run].message,
            "search_stall": search.stall,
            "search_rescued": search.rescued,
            "search_continued": search.continued,
            "predicted_observed_cost": float(np.sum(learner.predict(observed=True)[2])),
            "model_noise_cm": [float(v) for v in 100 * learner.model.noise_std],
            "model_snr": [float(v) for v in learner.model.snr],
        }
    which = run.episode.model_controls
    learner.add_trial(record.states, record.model_controls(which))
    run.trials.append(record)
    out = outcome(record, learner, run.true_target, which)
    report = TrialReport(
        len(run.trials) - 1,
        record.kind,
        out.distance_cm,
        int(out.collisions),
        out.deposit,
        predicted,
        out.cost,
        out.lost_steps,
        time.perf_counter() - t0,
        **calibration,
        tower_displaced=out.tower_displaced,
        tilt_deg=out.tilt_deg,
        clamped=out.clamped,
    )
    run.reports.append(report)
    return report


def save_run(run: HeadlessRun, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    run.learner.save(out / "learner.npz")
    trials = [
        {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(t).items()}
        for t in run.trials
    ]
    (out / "trials.json").write_text(
        json.dumps(
            {
                "task": {"block": run.task.block, "setup": run.task.setup},
                "target": run.target.tolist(),
                "true_target": run.true_target.tolist(),
                "settings": run.robot.settings.model_dump(),
                "camera_survey": run.survey,
                "trials": trials,
                "reports": [vars(r) for r in run.reports],
            },
            indent=1,
        )
    )
    return out


def run_session(
    task: Task,
    iterations: int,
    seed: int = 0,
    on_trial: Callable[[TrialReport], None] | None = None,
    **kw,
) -> HeadlessRun:
    run = start_run(task, seed, **kw)
    for _ in range(iterations):
        report = next_trial(run)
        if on_trial is not None:
            on_trial(report)
    return run
