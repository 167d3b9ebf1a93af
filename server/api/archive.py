"""A session archive (``GET /api/sessions/{id}/export``'s document), checked whole before
anything is stored: the same rules as the create routes (block B2..B6, setup, seed range),
the trial arrays with the table's types and shapes, unique trial indices, finite numbers
everywhere (JSON cannot carry NaN or infinity, so a row holding one could never be exported
again), and no ids: the database gives new ones, and a trial's link to the job that ran it is
not kept (the archive's job ids name nothing here).

A real arm's archive names a serial port and a camera of another machine: the imported
session opens neither until the operator confirms its hardware (``hardware_confirmed``).
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from ..robot.config import Driver, EpisodeSettings, RigSettings, TrackerSettings
from .schemas import block_number

ARCHIVE_FORMAT = "pilco-lab-session"
MAX_IMPORT_BYTES = 256 << 20  # an archive holds every array of every trial: generous, bounded

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[Finite], Field(min_length=4, max_length=4)]
MaybeVec3 = Annotated[list[Finite | None], Field(min_length=3, max_length=3)]  # lost: null


def _finite_json(v: Any) -> Any:
    """Nested JSON with no NaN or infinity (they would make the session unexportable)."""
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError("numbers must be finite")
    if isinstance(v, dict):
        for x in v.values():
            _finite_json(x)
    elif isinstance(v, list):
        for x in v:
            _finite_json(x)
    return v


JSONDict = Annotated[dict[str, Any], AfterValidator(_finite_json)]


def _utc(v: datetime) -> datetime:
    return v if v.tzinfo is not None else v.replace(tzinfo=UTC)


Time = Annotated[datetime, AfterValidator(_utc)]


class _Row(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ArchivedSession(_Row):
    created: Time
    name: str = Field("", max_length=200)
    driver: Driver = "sim"
    block: int
    setup: Literal[1, 2] = 1
    seed: int = Field(0, ge=0, le=2**31 - 1)
    config: JSONDict = {}
    code_version: str = Field("", max_length=200)
    seed_pixel: Annotated[list[int], Field(min_length=2, max_length=2)] | None = None
    start_state: Vec3 | None = None
    target: Vec3 | None = None
    obstacles: list[Vec3] | None = None
    estop: bool = False  # not taken: an import starts cleared
    limits_confirmed: bool = False  # not taken: a real arm's limits are confirmed again
    hardware_confirmed: bool = False  # not taken either

    @field_validator("block", mode="before")
    @classmethod
    def _block(cls, v):
        return block_number(v)

    @field_validator("config")
    @classmethod
    def _config(cls, v: dict) -> dict:
        """The settings a worker will be built from, checked now rather than at its start."""
        RigSettings.from_snapshot(v.get("sim", {}))
        EpisodeSettings.model_validate(v.get("episode", {}))
        TrackerSettings.model_validate(v.get("tracker", {}))
        if "hardware" in v:
            from ..robot.hardware import HardwareSettings

            HardwareSettings.model_validate(v["hardware"])
        return v


class ArchivedTrial(_Row):
    index: int = Field(ge=0, le=10**6)
    kind: Literal["random", "policy", "test"]
    job_id: int | None = None  # dropped: it names a job of the archive's database
    started: Time
    finished: Time
    complete: bool = True
    excluded: bool = False
    states: list[MaybeVec3] = Field(min_length=1)
    controls: list[Vec4]
    wanted: list[Vec4] | None = None  # the policy's outputs (archives since model_controls)
    state_times: list[Finite]
    control_times: list[Finite]
    true_states: list[Vec3] | None = None
    lost: list[str] = []
    cost: Finite | None = None
    predicted_cost: Finite | None = None
    distance_cm: Finite | None = None
    collisions: int | None = Field(None, ge=0)
    deposit: bool | None = None
    tower_displaced: bool | None = None
    coverage: float | None = Field(None, ge=0, le=1)
    forecast: dict[str, Finite | list[int] | None] | None = None

    @model_validator(mode="after")
    def _shapes(self):
        T = len(self.controls)
        if len(self.states) != T + 1 or len(self.state_times) != T + 1:
            raise ValueError(
                f"trial {self.index}: {T} controls need {T + 1} states and state times"
            )
        if len(self.control_times) != T:
            raise ValueError(f"trial {self.index}: one control time per control")
        if self.wanted is not None and len(self.wanted) != T:
            raise ValueError(f"trial {self.index}: one wanted control per control")
        if self.true_states is not None and len(self.true_states) != T + 1:
            raise ValueError(f"trial {self.index}: one true state per state")
        return self


class ArchivedPrediction(_Row):
    trial_index: int = Field(ge=0)
    means: list[Vec3]
    covs: list[Annotated[list[Vec3], Field(min_length=3, max_length=3)]]
    costs: list[Finite]
    created: Time | None = None


class ArchivedModel(_Row):
    trial_index: int = Field(ge=0)
    kind: str = Field(max_length=50)
    n: int = Field(ge=0)
    log_hyp: list[list[Finite]]
    noise_std: list[Finite]
    snr: list[Finite]
    created: Time | None = None


class ArchivedPolicy(_Row):
    trial_index: int = Field(ge=0)
    kind: str = Field(max_length=50)
    params: JSONDict
    history: list[Finite] = []
    created: Time | None = None


JobKind = Literal["random_trial", "learn", "test"]
JobStatus = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]


class ArchivedJob(_Row):
    kind: JobKind
    params: JSONDict = {}
    status: JobStatus
    progress: JSONDict = {}
    error: str | None = None
    created: Time
    started: Time | None = None
    finished: Time | None = None


class ArchivedEvent(_Row):
    time: Time
    kind: str = Field(max_length=50)
    payload: JSONDict = {}


class SessionArchive(_Row):
    """``GET /api/sessions/{id}/export``'s document."""

    format: Literal[ARCHIVE_FORMAT]
    version: Literal[1]
    session: ArchivedSession
    trials: list[ArchivedTrial] = []
    predictions: list[ArchivedPrediction] = []
    models: list[ArchivedModel] = []
    policies: list[ArchivedPolicy] = []
    jobs: list[ArchivedJob] = []
    events: list[ArchivedEvent] = []

    @model_validator(mode="after")
    def _indices(self):
        indices = [t.index for t in self.trials]
        if len(set(indices)) != len(indices):
            raise ValueError("two trials have the same index")
        known = set(indices)
        for group in (self.predictions, self.models, self.policies):
            for item in group:
                if item.trial_index not in known:
                    raise ValueError(
                        f"a snapshot names trial {item.trial_index}, which the "
                        "archive does not hold"
                    )
        return self


def rows(archive: SessionArchive, session_id: int) -> list:
    """The table rows of an archive for a new session ``session_id`` (ids from the database;
    jobs that were queued or running are history only: marked interrupted)."""
    from ..db import (
        EventRow,
        JobRow,
        ModelSnapshotRow,
        PolicySnapshotRow,
        PredictionRow,
        TrialRow,
    )

    out: list = [
        TrialRow(**t.model_dump(exclude={"job_id"}), session_id=session_id) for t in archive.trials
    ]
    for table, items in (
        (PredictionRow, archive.predictions),
        (ModelSnapshotRow, archive.models),
        (PolicySnapshotRow, archive.policies),
        (EventRow, archive.events),
    ):
        out += [table(**i.model_dump(exclude_none=True), session_id=session_id) for i in items]
    for j in archive.jobs:
        job = JobRow(**j.model_dump(), session_id=session_id)
        if job.status in ("queued", "running"):
            job.status = "interrupted"
        out.append(job)
    return out
