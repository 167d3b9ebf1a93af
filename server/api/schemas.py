"""API models (Create / Public), separate from the table models in server/db.py."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, WithJsonSchema

from ..robot.config import Baud, Driver
from ..settings import LearnerBudget


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


Pulse = Annotated[float, Field(ge=0.75, le=2.25, description="pulse width (ms)")]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class Error(BaseModel):
    """Every error answer: one readable message (``held``: where an e-stop cut a move)."""

    detail: str
    held: list[float] | None = None


def block_number(v) -> int:
    """ "B3", "b3", "3" or 3 -> 3, for the blocks that can be learned (B2..B6)."""
    if isinstance(v, int | float) and not isinstance(v, bool) and float(v).is_integer():
        k = int(v)
    else:
        text = str(v).upper().removeprefix("B")
        k = int(text) if text.isdigit() else -1
    if not 2 <= k <= 6:
        raise ValueError("the block is one of B2..B6")
    return k


BlockName = Annotated[
    int,
    BeforeValidator(block_number),
    WithJsonSchema(
        {
            "anyOf": [
                {"type": "string", "pattern": "^[Bb]?0*[2-6]$"},
                {"type": "integer", "minimum": 2, "maximum": 6},
            ],
            "description": "the block: B2..B6 (or 2..6)",
        }
    ),
]


class TaskIn(_In):
    block: BlockName = Field("B2", description="the block to stack: B2..B6")
    setup: Literal[1, 2] = Field(1, description="1: start above the tower's top; 2: below it")


class EpisodeIn(_In):
    """What a session may choose of its episode (server/robot/config.py, EpisodeSettings,
    documents each field); unset: the default. The last five are the protocol of
    docs/reproduction.md that adds the kinematics to the paper's learner."""

    horizon: int = Field(10, ge=1, le=100, description="control steps per trial")
    rate: float = Field(2.0, gt=0, le=50, description="control rate (Hz)")
    kinematic_prior: float | None = Field(None, ge=0, le=1)
    path_points: int | None = Field(None, ge=0, le=8)
    tower_penalty: Literal["centres", "rim", "solid"] | None = None
    prior_camera: Literal["settings", "survey"] | None = None
    when_lost: Literal["hold", "model"] | None = None


class HardwareIn(_In):
    """Where a real session's arm and camera are; unset fields take the service's settings."""

    serial: str | None = Field(None, max_length=300, description="the SSC-32's serial port")
    baud: Baud | None = None
    camera: str | None = Field(
        None,
        max_length=300,
        description="realsense[:serial], openni[:uri or file.oni] or replay:<frames.npz>",
    )


class SessionCreate(_In):
    driver: Driver | None = Field(
        None, description="sim: the MuJoCo arm; lynx: the real arm (default: the service's)"
    )
    hardware: HardwareIn = HardwareIn()
    task: TaskIn = TaskIn()
    seed: int = Field(0, ge=0, le=2**31 - 1)
    name: str = Field("", max_length=200)
    episode: EpisodeIn = EpisodeIn()
    learner: LearnerBudget = Field(
        LearnerBudget(), description="unset fields: the service's defaults, then the learner's"
    )
    realtime: bool = Field(
        False,
        description="simulation: pace it to the wall clock, as the "
        "real arm runs (the real arm always does)",
    )


class EStopPublic(BaseModel):
    estop: bool
    held: bool | None = Field(
        description="the worker reported the arm held (null: no worker "
        "is running, so nothing drives the arm)"
    )
    held_after_s: float | None = Field(description="seconds from the request to the hold")


class SessionPublic(BaseModel):
    id: int
    created: datetime
    name: str
    driver: str
    task: dict
    seed: int
    code_version: str
    parent_id: int | None
    tracker_seeded: bool
    start_state: list[float] | None
    target: list[float] | None
    obstacles: list[list[float]] | None
    estop: bool
    limits_confirmed: bool
    hardware_confirmed: bool
    trials: int
    job: dict | None  # the queued or running job, if any
    worker: bool  # a worker process is running
    worker_pid: int | None
    blocked: dict[str, str | None] = Field(
        description="for each operator action (capture, "
        "random_trial, learn, test, move, ...), why the "
        "session's state refuses it now, or null"
    )


class TransferIn(_In):
    block: BlockName | None = Field(None, description="the next block (default: one higher)")
    setup: Literal[1, 2] | None = None
    seed: int | None = Field(None, ge=0, le=2**31 - 1)
    name: str = Field("", max_length=200)


class PixelIn(_In):
    u: int = Field(description="image column (pixels)")
    v: int = Field(description="image row (pixels)")


class SeedPublic(BaseModel):
    position: list[float]
    pixel: list[float]
    pixels: int
    outline: list[list[int]]


class CaptureIn(_In):
    target: list[float] | None = Field(
        None,
        min_length=3,
        max_length=3,
        description="the target (camera frame, m); default: "
        "track the block placed on the tower's top",
    )
    obstacles: bool | list[Vec3] | None = Field(
        None,
        description="true: the tower's blocks; a list of centres (camera frame, m); "
        "default: the tower for setup 2, none for setup 1",
    )


class CapturePublic(BaseModel):
    start_state: list[float]
    target: list[float]
    obstacles: list[list[float]]


class CameraPosePublic(BaseModel):
    """The camera's pose in the arm's frame: ``p_arm = rotation @ x_cam + centre``."""

    source: Literal["survey", "settings"] = Field(
        description="'survey': measured by POST .../camera/survey; 'settings': as "
        "CameraSettings states it"
    )
    rotation: list[list[float]] = Field(description="the camera's x, y, z axes as columns")
    centre: list[float] = Field(description="the camera's centre (m)")
    poses: int | None = Field(None, description="survey: the poses the fit rests on")
    lost: int | None = Field(None, description="survey: poses where the block was not seen")
    rms_residual_m: float | None = Field(
        None,
        description="survey: the fit's rms distance between the kinematics' and the "
        "tracked block centres",
    )
    max_residual_m: float | None = None
    residuals_m: list[float] | None = None
    from_settings_deg: float | None = Field(
        None, description="survey: the angle between the fitted and the settings' axes"
    )
    from_settings_m: float | None = Field(
        None, description="survey: the distance between the fitted and the settings' centres"
    )


class JobCreate(_In):
    kind: Literal["random_trial", "learn", "test"]
    iterations: int = Field(1, ge=1, le=100, description="learn: learning iterations")
    runs: int = Field(1, ge=1, le=100, description="test: trials with the current policy")
    accept_risk: bool = Field(
        False,
        description="real arm: run the policy trial even when its forecast collision "
        "probability is above the session's max_collision_risk",
    )


class ReplayIn(_In):
    trial: int = Field(ge=0, le=10**6)
    step: int = Field(ge=0, le=10**4)


class DetectedIn(_In):
    centres: list[Vec3] = Field(max_length=20, description="camera frame (m)")


class DetectedObstacle(BaseModel):
    center: tuple[float, float, float] = Field(description="camera frame (m)")
    cov: list[list[float]] = Field(description="3 x 3 covariance of the block's volume (m^2)")
    pixel: tuple[float, float] = Field(description="where the centre is in the image (u, v)")


class TablePlane(BaseModel):
    normal: tuple[float, float, float] = Field(description="unit, up, in the camera frame")
    offset: float = Field(description="normal . p + offset = 0 on the table (m)")


class DetectedPublic(BaseModel):
    obstacles: list[DetectedObstacle]
    table: TablePlane
    held: tuple[float, float, float] | None = Field(
        None,
        description="the held block's centre as the tracker saw it (camera frame, m): its "
        "points were left out (null: the tracker is not seeded or lost it)",
    )
    frame: int = Field(description="the frame the detection used")


class ForecastPublic(BaseModel):
    """The next policy trial's forecast (server/forecast.py, docs/forecast.md)."""

    distance_cm: float = Field(
        description="predicted mean distance of the block to the target at T"
    )
    distance_interval_cm: tuple[float, float] = Field(description="its 95% interval")
    cost: float = Field(description="predicted cost J = sum_t E[c(x_t)]")
    collision_probability: float | None = Field(
        description="probability that the held block or the fingers enter a tower block "
        "(null: the table is not in view, so the tower's geometry is unknown)"
    )
    collision_bounds: tuple[float, float] | None = Field(
        description="what the marginals p(x_t) bound it by: max_t p_t and min(1, sum_t p_t)"
    )
    step_collision: list[float] = Field(description="p_t, the probability at each step t=1..T")
    risky_steps: list[int] = Field(description="steps t whose p_t is above 1%")
    max_collision_risk: float | None = Field(
        description="the real arm refuses a trial above this (null: the simulation)"
    )
    pending: bool = Field(
        description="a refused policy: the next learning iteration runs it without searching"
    )


class JobPublic(BaseModel):
    id: int
    session_id: int
    kind: str
    params: dict
    status: str
    progress: dict
    error: str | None
    created: datetime
    started: datetime | None
    finished: datetime | None


class MoveIn(_In):
    pulses: list[Pulse] = Field(
        min_length=4, max_length=4, description="four servo pulse widths (ms), 0.75..2.25"
    )
    duration: float = Field(1.0, gt=0, le=10, description="ramp duration (s)")


class TrialSummary(BaseModel):
    index: int
    kind: str
    started: datetime
    finished: datetime
    complete: bool
    excluded: bool
    cost: float | None
    predicted_cost: float | None
    distance_cm: float | None
    collisions: int | None
    deposit: bool | None
    tower_displaced: bool | None = None
    lost_steps: int
    coverage: float | None = Field(
        None, description="tracked states inside the predicted 95% ellipsoids (policy trials)"
    )
    forecast: dict | None = Field(
        None,
        description="what the forecast said before it ran: distance_cm, cost, "
        "collision_probability",
    )


class TrialPublic(TrialSummary):
    states: list[list[float | None]]
    controls: list[list[float]] = Field(description="the commands as the driver sent them")
    wanted: list[list[float]] | None = Field(
        None,
        description="the policy's outputs before the driver's limits (null: stored before)",
    )
    state_times: list[float]
    control_times: list[float]
    true_states: list[list[float]] | None
    lost: list[str]
    step_costs: list[float | None] = Field(
        description="c(x_t) of each tracked state under the session's cost (null where lost)"
    )


class TrialPatch(_In):
    excluded: bool


class PredictionPublic(BaseModel):
    trial_index: int
    means: list[list[float]]
    covs: list[list[list[float]]]
    costs: list[float]


class ModelSnapshotPublic(BaseModel):
    trial_index: int
    kind: str
    n: int
    log_hyp: list[list[float]]
    noise_std: list[float]
    snr: list[float]


class PolicySnapshotPublic(BaseModel):
    trial_index: int
    kind: str
    params: dict
    history: list[float]


class EventPublic(BaseModel):
    id: int
    time: datetime
    kind: str
    payload: dict


class LimitsPublic(BaseModel):
    """What the operator confirms before a real arm's first move: the servo limits every
    command is clamped to, the pose the arm will ramp to, and how the board is wired."""

    driver: str
    confirmed: bool
    servo_limits: dict
    start_pulses_ms: list[float]
    rest_pulses_ms: list[float]
    hardware: dict | None


class TargetPublic(BaseModel):
    target: list[float]
