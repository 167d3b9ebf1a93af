"""What the dashboard shows in the 3-D view: a trial's step (replay), the detected tower."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request

from .. import schemas
from ..deps import Row, auth

router = APIRouter(
    prefix="/api/sessions/{session_id:int}", tags=["view"], dependencies=[Depends(auth)]
)


def _view(request: Request):
    view = getattr(request.app.state, "view", None)
    if view is None:
        raise HTTPException(409, "the 3-D view is off (--viser-port 0)")
    return view


@router.put("/view3d/replay", status_code=204)
def replay(body: schemas.ReplayIn, row: Row, request: Request):
    """Mark a trial's step in the 3-D view (the observed block and its predicted ellipsoid);
    the view's state only, nothing is stored."""
    _view(request).replay(row.id, body.trial, body.step)


@router.put("/view3d/detected", status_code=204)
def detected(body: schemas.DetectedIn, row: Row, request: Request):
    """Draw the blocks found in the depth image (camera frame) in the 3-D view, before the
    operator accepts them; the view's state only, nothing is stored."""
    _view(request).show_detected(row.id, body.centres)
