"""What every router shares: the service's context, the auth, database and row dependencies,
the session's facts for the rules (``server/rules.py``) and the way to a session's worker."""

from __future__ import annotations

import secrets
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, status
from sqlmodel import Session, select

from ..db import JobRow, SessionRow, TrialRow
from ..manager import Manager, WorkerGone
from ..robot.lynx import LynxCalibration
from ..rules import ACTIVE, Action, Facts, blocked, reasons
from ..session_camera import needs_survey
from ..settings import ServiceSettings
from . import schemas

DBInt = Annotated[int, Path(ge=0, le=2**62, description="an id or index")]


@dataclass
class Context:
    """The service's state, one per app (``app.state.ctx``)."""

    settings: ServiceSettings
    engine: object
    manager: Manager
    token: str | None
    safety_pool: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(2, thread_name_prefix="pilco-estop")
    )
    live_sockets: int = 0


class Refused(Exception):
    """A worker's refusal, answered with its status and its whole reply (``detail`` and, for a
    move cut by e-stop, ``held``)."""

    def __init__(self, status: int, data: dict):
        super().__init__(data.get("detail"))
        self.status, self.data = status, data


def context(request: Request) -> Context:
    return request.app.state.ctx


Ctx = Annotated[Context, Depends(context)]


def token_ok(given: str | None, expected: str | None) -> bool:
    return (
        given is not None
        and expected is not None
        and secrets.compare_digest(given.encode(), expected.encode())
    )


async def auth(request: Request) -> None:  # async: e-stop never waits for the thread pool
    token = request.app.state.ctx.token
    if token is not None and not token_ok(request.headers.get("authorization"), f"Bearer {token}"):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "a bearer token is required",
            headers={"WWW-Authenticate": "Bearer"},
        )


async def auth_or_query(request: Request) -> None:
    """Images and the MJPEG stream also take ``?token=`` (an <img> sends no header)."""
    token = request.app.state.ctx.token
    if token is None or token_ok(request.query_params.get("token"), token):
        return
    await auth(request)


def db(ctx: Ctx):
    ctx.manager.reap()  # before the read begins: every read sees a dead worker at once
    with Session(ctx.engine) as s:
        yield s


DB = Annotated[Session, Depends(db)]


def session_row(session_id: DBInt, d: DB) -> SessionRow:
    row = d.get(SessionRow, session_id)
    if row is None:
        raise HTTPException(404, f"no session {session_id}")
    return row


Row = Annotated[SessionRow, Depends(session_row)]


def job_row(job_id: DBInt, d: DB) -> JobRow:
    job = d.get(JobRow, job_id)
    if job is None:
        raise HTTPException(404, f"no job {job_id}")
    return job


def active_job(d: Session, session_id: int) -> JobRow | None:
    return d.exec(
        select(JobRow).where(JobRow.session_id == session_id, JobRow.status.in_(ACTIVE))
    ).first()


def has_data(d: Session, row: SessionRow) -> bool:
    """Trials of this session or of the one it was transferred from."""
    while row is not None:
        if d.exec(select(TrialRow.id).where(TrialRow.session_id == row.id)).first():
            return True
        row = d.get(SessionRow, row.parent_id) if row.parent_id is not None else None
    return False


def facts(d: Session, row: SessionRow, **given) -> Facts:
    job = active_job(d, row.id)
    last = d.exec(
        select(JobRow).where(JobRow.session_id == row.id).order_by(JobRow.id.desc())
    ).first()
    known = dict(
        estop=row.estop,
        job=None if job is None else f"job {job.id} ({job.kind}) is {job.status}",
        real=row.driver != "sim",
        limits_confirmed=row.limits_confirmed,
        seeded=row.seed_pixel is not None,
        target=row.target is not None,
        captured=row.start_state is not None and row.target is not None,
        has_data=has_data(d, row),
        last_job_interrupted=last is not None and last.status == "interrupted",
        top_block=row.block >= 6,
        needs_survey=needs_survey(row.config, row.driver != "sim"),
    )
    return Facts(**{**known, **given})


def refuse_if_blocked(action: Action, d: Session, row: SessionRow, **given) -> None:
    """409 with the rules' reason."""
    reason = blocked(action, facts(d, row, **given))
    if reason is not None:
        raise HTTPException(409, reason)


def public_session(ctx: Context, d: Session, row: SessionRow) -> schemas.SessionPublic:
    job = active_job(d, row.id)
    n = len(d.exec(select(TrialRow.id).where(TrialRow.session_id == row.id)).all())
    h = ctx.manager.running(row.id)
    return schemas.SessionPublic(
        id=row.id,
        created=row.created,
        name=row.name,
        driver=row.driver,
        task={"block": f"B{row.block}", "setup": row.setup},
        seed=row.seed,
        code_version=row.code_version,
        parent_id=row.parent_id,
        tracker_seeded=row.seed_pixel is not None,
        start_state=row.start_state,
        target=row.target,
        obstacles=row.obstacles,
        estop=row.estop,
        limits_confirmed=row.limits_confirmed,
        hardware_confirmed=row.hardware_confirmed,
        trials=n,
        job=None if job is None else {"id": job.id, "kind": job.kind, "status": job.status},
        worker=h is not None,
        worker_pid=None if h is None else h.process.pid,
        blocked=reasons(facts(d, row)),
    )


def start_worker(ctx: Context, session_id: int):
    """The session's worker (503 when none can start). An imported real session's worker is
    never started before its hardware is confirmed: it would open the port and the camera the
    archive names."""
    with Session(ctx.engine) as d:
        row = d.get(SessionRow, session_id)
        if row is not None and not row.hardware_confirmed:
            raise HTTPException(
                409,
                "confirm this imported session's serial port and camera "
                f"first: POST /api/sessions/{session_id}/hardware",
            )
    try:
        return ctx.manager.worker(session_id)
    except WorkerGone as e:
        raise HTTPException(503, str(e)) from e


def ask(
    ctx: Context, session_id: int, kind: str, args: dict | None = None, timeout: float = 60.0
) -> dict:
    """A quick request to the session's worker; its refusal is answered as it gave it."""
    h = start_worker(ctx, session_id)
    try:
        reply = h.request(kind, args, timeout)
    except (WorkerGone, TimeoutError) as e:
        raise HTTPException(503, str(e)) from e
    if not reply.ok:
        raise Refused(reply.status, {"detail": "failed", **reply.data})
    return reply.data


def calibration(ctx: Context) -> LynxCalibration:
    path = ctx.settings.calibration_path
    return LynxCalibration.load(path if path.exists() else None)


def hardware_settings(ctx: Context, body: schemas.HardwareIn):
    from ..robot.hardware import HardwareSettings

    s = ctx.settings
    return HardwareSettings(
        serial=body.serial or s.serial,
        baud=body.baud or s.baud,
        camera=body.camera or s.camera,
        calibration=calibration(ctx),
    )


def code_version() -> str:
    try:
        return subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=FilePath(__file__).parent,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
