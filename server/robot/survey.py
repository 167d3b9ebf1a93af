"""The camera's pose in the arm's frame, measured by a survey of the arm (hand-eye style).

The kinematic prior of the dynamics model (``episode.kinematic_prior``) predicts where the
kinematics put the block, seen from the camera: it needs the camera's axes R and centre c in
the arm's frame. The simulation knows them; on the real arm ``CameraSettings`` holds what the
operator typed. A survey measures them: the arm carries the block through poses that span the
region between the start and the target, the tracker finds the block at each, and the rigid
transform ``p = R x + c`` that takes the tracked centres x (camera frame) to the kinematics'
centres p (arm frame, for the commands actually sent) is the least-squares one (Kabsch 1976,
by SVD). The trials' own data cannot give it: their states lie near a line from the start to
the target, which leaves the rotation about that line free (docs/reproduction.md).

Every pose and every move between them keeps the arm and the held block clear of the tower by
the kinematics (``clear``): a move that would pass through it goes up, across and down
instead. The survey starts and ends at the task's start pose.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import kinematics
from .base import Arm, Camera, Clock
from .config import RigSettings
from .tasks import Task
from .tracker import Tracker

#: Distance kept between the tower's blocks and the arm's links (m), beyond the held block's
#: half-diagonal for the hand and the block.
MARGIN = 0.025
#: How far below the kinematics the servos may hold the block (m): 1-2 cm on the simulated
#: arm, the most at full reach.
SAG = 0.02
#: Samples of each link and of each move that ``clear`` checks.
LINK_SAMPLES, MOVE_SAMPLES = 8, 24
#: Fewest tracked poses a fit accepts: six points in general position over-determine the six
#: parameters of a rigid transform by a factor three.
MIN_POSES = 6
#: Largest rms residual a fit is accepted with (m). The simulated arm's sag and landing error
#: leave 0.8-2.1 cm (50 surveys); a tracker that follows something else than the held block,
#: or a camera that moved, leaves the size of the survey's box.
MAX_RMS = 0.035


@dataclass(frozen=True)
class CameraPose:
    """The camera's axes (columns of ``rotation``: x right, y down, z forward, OpenCV's) and
    centre in the arm's frame: ``p_arm = rotation @ x_cam + centre``."""

    rotation: np.ndarray
    centre: np.ndarray

    @classmethod
    def of_settings(cls, settings: RigSettings) -> CameraPose:
        """The pose ``CameraSettings`` states (exact in the simulation)."""
        return cls(*kinematics.camera_pose(settings.camera.model_dump()))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraPose:
        return cls(np.asarray(d["rotation"], float), np.asarray(d["centre"], float))

    def as_dict(self) -> dict[str, Any]:
        return {"rotation": self.rotation.tolist(), "centre": self.centre.tolist()}

    def to_camera(self, p_arm: ArrayLike) -> np.ndarray:
        return (np.asarray(p_arm, float) - self.centre) @ self.rotation

    def to_arm(self, x_cam: ArrayLike) -> np.ndarray:
        return np.asarray(x_cam, float) @ self.rotation.T + self.centre

    def difference(self, other: CameraPose) -> tuple[float, float]:
        """(degrees, metres): the angle of the rotation between the two and the distance
        between their centres."""
        c = (np.trace(self.rotation.T @ other.rotation) - 1) / 2
        angle = float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
        return angle, float(np.linalg.norm(self.centre - other.centre))


def fit_pose(arm_points: ArrayLike, camera_points: ArrayLike) -> CameraPose:
    """The rigid transform (no scale: the depth camera is metric) with ``p = R x + c`` closest
    to the pairs in the least-squares sense (Kabsch): R from the SVD of the centred
    cross-covariance, with its determinant kept at +1."""
    p, x = np.asarray(arm_points, float), np.asarray(camera_points, float)
    if len(p) < 3 or p.shape != x.shape:
        raise ValueError("a rigid fit needs at least three pairs of points")
    pm, xm = p.mean(0), x.mean(0)
    U, _, Vt = np.linalg.svd((p - pm).T @ (x - xm))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    return CameraPose(R, pm - R @ xm)


def clear(pulses: ArrayLike, task: Task, settings: RigSettings) -> bool:
    """The arm at ``pulses`` (..., 4) keeps ``MARGIN`` from the tower's blocks: every link
    sampled, the hand and the held block with the block's half-diagonal more, where the
    kinematics put them and ``SAG`` lower (the servos sag under the arm's weight); the held
    block stays off the table by ``SAG``."""
    q = kinematics.pulses_to_degrees(np.atleast_2d(pulses), settings.servo)
    e = settings.block.edge
    s = np.linspace(0, 1, LINK_SAMPLES)[:, None]
    for pose in q:
        pts = kinematics.chain(pose, settings.arm)  # base, shoulder, elbow, wrist, block
        if pts[-1, 2] - SAG < e / 2:  # the table: what start_clearance keeps at the start
            return False
        for i, (a, b) in enumerate(itertools.pairwise(pts[1:])):
            reach = MARGIN + (e / np.sqrt(2) if i == 2 else 0.0)  # wrist to block: the hand
            along = a + s * (b - a)
            for drop in (0.0, SAG):
                if np.any(_gap(along - (0, 0, drop), task, settings) < reach):
                    return False
    return True


def _gap(points: np.ndarray, task: Task, settings: RigSettings) -> np.ndarray:
    """The distance of each point (n, 3) from the tower's box (0 inside)."""
    e = settings.block.edge
    out = np.maximum(np.abs(points[:, :2] - settings.tower.position) - e / 2, 0.0)
    above = np.maximum(points[:, 2] - task.n_tower * e, 0.0)
    return np.hypot(np.hypot(out[:, 0], out[:, 1]), above)


def _pulses(p: np.ndarray, settings: RigSettings) -> np.ndarray | None:
    """The wrist-down pulses that put the block at ``p``, or None (out of reach or limits)."""
    try:
        u = kinematics.degrees_to_pulses(kinematics.inverse(p, settings.arm), settings.servo)
    except ValueError:
        return None
    lim = settings.limits
    return u if np.all(u >= lim.u_min) and np.all(u <= lim.u_max) else None


def survey_points(
    task: Task, settings: RigSettings, per_axis: int = 4, wider: float = 2.0, above: float = 3.0
) -> list[np.ndarray]:
    """Block centres (arm frame) on a grid over the box spanned by the start and the target,
    ``wider`` edges wider on every side and ``above`` edges above the higher: those the arm
    reaches within its limits and holds clear of the tower."""
    e = settings.block.edge
    s, t = task.start_position(settings), task.target_position(settings)
    lo, hi = np.minimum(s, t) - wider * e, np.maximum(s, t) + (wider * e, wider * e, above * e)
    lo[2] = max(lo[2], e / 2 + settings.start_clearance)
    grid = itertools.product(*(np.linspace(lo[i], hi[i], per_axis) for i in range(3)))
    out = []
    for p in map(np.array, grid):
        u = _pulses(p, settings)
        if u is not None and clear(u, task, settings):
            out.append(p)
    return out


def _move_clear(a: np.ndarray, b: np.ndarray, task: Task, settings: RigSettings) -> bool:
    s = np.linspace(0, 1, MOVE_SAMPLES)[:, None]
    return clear(a + s * (b - a), task, settings)


def survey_route(task: Task, settings: RigSettings) -> list[tuple[np.ndarray, bool]]:
    """The survey's commands in order, as (pulses, measured): from the start pose through the
    grid's poses (nearest first) and back, each move clear of the tower or replaced by a lift
    until the held block is an edge above the tower's top, across and down (those via poses
    are not measured); back the same way, or retracing the route. A pose no clear route
    reaches is left out."""
    start = task.start_pulses(settings)
    e = settings.block.edge
    safe = (task.n_tower + 1.5) * e  # the held block one edge above the tower's top
    todo = [u for p in survey_points(task, settings) if (u := _pulses(p, settings)) is not None]
    route: list[tuple[np.ndarray, bool]] = [(start, True)]
    here = start
    while todo:
        i = int(np.argmin([np.abs(u - here).sum() for u in todo]))
        legs = _legs(here, todo.pop(i), safe, task, settings)
        if legs is not None:
            route += [(u, False) for u in legs[:-1]] + [(legs[-1], True)]
            here = legs[-1]
    back = _legs(here, start, safe, task, settings)
    if back is None:  # every move so far was clear: retrace them
        back = [u for u, _ in reversed(route[:-1])]
    return route + [(u, False) for u in back]


def _legs(
    a: np.ndarray, b: np.ndarray, safe: float, task: Task, settings: RigSettings
) -> list[np.ndarray] | None:
    """Commands from pulses a to b, each move clear: directly, or up over the tower at
    height ``safe`` and down (None: neither)."""
    if _move_clear(a, b, task, settings):
        return [b]
    p = kinematics.forward(kinematics.pulses_to_degrees(a, settings.servo), settings.arm)
    q = kinematics.forward(kinematics.pulses_to_degrees(b, settings.servo), settings.arm)
    up = _pulses(np.array([*p[:2], max(safe, p[2])]), settings)
    over = _pulses(np.array([*q[:2], max(safe, q[2])]), settings)
    if up is None or over is None:
        return None
    legs = [up, over, b]
    moves = zip([a, *legs[:-1]], legs)
    return legs if all(_move_clear(u, v, task, settings) for u, v in moves) else None


@dataclass(frozen=True)
class Survey:
    """The fitted pose and what it rests on: per measured pose the kinematics' block centre
    (arm frame), the tracked one (camera frame) and the fit's residual (m)."""

    pose: CameraPose
    arm_points: np.ndarray
    camera_points: np.ndarray
    residuals: np.ndarray
    lost: int  # measured poses where the tracker did not find the block

    def report(self, nominal: CameraPose) -> dict[str, Any]:
        """The survey for the API and the session's events, with its difference from the
        pose ``CameraSettings`` states."""
        angle, offset = self.pose.difference(nominal)
        return {
            **self.pose.as_dict(),
            "poses": len(self.residuals),
            "lost": self.lost,
            "rms_residual_m": float(np.sqrt(np.mean(self.residuals**2))),
            "max_residual_m": float(self.residuals.max()),
            "residuals_m": self.residuals.tolist(),
            "from_settings_deg": angle,
            "from_settings_m": offset,
        }


def fit_survey(arm_points: ArrayLike, camera_points: ArrayLike, lost: int = 0) -> Survey:
    """The fit of the survey's pairs; ValueError with fewer than ``MIN_POSES`` of them or an
    rms residual above ``MAX_RMS``."""
    p, x = np.asarray(arm_points, float), np.asarray(camera_points, float)
    if len(p) < MIN_POSES:
        raise ValueError(f"the tracker found the block at {len(p)} poses; a fit needs {MIN_POSES}")
    pose = fit_pose(p, x)
    found = Survey(pose, p, x, np.linalg.norm(pose.to_arm(x) - p, axis=1), lost)
    rms = float(np.sqrt(np.mean(found.residuals**2)))
    if rms > MAX_RMS:
        raise ValueError(
            f"the tracked block does not follow the arm: {100 * rms:.1f} cm rms from the best "
            f"rigid fit over {len(p)} poses (at most {100 * MAX_RMS:.1f}); is the tracker on "
            "the held block, and did the camera move?"
        )
    return found


def run_survey(
    arm: Arm,
    camera: Camera,
    clock: Clock,
    tracker: Tracker,
    task: Task,
    settings: RigSettings,
    ramp: float,
    observe: float,
    frames: int = 5,
    stop: Callable[[], bool] | None = None,
) -> Survey:
    """Carry the held block along ``survey_route`` (each move over at least ``ramp`` s), wait
    ``observe`` s at each measured pose and take the median of ``frames`` tracked frames there;
    fit the pose to the block centres the kinematics give for the commands sent, from the
    sixth pose on after each (``fit_survey``'s ValueError ends it early). ``stop``
    (called between poses) ends it with ``InterruptedError``; e-stop ends it in the driver
    (``EStopped``)."""
    arm_pts: list[np.ndarray] = []
    cam_pts: list[np.ndarray] = []
    lost = 0
    for pulses, measured in survey_route(task, settings):
        if stop is not None and stop():
            raise InterruptedError("the survey was stopped")
        sent = arm.move_to(pulses, ramp)
        if not measured:
            continue
        clock.sleep_until(clock.now() + observe)
        seen = _look(camera, clock, tracker, frames, settings.camera.rate)
        if seen is None:
            lost += 1
            continue
        q = kinematics.pulses_to_degrees(sent, settings.servo)
        arm_pts.append(kinematics.forward(q, settings.arm))
        cam_pts.append(seen)
        if len(arm_pts) >= MIN_POSES:  # stop early where the block does not follow the arm
            fit_survey(arm_pts, cam_pts, lost)
    return fit_survey(arm_pts, cam_pts, lost)


def _look(
    camera: Camera, clock: Clock, tracker: Tracker, frames: int, rate: float
) -> np.ndarray | None:
    """The median of the block centres tracked in ``frames`` frames at the camera's ``rate``,
    or None where the tracker found the block in half of them or fewer."""
    seen = []
    for _ in range(frames):
        obs = tracker.track(camera.latest())
        if obs.ok and obs.position is not None:
            seen.append(obs.position)
        clock.sleep_until(clock.now() + 1.0 / rate)
    return np.median(seen, 0) if 2 * len(seen) > frames else None
