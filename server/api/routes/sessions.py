"""Sessions: create, list, read, delete, transfer to the next block, export and import."""

from __future__ import annotations

import shutil

from fastapi import APIRouter, Depends, HTTPException, Response
from fastapi.responses import JSONResponse
from sqlmodel import delete, select

from ...db import (
    EventRow,
    JobRow,
    ModelSnapshotRow,
    PolicySnapshotRow,
    PredictionRow,
    SessionRow,
    TrialRow,
    add_event,
)
from ...rules import Action
from .. import schemas
from ..archive import ARCHIVE_FORMAT, MAX_IMPORT_BYTES, SessionArchive
from ..archive import rows as archive_rows
from ..deps import (
    DB,
    Ctx,
    Row,
    active_job,
    auth,
    code_version,
    hardware_settings,
    public_session,
    refuse_if_blocked,
)

router = APIRouter(prefix="/api/sessions", tags=["sessions"], dependencies=[Depends(auth)])
OWNED = (EventRow, JobRow, PredictionRow, ModelSnapshotRow, PolicySnapshotRow, TrialRow)


@router.post("", status_code=201, response_model=schemas.SessionPublic)
def create_session(body: schemas.SessionCreate, ctx: Ctx, d: DB):
    from ...robot.config import EpisodeSettings, RigSettings, TrackerSettings

    episode = EpisodeSettings(**body.episode.model_dump(exclude_none=True))
    config = {
        "sim": RigSettings().model_dump(mode="json"),
        "episode": episode.model_dump(mode="json"),
        "tracker": TrackerSettings().model_dump(mode="json"),
        "learner": ctx.settings.learner.changes() | body.learner.changes(),
    }
    driver = body.driver or ctx.settings.driver
    if driver == "sim":
        config["sim"]["realtime"] = body.realtime
    if driver == "lynx":
        config["hardware"] = hardware_settings(ctx, body.hardware).model_dump(mode="json")
    row = SessionRow(
        name=body.name,
        driver=driver,
        block=body.task.block,
        setup=body.task.setup,
        seed=body.seed,
        config=config,
        code_version=code_version(),
        limits_confirmed=driver == "sim",
    )
    d.add(row)
    d.commit()
    d.refresh(row)
    add_event(d, row.id, "session", created=True)
    d.commit()
    return public_session(ctx, d, row)


@router.get("", response_model=list[schemas.SessionPublic])
def list_sessions(ctx: Ctx, d: DB):
    return [public_session(ctx, d, r) for r in d.exec(select(SessionRow).order_by(SessionRow.id))]


@router.get("/{session_id:int}", response_model=schemas.SessionPublic)
def get_session(row: Row, ctx: Ctx, d: DB):
    return public_session(ctx, d, row)


@router.delete("/{session_id:int}", status_code=204)
def delete_session(row: Row, ctx: Ctx, d: DB):
    """The session and everything it owns, in one transaction (rows first, then the session:
    the foreign keys hold at every statement)."""
    if active_job(d, row.id) is not None:
        raise HTTPException(409, "a job is queued or running: cancel it first")
    child = d.exec(select(SessionRow.id).where(SessionRow.parent_id == row.id)).first()
    if child is not None:
        raise HTTPException(
            409,
            f"session {child} was transferred from this one and learns "
            "from its trials: delete it first",
        )
    ctx.manager.close(row.id)
    for table in OWNED:
        d.exec(delete(table).where(table.session_id == row.id))
    d.exec(delete(SessionRow).where(SessionRow.id == row.id))
    d.commit()
    shutil.rmtree(ctx.settings.data / "sessions" / str(row.id), ignore_errors=True)
    return Response(status_code=204)


@router.post("/{session_id:int}/transfer", status_code=201, response_model=schemas.SessionPublic)
def transfer(body: schemas.TransferIn, row: Row, ctx: Ctx, d: DB):
    """The session for the next block, starting from this one's data, model and policy (the
    paper's sequential controllers). Seed its tracker and capture it as usual."""
    block = body.block if body.block is not None else row.block + 1
    refuse_if_blocked(Action.transfer, d, row, top_block=block > 6)
    new = SessionRow(
        name=body.name or f"{row.name or 'session ' + str(row.id)} -> B{block}",
        driver=row.driver,
        block=block,
        setup=body.setup or row.setup,
        seed=row.seed if body.seed is None else body.seed,
        config=row.config,
        code_version=code_version(),
        parent_id=row.id,
        limits_confirmed=row.driver == "sim",  # a new start pose: confirm
        hardware_confirmed=row.hardware_confirmed,
    )
    d.add(new)
    d.commit()
    d.refresh(new)
    add_event(d, new.id, "session", created=True, transferred_from=row.id)
    d.commit()
    return public_session(ctx, d, new)


@router.get("/{session_id:int}/export")
def export(row: Row, d: DB):
    """The whole session as one JSON document (config, trials with their arrays, predictions,
    model and policy snapshots, jobs, events); ``POST /api/sessions/import`` reads it back."""

    def rows(table):
        q = select(table).where(table.session_id == row.id).order_by(table.id)
        return [r.model_dump(mode="json", exclude={"id", "session_id"}) for r in d.exec(q)]

    doc = {
        "format": ARCHIVE_FORMAT,
        "version": 1,
        "session": row.model_dump(mode="json", exclude={"id", "parent_id"}),
        "trials": rows(TrialRow),
        "predictions": rows(PredictionRow),
        "models": rows(ModelSnapshotRow),
        "policies": rows(PolicySnapshotRow),
        "jobs": rows(JobRow),
        "events": rows(EventRow),
    }
    return JSONResponse(
        doc, headers={"Content-Disposition": f'attachment; filename="pilco-session-{row.id}.json"'}
    )


@router.post(
    "/import", status_code=201, response_model=schemas.SessionPublic, max_body_size=MAX_IMPORT_BYTES
)
def import_session(body: SessionArchive, ctx: Ctx, d: DB):
    """A session from its archive, checked whole first (server/api/archive.py). A real arm's
    session opens no port or camera until ``POST .../hardware`` confirms them."""
    real = body.session.driver != "sim"
    taken = body.session.model_dump(exclude={"estop", "limits_confirmed", "hardware_confirmed"})
    new = SessionRow(**taken, limits_confirmed=not real, hardware_confirmed=not real)
    d.add(new)
    d.flush()
    for r in archive_rows(body, new.id):
        d.add(r)
    add_event(d, new.id, "session", imported=True)
    d.commit()
    d.refresh(new)
    return public_session(ctx, d, new)
