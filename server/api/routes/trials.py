"""Trials (never deleted; excluded from training or not), their predictions, the model and
policy snapshots, the session's events."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import FileResponse
from sqlmodel import Session, select

from ...cost_field import cost_at
from ...db import EventRow, ModelSnapshotRow, PolicySnapshotRow, PredictionRow, SessionRow, TrialRow
from ...robot.config import EpisodeSettings
from .. import schemas
from ..deps import DB, Ctx, DBInt, Row, active_job, auth

router = APIRouter(
    prefix="/api/sessions/{session_id:int}", tags=["trials"], dependencies=[Depends(auth)]
)


def summary(t: TrialRow) -> dict:
    return dict(
        index=t.index,
        kind=t.kind,
        started=t.started,
        finished=t.finished,
        complete=t.complete,
        excluded=t.excluded,
        cost=t.cost,
        predicted_cost=t.predicted_cost,
        distance_cm=t.distance_cm,
        collisions=t.collisions,
        deposit=t.deposit,
        tower_displaced=t.tower_displaced,
        lost_steps=len(t.lost),
        coverage=t.coverage,
        forecast=t.forecast,
    )


def trial_row(d: Session, session_id: int, index: int) -> TrialRow:
    t = d.exec(
        select(TrialRow).where(TrialRow.session_id == session_id, TrialRow.index == index)
    ).first()
    if t is None:
        raise HTTPException(404, f"session {session_id} has no trial {index}")
    return t


def step_costs(row: SessionRow, states: list) -> list[float | None]:
    """c(x_t) of each tracked state under the session's cost (null where lost or before the
    capture)."""
    if row.target is None:
        return [None] * len(states)
    edge = row.config.get("sim", {}).get("block", {}).get("edge", 0.04)
    shape = EpisodeSettings.from_snapshot(row.config.get("episode", {}), strict=False).tower_penalty
    obstacles = row.obstacles or []
    return [
        None if x is None or None in x else float(cost_at(x, row.target, edge, obstacles, shape))
        for x in states
    ]


def of_session(d: Session, table, session_id: int, order):
    return d.exec(select(table).where(table.session_id == session_id).order_by(order)).all()


@router.get("/trials", response_model=list[schemas.TrialSummary])
def list_trials(row: Row, d: DB):
    return [summary(t) for t in of_session(d, TrialRow, row.id, TrialRow.index)]


@router.get("/trials/{index:int}", response_model=schemas.TrialPublic)
def get_trial(index: DBInt, row: Row, d: DB):
    t = trial_row(d, row.id, index)
    return {
        **summary(t),
        "step_costs": step_costs(row, t.states),
        "states": t.states,
        "controls": t.controls,
        "wanted": t.wanted,
        "state_times": t.state_times,
        "control_times": t.control_times,
        "true_states": t.true_states,
        "lost": t.lost,
    }


@router.get("/trials/{index:int}/frames/{step:int}.jpg", response_class=FileResponse)
def trial_frame(index: DBInt, step: DBInt, row: Row, ctx: Ctx, d: DB):
    """The camera frame of a trial's step, as a thumbnail (the dashboard's replay)."""
    trial_row(d, row.id, index)
    path = ctx.settings.data / "sessions" / str(row.id) / "trials" / str(index) / f"{step}.jpg"
    if not path.is_file():
        raise HTTPException(404, f"trial {index} has no stored frame of step {step}")
    return FileResponse(path, media_type="image/jpeg")


@router.patch("/trials/{index:int}", response_model=schemas.TrialSummary)
def patch_trial(index: DBInt, body: schemas.TrialPatch, row: Row, ctx: Ctx, d: DB):
    """Exclude a trial from training (or include it again); trials are never deleted."""
    if active_job(d, row.id) is not None:
        raise HTTPException(409, "a job is queued or running")
    t = trial_row(d, row.id, index)
    t.excluded = body.excluded
    d.add(t)
    d.commit()
    d.refresh(t)
    ctx.manager.close(row.id)  # the learner is rebuilt from the database with the change
    return summary(t)


@router.get("/predictions", response_model=list[schemas.PredictionPublic])
def predictions(row: Row, d: DB):
    return of_session(d, PredictionRow, row.id, PredictionRow.trial_index)


@router.get("/models", response_model=list[schemas.ModelSnapshotPublic])
def models(row: Row, d: DB):
    return of_session(d, ModelSnapshotRow, row.id, ModelSnapshotRow.trial_index)


@router.get("/policies", response_model=list[schemas.PolicySnapshotPublic])
def policies(row: Row, d: DB):
    return of_session(d, PolicySnapshotRow, row.id, PolicySnapshotRow.trial_index)


@router.get("/events", response_model=list[schemas.EventPublic], tags=["sessions"])
def events(row: Row, d: DB, after: Annotated[int, Query(ge=0, le=2**62)] = 0):
    return d.exec(
        select(EventRow)
        .where(EventRow.session_id == row.id, EventRow.id > after)
        .order_by(EventRow.id)
        .limit(500)
    ).all()
