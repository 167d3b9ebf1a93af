"""A whole PILCO session on the simulated arm, without the web service: the paper's
Algorithm 1 on one stacking task (``pilco-lab run``).

1. Seed the tracker at the block's pixel (the simulation's projection of the block, as if the
   operator clicked it) at the start pose: the start state x_0 (the mean of p(x_0)).
2. Capture the target: the block is put on the tower's top, clicked and tracked there.
3. One random trial, then learning iterations: fit the GP, improve the policy on the model,
   run the policy on the arm. Each trial reports the true distance to the target at T,
   collisions with the tower, deposit success, and the predicted and the observed cost.

The initial policy holds the start pose (A = 0, b such that the squashed output equals the
start pulses), so the first policy search starts from "do nothing" rather than from 1.5 ms on
every servo.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from learner import Cost, Learner, LearnerConfig, LinearPolicy, block_widths, start_covariance

from .robot.config import EpisodeSettings, SimSettings, TrackerSettings
from .robot.episode import TrialRecord, run_trial
from .robot.sim import SimRobot
from .robot.tasks import Task
from .robot.tracker import Tracker

#: Lower bound on the GP's noise std (m). With ~100 points in 7-D, evidence maximisation can
#: explain the noise away with short length-scales; the paper's inferred noise was 0.5-2 cm,
#: so 5 mm is a safe prior. (tests/robot checks the noise a GP infers without this floor.)
NOISE_FLOOR = 0.005


def holding_policy(pulses, state_dim: int, u_min, u_max) -> LinearPolicy:
    """The squashed linear policy whose output is ``pulses`` whatever the state."""
    u_min, u_max = np.asarray(u_min, float), np.asarray(u_max, float)
    centre, half = (u_max + u_min) / 2, (u_max - u_min) / 2

    def sat(v):
        return (9 * np.sin(v) + np.sin(3 * v)) / 8

    b = [
        brentq(lambda v, r=r: sat(v) - r, -np.pi / 2, np.pi / 2)
        for r in np.clip((np.asarray(pulses) - centre) / half, -0.999, 0.999)
    ]
    return LinearPolicy(np.zeros((len(b), state_dim)), b, u_min, u_max)


@dataclass
class TrialReport:
    trial: int
    kind: str
    distance_cm: float  # true distance of the block centre to the target at T
    collisions: int
    deposit: bool | None
    predicted_cost: float | None  # J predicted for this trial's policy (None: random)
    observed_cost: float  # sum_t c(x_t) on the tracked states
    lost_steps: int
    seconds: float

    def line(self) -> str:
        pred = "   -  " if self.predicted_cost is None else f"{self.predicted_cost:6.2f}"
        dep = {True: "yes", False: "no", None: "-"}[self.deposit]
        return (
            f"trial {self.trial:2d} {self.kind:6s}  distance {self.distance_cm:5.2f} cm  "
            f"collisions {self.collisions:3d}  deposit {dep:3s}  cost predicted {pred}  "
            f"observed {self.observed_cost:6.2f}  lost {self.lost_steps}  "
            f"[{self.seconds:5.1f} s]"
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


def _observe(robot: SimRobot, seconds: float):
    robot.clock.sleep_until(robot.clock.now() + seconds)
    return robot.camera.latest()


def make_learner(
    task: Task,
    settings: SimSettings,
    x0,
    target,
    obstacle_centres,
    seed: int,
    episode: EpisodeSettings,
    config: LearnerConfig | None = None,
) -> Learner:
    """The learner of a task: the holding policy, the saturating cost around ``target`` with a
    Gaussian penalty of covariance (3/4 edge)^2 I per obstacle centre (the paper's tower
    blocks), p(x_0) = N(x0, (edge/4)^2 I)."""
    edge = settings.block.edge
    obstacles = [
        (np.asarray(c, float), (0.75 * edge) ** 2 * np.eye(3), 1.0) for c in obstacle_centres
    ]
    lim = settings.limits
    policy = holding_policy(task.start_pulses(settings), 3, [lim.u_min] * 4, [lim.u_max] * 4)
    config = config or LearnerConfig(horizon=episode.horizon, noise_floor=NOISE_FLOOR, seed=seed)
    return Learner(
        policy, Cost(target, block_widths(edge), obstacles), x0, start_covariance(edge), config
    )


def capture_start_and_target(
    robot: SimRobot, task: Task, tracker: Tracker, episode: EpisodeSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Seed the tracker at the start pose (x_0), then measure the target with the block
    placed on the tower's top; the block goes back into the gripper afterwards."""
    settings = robot.settings
    robot.arm.close_gripper()
    robot.arm.move_to(task.start_pulses(settings), episode.ramp)
    frame = _observe(robot, episode.observe)
    x0 = tracker.seed(frame, *robot.block_pixel()).position
    robot.world.place_block(task.target_position(settings))
    frame = _observe(robot, 0.3)
    target = Tracker(settings.block.edge, tracker.settings).seed(frame, *robot.block_pixel())
    robot.arm.close_gripper()
    return x0, target.position


def start_run(
    task: Task,
    seed: int = 0,
    settings: SimSettings | None = None,
    config: LearnerConfig | None = None,
    episode: EpisodeSettings | None = None,
    obstacles: bool | None = None,
) -> HeadlessRun:
    settings = settings or SimSettings()
    episode = episode or EpisodeSettings()
    robot = SimRobot(settings, task.n_tower, seed).__enter__()
    tracker = Tracker(settings.block.edge, TrackerSettings())
    x0, target = capture_start_and_target(robot, task, tracker, episode)
    use_obstacles = task.setup == 2 if obstacles is None else obstacles
    centres = [robot.world.to_camera(c) for c in task.obstacles(settings)] if use_obstacles else []
    learner = make_learner(task, settings, x0, target, centres, seed, episode, config)
    run = HeadlessRun(task, learner, robot, target, robot.target_state())
    run.tracker, run.episode, run.rng = tracker, episode, np.random.default_rng(seed)
    return run


def next_trial(run: HeadlessRun) -> TrialReport:
    """The random trial first, then one learning iteration (fit, improve, run) per call."""
    t0 = time.perf_counter()
    learner, robot = run.learner, run.robot
    predicted = None
    if run.trials:
        learner.fit_model()
        learner.improve_policy()
        predicted = float(np.sum(learner.predict()[2]))
        policy = learner.policy
    else:
        policy = None
    start = run.task.start_pulses(robot.settings)
    record = run_trial(
        robot.arm,
        robot.camera,
        robot.clock,
        run.tracker,
        start,
        run.episode,
        policy,
        rng=run.rng,
        truth=robot,
    )
    learner.add_trial(record.states, record.controls)
    run.trials.append(record)
    seen = record.states[1:][np.all(np.isfinite(record.states[1:]), 1)]
    costs = learner.cost(seen) if len(seen) else np.zeros(0)
    report = TrialReport(
        len(run.trials) - 1,
        record.kind,
        100 * float(np.linalg.norm(record.true_states[-1] - run.true_target)),
        int(record.collisions),
        record.deposit,
        predicted,
        float(np.sum(costs)),
        len(record.lost),
        time.perf_counter() - t0,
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
