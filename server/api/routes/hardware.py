"""The real arm's hardware: a session's serial port and camera, the arm's calibration."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException

from ...db import SessionRow, add_event
from ...robot.lynx import LynxCalibration
from .. import schemas
from ..deps import DB, Ctx, Row, active_job, auth, calibration, hardware_settings, public_session

router = APIRouter(prefix="/api", tags=["arm"], dependencies=[Depends(auth)])


@router.post("/sessions/{session_id:int}/hardware", response_model=schemas.SessionPublic)
def confirm_hardware(body: schemas.HardwareIn, row: Row, ctx: Ctx, d: DB):
    """Where this real session's arm and camera are on this machine (unset fields: the
    service's settings); a session imported from another machine needs it first."""
    if row.driver == "sim":
        raise HTTPException(409, "a simulated session has no hardware")
    if active_job(d, row.id) is not None:
        raise HTTPException(409, "a job is queued or running")
    ctx.manager.close(row.id)
    r = d.get(SessionRow, row.id)
    r.config = {**r.config, "hardware": hardware_settings(ctx, body).model_dump(mode="json")}
    r.hardware_confirmed = True
    d.add(r)
    add_event(d, row.id, "hardware", confirmed=True, serial=body.serial, camera=body.camera)
    d.commit()
    d.refresh(r)
    return public_session(ctx, d, r)


@router.get("/calibration")
def get_calibration(ctx: Ctx):
    """The real arm's calibration (channels, centre offsets, directions, rest pose); new real
    sessions take a snapshot of it."""
    return calibration(ctx).model_dump(mode="json")


@router.put("/calibration")
def put_calibration(body: LynxCalibration, ctx: Ctx):
    path = ctx.settings.calibration_path
    path.parent.mkdir(parents=True, exist_ok=True)
    body.save(path)
    return body.model_dump(mode="json")
