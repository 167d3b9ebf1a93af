"""The arm: workspace limits and their confirmation, jogging, stop, e-stop and its clearing."""

from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, Depends, HTTPException, Request
from sqlmodel import Session

from ...db import SessionRow, add_event
from ...rules import Action
from .. import schemas
from ..deps import DB, Ctx, DBInt, Row, active_job, ask, auth, refuse_if_blocked

router = APIRouter(
    prefix="/api/sessions/{session_id:int}", tags=["arm"], dependencies=[Depends(auth)]
)
ESTOP_WAIT = 1.0  # s: how long the e-stop route waits for the worker to report the arm held


@router.get("/limits", response_model=schemas.LimitsPublic)
def get_limits(row: Row):
    """The workspace limits a real session's operator confirms before the first move."""
    from ...robot.config import RigSettings
    from ...robot.tasks import Task

    sim = RigSettings.from_snapshot(row.config.get("sim", {}))
    hw = row.config.get("hardware")
    rest = hw["calibration"]["rest_ms"] if hw else [1.5] * 4
    return schemas.LimitsPublic(
        driver=row.driver,
        confirmed=row.limits_confirmed,
        servo_limits=sim.limits.model_dump(mode="json"),
        start_pulses_ms=Task(row.block, row.setup).start_pulses(sim).tolist(),
        rest_pulses_ms=list(rest),
        hardware=hw,
    )


@router.post("/limits/confirm")
def confirm_limits(row: Row, ctx: Ctx, d: DB):
    """The operator has checked the limits and that the workspace is clear: the arm ramps
    slowly from its parked pose to the task's start pose. Stored once the arm got there."""
    refuse_if_blocked(Action.confirm_limits, d, row)
    sent = ask(ctx, row.id, "approach", timeout=120)
    r = d.get(SessionRow, row.id)
    r.limits_confirmed = True
    d.add(r)
    add_event(d, row.id, "limits", confirmed=True)
    d.commit()
    return {"confirmed": True, **sent}


@router.post("/arm/move")
def move_arm(body: schemas.MoveIn, row: Row, ctx: Ctx, d: DB):
    """Ramp the arm to the given pulse widths (jogging between jobs)."""
    refuse_if_blocked(Action.move, d, row)
    return ask(ctx, row.id, "move", body.model_dump())


@router.post("/stop")
def stop(row: Row, ctx: Ctx):
    ctx.manager.stop(row.id)
    return {"stopping": True}


def store_estop(engine, session_id: int, active: bool) -> None:
    with Session(engine) as d:
        r = d.get(SessionRow, session_id)
        if r is not None:
            r.estop = active
            d.add(r)
            add_event(d, session_id, "estop", active=active)
            d.commit()


@router.post("/estop", response_model=schemas.EStopPublic)
async def estop(session_id: DBInt, request: Request):
    """Hold the arm now, cancel the job, refuse jobs, moves and captures until cleared. Async
    and off the thread pool: the session's e-stop event reaches the worker's watchdog
    directly (server/safety.py), not through the request pipe."""
    ctx = request.app.state.ctx
    with Session(ctx.engine) as d:  # a WAL read: never waits for a writer
        if d.get(SessionRow, session_id) is None:
            raise HTTPException(404, f"no session {session_id}")
    t0 = time.monotonic()
    line = ctx.manager.estop(session_id)
    held = None
    if ctx.manager.running(session_id) is not None:
        while not line.held.is_set() and time.monotonic() - t0 < ESTOP_WAIT:
            await asyncio.sleep(0.002)
        held = line.held.is_set()
    after = time.monotonic() - t0
    await asyncio.get_running_loop().run_in_executor(
        ctx.safety_pool, store_estop, ctx.engine, session_id, True
    )
    return {"estop": True, "held": held, "held_after_s": after if held else None}


@router.post("/estop/clear")
def clear_estop(row: Row, ctx: Ctx, d: DB):
    """The worker releases the arm's e-stop latch first; only then is the flag cleared."""
    if active_job(d, row.id) is not None:
        raise HTTPException(409, "a job is still winding down")
    line = ctx.manager.line(row.id)
    line.estop.clear()
    try:
        if ctx.manager.running(row.id) is not None:
            ask(ctx, row.id, "clear")
        else:
            line.held.clear()
    except Exception:
        line.estop.set()
        raise
    store_estop(ctx.engine, row.id, False)
    return {"estop": False}
