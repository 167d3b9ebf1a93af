"""The session's camera: the latest frame as JPEG, and as an MJPEG stream. Both take the token
as ``?token=`` too (an <img> sends no header)."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Depends, Query
from fastapi.responses import FileResponse, StreamingResponse

from ..deps import Ctx, Row, ask, auth_or_query

router = APIRouter(
    prefix="/api/sessions/{session_id:int}/camera",
    tags=["camera"],
    dependencies=[Depends(auth_or_query)],
)


@router.get("/latest.jpg", response_class=FileResponse)
def latest_jpeg(row: Row, ctx: Ctx):
    path = ctx.settings.data / "sessions" / str(row.id) / "latest.jpg"
    if ctx.manager.running(row.id) is None or not path.exists():
        ask(ctx, row.id, "frame")
    return FileResponse(path, media_type="image/jpeg", headers={"Cache-Control": "no-store"})


@router.get("/stream")
def mjpeg(row: Row, ctx: Ctx, fps: Annotated[float, Query(gt=0, le=30)] = 10.0):
    """MJPEG: the latest frame whenever it changes, at most ``fps`` a second. Frames in between
    are dropped, never queued."""
    path = ctx.settings.data / "sessions" / str(row.id) / "latest.jpg"
    if not path.exists():
        ask(ctx, row.id, "frame")
    period = 1.0 / min(max(fps, 0.5), 30.0)

    async def frames():
        last = None
        while True:
            try:
                stamp = path.stat().st_mtime_ns
                if stamp != last:
                    data = path.read_bytes()
                    last = stamp
                    yield (
                        b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                        + str(len(data)).encode()
                        + b"\r\n\r\n"
                        + data
                        + b"\r\n"
                    )
            except FileNotFoundError:
                pass
            await asyncio.sleep(period)

    return StreamingResponse(frames(), media_type="multipart/x-mixed-replace; boundary=frame")
