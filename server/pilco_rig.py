"""PILCO on a rig, written once: the learner of a task, the capture of its start state and
target, one learning iteration and one trial, and a trial's outcome. The session worker (the
service), ``pilco-lab run`` (``server/headless.py``), the reproduction and the benchmarks all
call these, on the simulation or the real arm.

The initial policy holds the start pose (A = 0, b such that the squashed output equals the
start pulses), so the first policy search starts from "do nothing" rather than from 1.5 ms on
every servo.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import brentq
from scipy.stats import chi2

from learner import (
    Cost,
    Learner,
    LearnerConfig,
    LinearPolicy,
    Policy,
    RBFPolicy,
    StepLimit,
    block_widths,
    start_covariance,
)

from .cost_field import penalties
from .forecast import Forecast, Tower, forecast
from .robot import kinematics
from .robot.config import EpisodeSettings, RigSettings
from .robot.episode import TrialRecord, run_trial
from .robot.survey import CameraPose
from .robot.tasks import Task
from .robot.tracker import Tracker

if TYPE_CHECKING:  # the real arm's worker never loads MuJoCo
    from .robot.sim import SimRobot

#: Lower bound on the GP's noise std (m). With ~100 points in 7-D, evidence maximisation can
#: explain the noise away with short length-scales; the paper's inferred noise was 0.5-2 cm,
#: so 5 mm is a safe prior. (tests/robot checks the noise a GP infers without this floor.)
NOISE_FLOOR = 0.005

#: The 95% ellipsoid of a 3-D Gaussian: Mahalanobis distance^2 up to chi^2_3's 95% quantile.
ELLIPSOID_95 = float(chi2.ppf(0.95, 3))


def default_learner_config(episode: EpisodeSettings, seed: int, **changes) -> LearnerConfig:
    """The learner's settings on a rig: the episode's horizon, the noise floor, the seed;
    ``changes`` replace any of them but the horizon and the seed (a sweep's ``learner.*``)."""
    base = LearnerConfig(horizon=episode.horizon, noise_floor=NOISE_FLOOR, seed=seed)
    return replace(base, **changes)


def holding_policy(pulses, state_dim: int, u_min, u_max, output_map=None) -> LinearPolicy:
    """The squashed linear policy whose output is ``pulses`` whatever the state (before its
    ``output_map``, if given)."""
    u_min, u_max = np.asarray(u_min, float), np.asarray(u_max, float)
    centre, half = (u_max + u_min) / 2, (u_max - u_min) / 2

    def sat(v):
        return (9 * np.sin(v) + np.sin(3 * v)) / 8

    b = [
        brentq(lambda v, r=r: sat(v) - r, -np.pi / 2, np.pi / 2)
        for r in np.clip((np.asarray(pulses) - centre) / half, -0.999, 0.999)
    ]
    return LinearPolicy(np.zeros((len(b), state_dim)), b, u_min, u_max, output_map)


def initial_policy(
    task: Task, settings: RigSettings, episode: EpisodeSettings, x0, target, seed: int
) -> Policy:
    """The policy of the first search, holding a pose: the trial's start pose or, with
    ``episode.initial_pose = "upright"``, setup 1's start: above the whole tower with the
    default ``shared_start``, else 6 cm above the block's own target. (The paper's psi = 0
    commands the centre of its control range, which we read as its upright start; ours is
    an L-shaped pose.) It is ``holding_policy`` (the
    paper's linear form, ``episode.policy = "linear"``) or the RBF policy of
    ``episode.rbf_basis`` basis functions with the same held output (``RBFPolicy.holding``).
    Its centres lie on the straight line from x_0 to the target, each moved by N(0, b^2) in
    every coordinate (the seed's draws), with length-scales b + |target - x_0| / 2 per
    coordinate: wide enough to hold among the centres, short enough to bend on the way.
    With ``episode.wrist = "level"`` it outputs the first three pulses, and the wrist's follows
    (``kinematics.level_map``; the start poses are level)."""
    lim = settings.limits
    pose = task if episode.initial_pose == "start" else Task(task.block, 1)
    pulses, n, level = pose.start_pulses(settings), 4, None
    if episode.wrist == "level":
        pulses, n, level = pulses[:3], 3, kinematics.level_map(settings.servo)
    linear = holding_policy(pulses, 3, [lim.u_min] * n, [lim.u_max] * n, level)
    if episode.policy == "linear":
        return linear
    x0, target = np.asarray(x0, float), np.asarray(target, float)
    edge = settings.block.edge
    rng = np.random.default_rng(seed)
    lam = rng.uniform(0, 1, (episode.rbf_basis, 1))
    centres = x0 + lam * (target - x0) + edge * rng.standard_normal((episode.rbf_basis, 3))
    ell = edge + np.abs(target - x0) / 2
    return RBFPolicy.holding(linear.b, centres, ell, linear.u_min, linear.u_max, level)


def _observe(robot: SimRobot, seconds: float):
    robot.clock.sleep_until(robot.clock.now() + seconds)
    return robot.camera.latest()


def make_learner(
    task: Task,
    settings: RigSettings,
    x0,
    target,
    obstacle_centres,
    seed: int,
    episode: EpisodeSettings,
    config: LearnerConfig | None = None,
    camera: CameraPose | None = None,
) -> Learner:
    """The learner of a task: the holding policy (``initial_policy``), the saturating cost
    around ``target`` with the tower's penalties at the obstacle centres, of the shape
    ``episode.tower_penalty`` (``cost_field.penalties``),
    charged also at ``episode.path_points`` evenly spaced points of each move, and, with
    ``episode.tilt_scale`` > 0, the held block's tilt as a costed coordinate of the controls,
    and the search's optimism ``episode.exploration``; p(x_0) = N(x0, (edge/4)^2 I). With
    ``episode.model_controls = "cut"`` the predictions cut the policy's outputs to
    ``limits.max_step`` from the last command, from the start pose's pulses on, as the driver
    does (``learner.trajectory.StepLimit``); with ``episode.kinematic_prior`` > 0 the model's
    prior mean is the kinematics' (``kinematic_prior``), seen from ``camera`` (default: the
    pose ``settings.camera`` states)."""
    edge = settings.block.edge
    obstacles = penalties(obstacle_centres, edge, episode.tower_penalty, target)
    policy = initial_policy(task, settings, episode, x0, target, seed)
    config = config or default_learner_config(episode, seed)
    controls = control_coordinates(task, settings, episode)
    path = np.arange(1, episode.path_points + 1) / (episode.path_points + 1)
    cost = Cost(target, block_widths(edge), obstacles, controls, path, episode.exploration)
    cut = None
    if episode.model_controls == "cut":
        cut = StepLimit.of(task.start_pulses(settings), settings.limits.max_step)
    prior = kinematic_prior(
        task, settings, episode.kinematic_prior, episode.kinematic_prior_form, camera
    )
    return Learner(policy, cost, x0, start_covariance(edge), config, cut, prior)


def target_linearization(task: Task, settings: RigSettings):
    """(goal, P, q): the task's target (arm frame) and the kinematics linearized at its pose
    (the inverse kinematics, wrist down): the block at ``P u + q`` for pulses u."""
    goal = task.target_position(settings)
    u_goal = kinematics.degrees_to_pulses(kinematics.inverse(goal, settings.arm), settings.servo)
    return (goal, *kinematics.position_map(u_goal, settings.servo, settings.arm))


def kinematic_prior(
    task: Task,
    settings: RigSettings,
    fraction: float,
    form: str,
    camera: CameraPose | None = None,
):
    """The GP's prior mean of a step ``x_t - x_{t-1}`` at ``(x_{t-1}, u_{t-1})`` (camera frame):
    ``fraction * (k(u) - x)``, ``k(u) = R^T (p(u) - c)`` where the kinematics put the block for
    pulses u, seen from the camera at c with axes R. ``form``: ``"linearized"``, p linearized
    at the target's pose (``kinematics.position_map``), as (W, w) with W (3, 3 + 4);
    ``"exact"``, the whole forward kinematics as sines of the pulses
    (``kinematics.forward_sinusoids``), as (W, w, B, Omega, phi) (``learner.gp.Mean``), whose
    moments at a Gaussian input are as exact as the GP's. None for ``fraction`` 0."""
    if not fraction:
        return None
    pose = camera or CameraPose.of_settings(settings)
    R, c = pose.rotation, pose.centre
    if form == "exact":
        o, B, Omega, phi = kinematics.forward_sinusoids(settings.servo, settings.arm)
        W = fraction * np.hstack([-np.eye(3), np.zeros((3, 4))])
        freq = np.hstack([np.zeros((len(Omega), 3)), Omega])
        return W, fraction * R.T @ (o - c), fraction * R.T @ B, freq, phi
    _, P, q = target_linearization(task, settings)
    W = fraction * np.hstack([-np.eye(3), R.T @ P])
    return W, fraction * R.T @ (q - c)


def control_coordinates(task: Task, settings: RigSettings, episode: EpisodeSettings):
    """The cost's control coordinates ``y = P u + q`` (m, target 0), or None (the paper):

    - tilt: ``tilt_scale * tilt(u)``, the pitch the pulses give the hand;
    - aim: ``aim_scale * (h(u) - h* - aim_clearance)``, the height h(u) the pulses would hold
      the block at (the kinematics linearized at the target's pulses) above the target's
      height h* and the clearance. The tower stops a block commanded below the target at the
      target's height, so without it the learner sees no cost in aiming into the tower, and a
      block that reaches the top face's height short of the target drags the top block along
      (docs/experiments.md). h* is (n + 1/2) block edges over the table for a tower of n,
      which the real arm knows as well as the simulation does;
    - horizontal aim: ``aim_horizontal * (p_xy(u) - p*_xy)``, where the pulses would hold the
      block beside the target (the same linearization; arm frame). The model predicts a pose
      its trials never visited as one that does not reach the target, so without it a search
      settles where the data end, 2-3 cm short, though the target's pose lands the block
      within 1.2 cm (docs/experiments.md, the eleventh sweep). Off by default: in setup 2 it
      points the commands through the tower.
    """
    rows, offsets = [], []
    if episode.tilt_scale:
        p, q = kinematics.tilt_map(settings.servo)
        rows.append(episode.tilt_scale * p)
        offsets.append(episode.tilt_scale * q)
    if episode.aim_scale or episode.aim_horizontal:
        goal, P, q = target_linearization(task, settings)
        if episode.aim_scale:  # the height: the last row
            rows.append(episode.aim_scale * P[2])
            offsets.append(episode.aim_scale * (q[2] - goal[2] - episode.aim_clearance))
        for axis in (0, 1) if episode.aim_horizontal else ():
            rows.append(episode.aim_horizontal * P[axis])
            offsets.append(episode.aim_horizontal * (q[axis] - goal[axis]))
    return (np.array(rows), offsets) if rows else None


def capture_start_and_target(
    robot: SimRobot, task: Task, tracker: Tracker, episode: EpisodeSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Seed the tracker at the start pose (x_0), then measure the target with the block
    placed on the tower's top; the block goes back into the gripper afterwards."""
    settings = robot.settings
    robot.arm.close_gripper()
    robot.arm.move_to(task.start_pulses(settings), episode.ramp)
    robot.rebuild_tower()  # the ramp from the rest pose may pass through a tall tower
    frame = _observe(robot, episode.observe)
    x0 = tracker.seed(frame, *robot.block_pixel()).position
    robot.place_block(task.target_position(settings))
    frame = _observe(robot, 0.3)
    target = Tracker(settings.block.edge, tracker.settings).seed(frame, *robot.block_pixel())
    robot.arm.close_gripper()
    return x0, target.position


def trial(
    rig,
    tracker: Tracker,
    task: Task,
    episode: EpisodeSettings,
    policy=None,
    *,
    kind: str | None = None,
    rng: np.random.Generator | None = None,
    stop=None,
    on_step: Callable | None = None,
    model=None,
) -> TrialRecord:
    """One trial from the task's start pose: ``policy=None`` is the random trial. The
    simulation's ground truth is recorded where the rig has it. ``model``: the dynamics model
    (``learner.model``, a GP on (x, u) -> x' - x) whose mean the policy acts on where the block
    is lost, with ``episode.when_lost = "model"``."""
    estimate = None
    if model is not None and policy is not None and episode.when_lost == "model":

        def estimate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
            return x + model.predict(np.concatenate([x, u])[None])[0][0]

    return run_trial(
        rig.arm,
        rig.camera,
        rig.clock,
        tracker,
        task.start_pulses(rig.settings),
        episode,
        policy,
        kind=kind,
        rng=rng,
        stop=stop,
        truth=rig if rig.ground_truth else None,
        on_step=on_step,
        estimate=estimate,
    )


def improve(learner: Learner, progress: Callable | None = None):
    """The model and policy steps of one learning iteration (Algorithm 1): fit the GP on every
    trial, improve the policy on it, predict the trial to come: (means, covs, costs)."""
    learner.fit_model()
    learner.improve_policy(progress)
    return learner.predict()


def table_up(frame) -> np.ndarray | None:
    """The table plane's normal ("up") in the camera frame from the depth ``frame``
    (``robot/scene.py``), or None where the table is not found. The camera and the table stand
    still, so callers fit it once per capture (a RANSAC fit takes about 0.5 s)."""
    from .robot.scene import table_plane

    try:
        return table_plane(frame).normal
    except ValueError:
        return None


def tower_of(task: Task, edge: float, target, obstacles, up) -> Tower | None:
    """The tower's geometry in the camera frame for the forecast, "up" being the table's normal
    (``table_up``): the blocks are the obstacle centres given at capture, else the task's n
    blocks stacked under the target. None where the table was not found."""
    if up is None:
        return None
    if obstacles:
        return Tower(np.asarray(obstacles, float), up, edge)
    return Tower.under(target, up, edge, task.n_tower)


def trial_forecast(learner: Learner, tower: Tower | None, prediction=None) -> Forecast:
    """The forecast of the next trial of ``learner``'s policy (``server/forecast.py``) from
    ``prediction`` (means, covs, costs), or from the learner's prediction now."""
    means, covs, costs = prediction if prediction is not None else learner.predict()
    return forecast(
        means, covs, costs, learner.cost.target, tower, start=(learner.m0[None], learner.S0[None])
    )


@dataclass
class Outcome:
    cost: float | None  # sum_t c(x_t) over the tracked states (None: none tracked)
    distance_cm: float | None  # true distance of the block centre to the target at T (sim)
    collisions: int | None
    deposit: bool | None
    lost_steps: int
    tower_displaced: bool | None = None  # a tower block moved > 3 mm or 3 deg (sim)
    tilt_deg: float | None = None  # the held block's tilt from level at T (sim)
    clamped: int = 0  # steps whose command the driver's limits cut

    def as_dict(self) -> dict:
        return asdict(self)


def outcome(
    record: TrialRecord, learner: Learner | None, true_target=None, controls: str = "sent"
) -> Outcome:
    """How a trial went: the observed cost (under ``learner``'s cost, if given, its control
    coordinates on the ``controls`` the model learns from), and where the rig knows the truth,
    the distance at T, the collisions, whether the block was deposited and whether the tower
    was displaced."""
    ok = np.all(np.isfinite(record.states[1:]), 1)
    u = record.model_controls(controls)
    seen, led = record.states[1:][ok], u[: len(ok)][ok]  # x_t and u_{t-1}
    cost = None
    if learner is not None and len(seen):  # the states' costs and the penalties along the moves
        cost = float(
            np.sum(learner.cost(seen, led)) + np.sum(learner.cost.path_penalties(record.states))
        )
    distance = None
    if true_target is not None and record.true_states is not None and len(record.true_states):
        distance = 100 * float(np.linalg.norm(record.true_states[-1] - true_target))
    return Outcome(
        cost,
        distance,
        record.collisions,
        record.deposit,
        len(record.lost),
        record.tower_displaced,
        record.tilt_deg,
        record.clamped,
    )


def coverage(states, means, covs, noise_var=None) -> float | None:
    """The fraction of ``states`` x_1..x_T (finite rows only) inside the 95% ellipsoid of the
    predicted N(means[t], covs[t] + diag(noise_var)): a calibrated model covers about 95%.
    With the GP's noise variance this is the predicted distribution of the tracked state; with
    ``noise_var=None`` of the latent state (the simulation's true states)."""
    n = min(len(states), len(means))  # a trial stopped early has fewer states
    x, m, S = (np.asarray(a, float)[:n] for a in (states, means, covs))
    if noise_var is not None:
        S = S + np.diag(np.asarray(noise_var, float))
    ok = np.all(np.isfinite(x), 1)
    if not ok.any():
        return None
    d = x[ok] - m[ok]
    m2 = np.einsum("td,td->t", d, np.linalg.solve(S[ok], d[..., None])[..., 0])
    return float(np.mean(m2 <= ELLIPSOID_95))
