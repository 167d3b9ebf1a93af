"""The tracker: seed it by a click, the block's pixel (simulation), the camera's pose by a
survey of the arm, capture start and target, measure the target (real arm)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException

from ...rules import Action
from ...session_camera import camera_of
from .. import schemas
from ..deps import DB, Ctx, Row, ask, auth, refuse_if_blocked

router = APIRouter(
    prefix="/api/sessions/{session_id:int}", tags=["tracker"], dependencies=[Depends(auth)]
)


@router.post("/tracker/seed", response_model=schemas.SeedPublic)
def seed_tracker(body: schemas.PixelIn, row: Row, ctx: Ctx):
    cam = row.config["sim"]["camera"]  # a real camera's worker checks its own image size
    if row.driver == "sim" and not (0 <= body.u < cam["width"] and 0 <= body.v < cam["height"]):
        raise HTTPException(
            409, f"pixel ({body.u}, {body.v}) is outside the {cam['width']} x {cam['height']} image"
        )
    return ask(ctx, row.id, "seed", body.model_dump())


@router.get("/tracker/suggest")
def suggest_pixel(row: Row, ctx: Ctx):
    """The block's pixel in the current frame, where the driver knows it (simulation)."""
    if row.driver != "sim":
        raise HTTPException(409, "only the simulation knows where the block is")
    return ask(ctx, row.id, "suggest")


@router.post("/camera/survey", response_model=schemas.CameraPosePublic)
def survey_camera(row: Row, ctx: Ctx, d: DB):
    """Measure the camera's pose in the arm's frame: the arm carries the held block from the
    start pose through poses clear of the tower and back while the tracker follows it
    (server/robot/survey.py); stored as the session's pose once fitted. The kinematic prior
    and the 3-D view see the arm through it."""
    refuse_if_blocked(Action.survey, d, row)
    return {"source": "survey", **ask(ctx, row.id, "survey", timeout=300)}


@router.get("/camera/pose", response_model=schemas.CameraPosePublic)
def camera_pose(row: Row):
    """The pose the session sees the arm through: its survey's, else the settings'."""
    stored = row.config.get("camera_pose")
    if stored:
        return {"source": "survey", **stored}
    return {"source": "settings", **camera_of(row.config).as_dict()}


@router.post("/capture", response_model=schemas.CapturePublic)
def capture(row: Row, ctx: Ctx, d: DB, body: schemas.CaptureIn | None = None):
    body = body or schemas.CaptureIn()
    refuse_if_blocked(
        Action.capture, d, row, target=row.target is not None or body.target is not None
    )
    return ask(ctx, row.id, "capture", body.model_dump(), timeout=120)


@router.post("/obstacles/detect", response_model=schemas.DetectedPublic)
def detect_obstacles(row: Row, ctx: Ctx):
    """The tower's blocks in the current depth frame, as block-sized Gaussians in the camera
    frame (server/robot/scene.py); nothing is stored: ``capture`` stores what the operator
    accepts (``obstacles``: their centres)."""
    return ask(ctx, row.id, "detect")


@router.post("/target", response_model=schemas.TargetPublic)
def measure_target(body: schemas.PixelIn, row: Row, ctx: Ctx, d: DB):
    """Measure the target: the operator puts the block on the tower's top and clicks it."""
    refuse_if_blocked(Action.target, d, row)
    return ask(ctx, row.id, "target", body.model_dump())
