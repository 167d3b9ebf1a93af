"""SQLite storage through SQLModel (WAL mode): the service's source of truth.

Tables: sessions (config snapshot, seed, code version, captured start state and target),
trials (every array of a trial and its outcomes; excluded, never deleted), predictions (the
predicted trajectory for a trial's policy), model and policy snapshots, jobs and events.
Arrays are stored as JSON lists; times as UTC.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import event
from sqlalchemy.pool import NullPool
from sqlmodel import JSON, Column, Field, Session, SQLModel, create_engine, select


def utcnow() -> datetime:
    return datetime.now(UTC)


def arr(a) -> Any:
    """An array (or None) as JSON-ready nested lists; NaN (a lost step) becomes null."""
    if a is None:
        return None
    a = np.asarray(a, float)
    out = a.astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def unarr(x) -> np.ndarray | None:
    """Nested lists back to a float array; null becomes NaN."""
    if x is None:
        return None
    return np.array(x, dtype=object).astype(float)


class SessionRow(SQLModel, table=True):
    __tablename__ = "sessions"
    id: int | None = Field(default=None, primary_key=True)
    created: datetime = Field(default_factory=utcnow)
    name: str = ""
    driver: str = "sim"
    block: int = 2
    setup: int = 1
    seed: int = 0
    config: dict = Field(default_factory=dict, sa_column=Column(JSON))  # settings snapshot
    code_version: str = ""
    parent_id: int | None = Field(default=None, foreign_key="sessions.id")  # transfer source
    seed_pixel: list | None = Field(default=None, sa_column=Column(JSON))
    start_state: list | None = Field(default=None, sa_column=Column(JSON))
    target: list | None = Field(default=None, sa_column=Column(JSON))
    obstacles: list | None = Field(default=None, sa_column=Column(JSON))
    estop: bool = False
    limits_confirmed: bool = True  # a real arm's workspace limits, confirmed by the operator
    hardware_confirmed: bool = True  # an imported real session's port and camera, confirmed


class TrialRow(SQLModel, table=True):
    __tablename__ = "trials"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", index=True)
    index: int
    kind: str
    job_id: int | None = None
    started: datetime = Field(default_factory=utcnow)
    finished: datetime = Field(default_factory=utcnow)
    complete: bool = True
    excluded: bool = False
    states: list = Field(sa_column=Column(JSON))
    controls: list = Field(sa_column=Column(JSON))  # as sent
    wanted: list | None = Field(default=None, sa_column=Column(JSON))  # the policy's outputs
    state_times: list = Field(sa_column=Column(JSON))
    control_times: list = Field(sa_column=Column(JSON))
    true_states: list | None = Field(default=None, sa_column=Column(JSON))
    lost: list = Field(default_factory=list, sa_column=Column(JSON))
    cost: float | None = None  # observed sum_t c(x_t)
    predicted_cost: float | None = None
    distance_cm: float | None = None  # true distance to the target at T (simulation)
    collisions: int | None = None
    deposit: bool | None = None
    tower_displaced: bool | None = None  # a tower block moved > 3 mm or 3 deg (simulation)
    # the tracked states in the predicted 95% ellipsoids of the observed state (policy trials)
    coverage: float | None = None
    forecast: dict | None = Field(default=None, sa_column=Column(JSON))  # before it ran


class PredictionRow(SQLModel, table=True):
    __tablename__ = "predictions"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", index=True)
    trial_index: int  # the trial this policy was run in
    means: list = Field(sa_column=Column(JSON))
    covs: list = Field(sa_column=Column(JSON))
    costs: list = Field(sa_column=Column(JSON))
    created: datetime = Field(default_factory=utcnow)


class ModelSnapshotRow(SQLModel, table=True):
    __tablename__ = "model_snapshots"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", index=True)
    trial_index: int  # fitted before this trial
    kind: str
    n: int
    log_hyp: list = Field(sa_column=Column(JSON))
    noise_std: list = Field(sa_column=Column(JSON))
    snr: list = Field(sa_column=Column(JSON))
    created: datetime = Field(default_factory=utcnow)


class PolicySnapshotRow(SQLModel, table=True):
    __tablename__ = "policy_snapshots"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", index=True)
    trial_index: int
    kind: str
    params: dict = Field(sa_column=Column(JSON))
    history: list = Field(default_factory=list, sa_column=Column(JSON))  # J per iteration
    created: datetime = Field(default_factory=utcnow)


class JobRow(SQLModel, table=True):
    __tablename__ = "jobs"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", index=True)
    kind: str
    params: dict = Field(default_factory=dict, sa_column=Column(JSON))
    status: str = "queued"  # queued, running, done, failed, cancelled, interrupted
    progress: dict = Field(default_factory=dict, sa_column=Column(JSON))
    error: str | None = None
    created: datetime = Field(default_factory=utcnow)
    started: datetime | None = None
    finished: datetime | None = None


class EventRow(SQLModel, table=True):
    __tablename__ = "events"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", index=True)
    time: datetime = Field(default_factory=utcnow)
    kind: str
    payload: dict = Field(default_factory=dict, sa_column=Column(JSON))


def make_engine(path: Path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # No pool: SQLite connections are cheap, and a pool's fixed size let requests that wait
    # on a busy worker starve every other route (the e-stop included) of connections.
    engine = create_engine(
        f"sqlite:///{path}",
        poolclass=NullPool,
        connect_args={"check_same_thread": False, "timeout": 30},
    )

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_conn, _record):
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    SQLModel.metadata.create_all(engine)
    _add_new_columns(engine)
    return engine


def _add_new_columns(engine) -> None:
    """Columns added to a table since a database file was made, added to that file with their
    defaults (create_all makes missing tables only)."""
    from sqlalchemy import inspect, text

    with engine.begin() as conn:
        for table in SQLModel.metadata.sorted_tables:
            have = {c["name"] for c in inspect(conn).get_columns(table.name)}
            for col in table.columns:
                if col.name not in have:
                    value = col.default.arg if col.default is not None else None
                    if isinstance(value, bool):
                        value = int(value)  # SQLite's booleans
                    clause = (
                        f" DEFAULT {value!r}" if isinstance(value, int | float | str) else ""
                    )  # none, or a factory: NULL in the old rows
                    conn.execute(
                        text(
                            f'ALTER TABLE {table.name} ADD COLUMN "{col.name}" '
                            f"{col.type.compile(engine.dialect)}{clause}"
                        )
                    )


def add_event(db: Session, session_id: int, kind: str, **payload) -> None:
    db.add(EventRow(session_id=session_id, kind=kind, payload=json.loads(json.dumps(payload))))


def next_trial_index(db: Session, session_id: int) -> int:
    rows = db.exec(select(TrialRow.index).where(TrialRow.session_id == session_id)).all()
    return max(rows) + 1 if rows else 0
