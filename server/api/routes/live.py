"""The session's WebSocket: every new event and the running job's progress."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from sqlmodel import Session, select

from ...db import EventRow, SessionRow
from ..deps import DBInt, active_job, token_ok

router = APIRouter(prefix="/api/sessions/{session_id:int}")


async def _disconnected(websocket: WebSocket) -> None:
    """Returns when the client closes or vanishes (the live loop only sends, so without this a
    socket whose client is gone would poll the database for ever)."""
    while (await websocket.receive())["type"] != "websocket.disconnect":
        pass


def _news(engine, session_id: int, after: int):
    with Session(engine) as d:
        new = d.exec(
            select(EventRow)
            .where(EventRow.session_id == session_id, EventRow.id > after)
            .order_by(EventRow.id)
            .limit(200)
        ).all()
        return new, active_job(d, session_id)


@router.websocket("/ws")
async def live(websocket: WebSocket, session_id: DBInt, after: int = 0):
    """Live updates: every new event (trials, jobs, tracker, e-stop, errors) and the running
    job's progress, as JSON messages ``{"type": ..., ...}``."""
    ctx = websocket.app.state.ctx
    if ctx.token is not None and not token_ok(websocket.query_params.get("token"), ctx.token):
        await websocket.close(code=4401)
        return
    with Session(ctx.engine) as d:
        if d.get(SessionRow, session_id) is None:
            await websocket.close(code=4404)
            return
    await websocket.accept()
    ctx.live_sockets += 1
    gone = asyncio.ensure_future(_disconnected(websocket))
    last_progress = None
    try:
        while not gone.done():
            ctx.manager.reap()
            new, job = _news(ctx.engine, session_id, after)
            for e in new:
                after = e.id
                await websocket.send_json(
                    {
                        "type": "event",
                        "id": e.id,
                        "kind": e.kind,
                        "time": e.time.isoformat(),
                        **e.payload,
                    }
                )
            progress = None if job is None else (job.id, job.status, dict(job.progress))
            if progress is not None and progress != last_progress:
                await websocket.send_json(
                    {
                        "type": "progress",
                        "job": job.id,
                        "kind": job.kind,
                        "status": job.status,
                        "iterations": job.params.get("iterations", 1),
                        **job.progress,
                    }
                )
            last_progress = progress
            await asyncio.wait([gone], timeout=0.2)
    except (WebSocketDisconnect, RuntimeError):  # the client went away mid-send
        return
    finally:
        gone.cancel()
        ctx.live_sockets -= 1
