"""The 3-D view's replay: the dashboard shows one step of a trial there."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request

from .. import schemas
from ..deps import Row, auth

router = APIRouter(
    prefix="/api/sessions/{session_id:int}", tags=["view"], dependencies=[Depends(auth)]
)


@router.put("/view3d/replay", status_code=204)
def replay(body: schemas.ReplayIn, row: Row, request: Request):
    """Mark a trial's step in the 3-D view (the observed block and its predicted ellipsoid);
    the view's state only, nothing is stored."""
    view = getattr(request.app.state, "view", None)
    if view is None:
        raise HTTPException(409, "the 3-D view is off (--viser-port 0)")
    view.replay(row.id, body.trial, body.step)
