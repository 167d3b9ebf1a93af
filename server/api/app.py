"""The FastAPI application: the REST API under /api (OpenAPI at /docs), the dashboard's
static files at /. Every operator action is a route; handlers are plain ``def`` (FastAPI runs
them in its thread pool), so a worker busy optimising never blocks the event loop."""

from __future__ import annotations

import asyncio
import secrets
import shutil
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from pathlib import Path as FilePath
from typing import Annotated

from fastapi import (
    Depends,
    FastAPI,
    HTTPException,
    Path,
    Query,
    Request,
    Response,
    WebSocket,
    WebSocketDisconnect,
    status,
)
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.middleware.trustedhost import TrustedHostMiddleware
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from fastapi.staticfiles import StaticFiles
from sqlmodel import Session, delete, select

from ..db import (
    EventRow,
    JobRow,
    ModelSnapshotRow,
    PolicySnapshotRow,
    PredictionRow,
    SessionRow,
    TrialRow,
    add_event,
    make_engine,
)
from ..manager import Manager, WorkerGone
from ..robot.lynx import LynxCalibration
from ..settings import ServiceSettings
from . import openapi, schemas
from .archive import SessionArchive
from .archive import rows as archive_rows
from .guard import SameOrigin, host_names
from .openapi import WebMount

ACTIVE = ("queued", "running")
ESTOP_WAIT = 1.0  # s: how long the e-stop route waits for the worker to report the arm held
DBInt = Annotated[int, Path(ge=0, le=2**62, description="an id or index")]
ARCHIVE_FORMAT = "pilco-lab-session"


async def _disconnected(websocket: WebSocket) -> None:
    """Returns when the client closes or vanishes (the live loop only sends, so without this
    a socket whose client is gone would poll the database for ever)."""
    while (await websocket.receive())["type"] != "websocket.disconnect":
        pass


class Refused(Exception):
    """A worker's refusal, answered with its status and its whole reply (``detail`` and, for a
    move cut by e-stop, ``held``)."""

    def __init__(self, status: int, data: dict):
        super().__init__(data.get("detail"))
        self.status, self.data = status, data


def code_version() -> str:
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                              text=True, timeout=5, cwd=FilePath(__file__).parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def create_app(settings: ServiceSettings | None = None) -> FastAPI:
    settings = settings or ServiceSettings()
    engine = make_engine(settings.db_path)
    manager = Manager(engine, str(settings.db_path), str(settings.data))
    token = settings.token or (secrets.token_urlsafe(24) if settings.needs_token else None)
    safety_pool = ThreadPoolExecutor(2, thread_name_prefix="pilco-estop")  # not the web pool

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        n = manager.mark_interrupted(None, "the service stopped while it ran")
        if n:
            print(f"pilco-lab: {n} job(s) from before the restart marked interrupted")
        if token is not None:
            print(f"pilco-lab: bound to {settings.host}: the API requires "
                  f"'Authorization: Bearer {token}'", flush=True)
        view = None
        if settings.viser_port:
            from ..view3d import SceneView

            view = SceneView(engine, settings.host, settings.viser_port)
            app.state.view = view
        yield
        if view is not None:
            view.close()
        manager.close(timeout=2.5)
        safety_pool.shutdown(wait=False)

    app = FastAPI(title="pilco-lab", version="0.1.0", lifespan=lifespan,
                  description="PILCO learning sessions on a low-cost arm (RSS 2011).",
                  max_body_size=settings.max_body_bytes)
    # outermost last: Host first, then the origin rules, then CORS for configured origins
    if settings.allowed_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.allowed_origins,
                           allow_methods=["*"], allow_headers=["*"])
    app.add_middleware(SameOrigin, allowed_origins=settings.allowed_origins)
    app.add_middleware(TrustedHostMiddleware,
                       allowed_hosts=host_names(settings.host, settings.allowed_hosts))
    app.state.settings, app.state.engine, app.state.manager = settings, engine, manager
    app.state.live_sockets = 0

    def token_ok(given: str | None, expected: str | None) -> bool:
        return given is not None and expected is not None and secrets.compare_digest(
            given.encode(), expected.encode())

    async def auth(request: Request) -> None:  # async: e-stop never waits for the thread pool
        if token is None:
            return
        if not token_ok(request.headers.get("authorization"), f"Bearer {token}"):
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a bearer token is required",
                                headers={"WWW-Authenticate": "Bearer"})

    async def auth_or_query(request: Request) -> None:
        """Images and the MJPEG stream also take ``?token=`` (an <img> sends no header)."""
        if token is None or token_ok(request.query_params.get("token"), token):
            return
        await auth(request)

    def db():
        manager.reap()  # before the read begins: every read sees a dead worker at once
        with Session(engine) as s:
            yield s

    def session_row(session_id: DBInt, d: Session = Depends(db)) -> SessionRow:
        row = d.get(SessionRow, session_id)
        if row is None:
            raise HTTPException(404, f"no session {session_id}")
        return row

    def active_job(d: Session, session_id: int) -> JobRow | None:
        return d.exec(select(JobRow).where(JobRow.session_id == session_id,
                                           JobRow.status.in_(ACTIVE))).first()

    def has_data(d: Session, row: SessionRow) -> bool:
        """Trials of this session or of the one it was transferred from."""
        while row is not None:
            if d.exec(select(TrialRow.id).where(TrialRow.session_id == row.id)).first():
                return True
            row = d.get(SessionRow, row.parent_id) if row.parent_id is not None else None
        return False

    def start_worker(session_id: int):
        """The session's worker (503 when none can start). An imported real session's worker
        is never started before its hardware is confirmed: it would open the port and the
        camera the archive names."""
        with Session(engine) as d:
            row = d.get(SessionRow, session_id)
            if row is not None and not row.hardware_confirmed:
                raise HTTPException(409, "confirm this imported session's serial port and "
                                         f"camera first: POST /api/sessions/{session_id}/"
                                         "hardware")
        try:
            return manager.worker(session_id)
        except WorkerGone as e:
            raise HTTPException(503, str(e)) from e

    def ask(session_id: int, kind: str, args: dict | None = None, timeout: float = 60.0):
        h = start_worker(session_id)
        try:
            reply = h.request(kind, args, timeout)
        except WorkerGone as e:
            raise HTTPException(503, str(e)) from e
        except TimeoutError as e:
            raise HTTPException(503, str(e)) from e
        if not reply.ok:
            raise Refused(reply.status, {"detail": "failed", **reply.data})
        return reply.data

    def public_session(d: Session, row: SessionRow) -> schemas.SessionPublic:
        job = active_job(d, row.id)
        n = len(d.exec(select(TrialRow.id).where(TrialRow.session_id == row.id)).all())
        return schemas.SessionPublic(
            id=row.id, created=row.created, name=row.name, driver=row.driver,
            task={"block": f"B{row.block}", "setup": row.setup}, seed=row.seed,
            code_version=row.code_version, parent_id=row.parent_id,
            tracker_seeded=row.seed_pixel is not None, start_state=row.start_state,
            target=row.target, obstacles=row.obstacles, estop=row.estop,
            limits_confirmed=row.limits_confirmed, trials=n,
            job=None if job is None else {"id": job.id, "kind": job.kind, "status": job.status},
            worker=manager.running(row.id) is not None,
            worker_pid=None if manager.running(row.id) is None
            else manager.running(row.id).process.pid)

    deps = [Depends(auth)]

    def calibration() -> LynxCalibration:
        path = settings.calibration_path
        return LynxCalibration.load(path if path.exists() else None)

    def hardware_settings(body: schemas.HardwareIn):
        from ..robot.hardware import HardwareSettings

        return HardwareSettings(serial=body.serial or settings.serial,
                                baud=body.baud or settings.baud,
                                camera=body.camera or settings.camera, calibration=calibration())

    def confirmed(row: SessionRow) -> None:
        if not row.limits_confirmed:
            raise HTTPException(409, "confirm the workspace limits of the real arm first: "
                                     f"GET, then POST /api/sessions/{row.id}/limits/confirm")

    @app.get("/api/config", tags=["service"])
    def config():
        """What the dashboard needs to know before it has a token: where the 3-D view is, and
        whether the API needs a token."""
        return {"viser_port": settings.viser_port or None, "token_required": token is not None}

    @app.get("/api/health", tags=["service"])
    def health():
        manager.reap()
        return {"status": "ok", "version": app.version, "workers": len(manager.handles),
                "live_sockets": app.state.live_sockets}

    # -- sessions ------------------------------------------------------------------------------
    @app.post("/api/sessions", status_code=201, response_model=schemas.SessionPublic,
              tags=["sessions"], dependencies=deps)
    def create_session(body: schemas.SessionCreate, d: Session = Depends(db)):
        from ..robot.config import EpisodeSettings, SimSettings, TrackerSettings

        episode = EpisodeSettings(horizon=body.episode.horizon, rate=body.episode.rate)
        config = {"sim": SimSettings().model_dump(mode="json"),
                  "episode": episode.model_dump(mode="json"),
                  "tracker": TrackerSettings().model_dump(mode="json")}
        driver = body.driver or settings.driver
        if driver == "sim":
            config["sim"]["realtime"] = body.realtime
        if driver == "lynx":
            config["hardware"] = hardware_settings(body.hardware).model_dump(mode="json")
        row = SessionRow(name=body.name, driver=driver, block=body.task.block,
                         setup=body.task.setup, seed=body.seed, config=config,
                         code_version=code_version(), limits_confirmed=driver == "sim")
        d.add(row)
        d.commit()
        d.refresh(row)
        add_event(d, row.id, "session", created=True)
        d.commit()
        return public_session(d, row)

    @app.get("/api/sessions", response_model=list[schemas.SessionPublic], tags=["sessions"],
             dependencies=deps)
    def list_sessions(d: Session = Depends(db)):
        return [public_session(d, r) for r in d.exec(select(SessionRow).order_by(SessionRow.id))]

    @app.get("/api/sessions/{session_id:int}",
             response_model=schemas.SessionPublic, tags=["sessions"],
             dependencies=deps)
    def get_session(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        return public_session(d, row)

    @app.delete("/api/sessions/{session_id:int}", status_code=204, tags=["sessions"],
                dependencies=deps)
    def delete_session(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        """The session and everything it owns, in one transaction (rows first, then the
        session: the foreign keys hold at every statement)."""
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running: cancel it first")
        child = d.exec(select(SessionRow.id).where(SessionRow.parent_id == row.id)).first()
        if child is not None:
            raise HTTPException(409, f"session {child} was transferred from this one and "
                                     "learns from its trials: delete it first")
        manager.close(row.id)
        for table in (EventRow, JobRow, PredictionRow, ModelSnapshotRow, PolicySnapshotRow,
                      TrialRow):
            d.exec(delete(table).where(table.session_id == row.id))
        d.exec(delete(SessionRow).where(SessionRow.id == row.id))
        d.commit()
        shutil.rmtree(settings.data / "sessions" / str(row.id), ignore_errors=True)
        return Response(status_code=204)

    @app.post("/api/sessions/{session_id:int}/transfer", status_code=201,
              response_model=schemas.SessionPublic, tags=["sessions"], dependencies=deps)
    def transfer(body: schemas.TransferIn, row: SessionRow = Depends(session_row),
                 d: Session = Depends(db)):
        """The session for the next block, starting from this one's data, model and policy
        (the paper's sequential controllers). Seed its tracker and capture it as usual."""
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        if not has_data(d, row):
            raise HTTPException(409, "nothing to transfer: the session has no trials")
        block = body.block if body.block is not None else row.block + 1
        if not 2 <= block <= 6:
            raise HTTPException(409, f"B{row.block} is the top of the tower: no next block")
        new = SessionRow(name=body.name or f"{row.name or 'session ' + str(row.id)} -> B{block}",
                         driver=row.driver, block=block, setup=body.setup or row.setup,
                         seed=row.seed if body.seed is None else body.seed,
                         config=row.config, code_version=code_version(), parent_id=row.id,
                         limits_confirmed=row.driver == "sim",  # a new start pose: confirm
                         hardware_confirmed=row.hardware_confirmed)
        d.add(new)
        d.commit()
        d.refresh(new)
        add_event(d, new.id, "session", created=True, transferred_from=row.id)
        d.commit()
        return public_session(d, new)

    @app.get("/api/sessions/{session_id:int}/export", tags=["sessions"], dependencies=deps)
    def export(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        """The whole session as one JSON document (config, trials with their arrays,
        predictions, model and policy snapshots, jobs, events); ``POST /api/sessions/import``
        reads it back."""
        def rows(table):
            q = select(table).where(table.session_id == row.id).order_by(table.id)
            return [r.model_dump(mode="json", exclude={"id", "session_id"}) for r in d.exec(q)]

        doc = {"format": ARCHIVE_FORMAT, "version": 1,
               "session": row.model_dump(mode="json", exclude={"id", "parent_id"}),
               "trials": rows(TrialRow), "predictions": rows(PredictionRow),
               "models": rows(ModelSnapshotRow), "policies": rows(PolicySnapshotRow),
               "jobs": rows(JobRow), "events": rows(EventRow)}
        return JSONResponse(doc, headers={
            "Content-Disposition": f'attachment; filename="pilco-session-{row.id}.json"'})

    @app.post("/api/sessions/import", status_code=201, response_model=schemas.SessionPublic,
              tags=["sessions"], dependencies=deps, max_body_size=settings.max_import_bytes)
    def import_session(body: SessionArchive, d: Session = Depends(db)):
        """A session from its archive, checked whole first (server/api/archive.py). A real
        arm's session opens no port or camera until ``POST .../hardware`` confirms them."""
        real = body.session.driver != "sim"
        taken = body.session.model_dump(exclude={"estop", "limits_confirmed",
                                                  "hardware_confirmed"})
        new = SessionRow(**taken, limits_confirmed=not real, hardware_confirmed=not real)
        d.add(new)
        d.flush()
        for r in archive_rows(body, new.id):
            d.add(r)
        add_event(d, new.id, "session", imported=True)
        d.commit()
        d.refresh(new)
        return public_session(d, new)

    @app.post("/api/sessions/{session_id:int}/hardware", response_model=schemas.SessionPublic,
              tags=["arm"], dependencies=deps)
    def confirm_hardware(body: schemas.HardwareIn, row: SessionRow = Depends(session_row),
                         d: Session = Depends(db)):
        """Where this real session's arm and camera are on this machine (unset fields: the
        service's settings); a session imported from another machine needs it first."""
        if row.driver == "sim":
            raise HTTPException(409, "a simulated session has no hardware")
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        manager.close(row.id)
        r = d.get(SessionRow, row.id)
        r.config = {**r.config, "hardware": hardware_settings(body).model_dump(mode="json")}
        r.hardware_confirmed = True
        d.add(r)
        add_event(d, row.id, "hardware", confirmed=True, serial=body.serial, camera=body.camera)
        d.commit()
        d.refresh(r)
        return public_session(d, r)

    # -- tracker, capture, arm -------------------------------------------------------------------
    @app.post("/api/sessions/{session_id:int}/tracker/seed", response_model=schemas.SeedPublic,
              tags=["tracker"], dependencies=deps)
    def seed_tracker(body: schemas.PixelIn, row: SessionRow = Depends(session_row)):
        cam = row.config["sim"]["camera"]  # a real camera's worker checks its own image size
        if row.driver == "sim" and not (0 <= body.u < cam["width"] and 0 <= body.v < cam["height"]):
            raise HTTPException(409, f"pixel ({body.u}, {body.v}) is outside the "
                                     f"{cam['width']} x {cam['height']} image")
        return ask(row.id, "seed", body.model_dump())

    @app.get("/api/sessions/{session_id:int}/tracker/suggest", tags=["tracker"], dependencies=deps)
    def suggest_pixel(row: SessionRow = Depends(session_row)):
        """The block's pixel in the current frame, where the driver knows it (simulation)."""
        if row.driver != "sim":
            raise HTTPException(409, "only the simulation knows where the block is")
        return ask(row.id, "suggest")

    @app.post("/api/sessions/{session_id:int}/capture", response_model=schemas.CapturePublic,
              tags=["tracker"], dependencies=deps)
    def capture(body: schemas.CaptureIn | None = None, row: SessionRow = Depends(session_row),
                d: Session = Depends(db)):
        body = body or schemas.CaptureIn()
        if row.estop:
            raise HTTPException(409, "e-stop is active: clear it first")
        confirmed(row)
        if row.seed_pixel is None:
            raise HTTPException(409, "the tracker is not seeded: seed it on the block first")
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        return ask(row.id, "capture", body.model_dump(), timeout=120)

    @app.post("/api/sessions/{session_id:int}/target", response_model=schemas.TargetPublic,
              tags=["tracker"], dependencies=deps)
    def measure_target(body: schemas.PixelIn, row: SessionRow = Depends(session_row),
                       d: Session = Depends(db)):
        """Measure the target: the operator puts the block on the tower's top and clicks it."""
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        return ask(row.id, "target", body.model_dump())

    @app.get("/api/sessions/{session_id:int}/limits", response_model=schemas.LimitsPublic,
             tags=["arm"], dependencies=deps)
    def get_limits(row: SessionRow = Depends(session_row)):
        """The workspace limits a real session's operator confirms before the first move."""
        from ..robot.config import SimSettings
        from ..robot.tasks import Task

        sim = SimSettings.model_validate(row.config.get("sim", {}))
        hw = row.config.get("hardware")
        rest = hw["calibration"]["rest_ms"] if hw else [1.5] * 4
        return schemas.LimitsPublic(
            driver=row.driver, confirmed=row.limits_confirmed,
            servo_limits=sim.limits.model_dump(mode="json"),
            start_pulses_ms=Task(row.block, row.setup).start_pulses(sim).tolist(),
            rest_pulses_ms=list(rest), hardware=hw)

    @app.post("/api/sessions/{session_id:int}/limits/confirm", tags=["arm"], dependencies=deps)
    def confirm_limits(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        """The operator has checked the limits and that the workspace is clear: the arm ramps
        slowly from its parked pose to the task's start pose."""
        if row.estop:
            raise HTTPException(409, "e-stop is active: clear it first")
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        sent = ask(row.id, "approach", timeout=120)  # stored only once the arm got there
        r = d.get(SessionRow, row.id)
        r.limits_confirmed = True
        d.add(r)
        add_event(d, row.id, "limits", confirmed=True)
        d.commit()
        return {"confirmed": True, **sent}

    @app.get("/api/calibration", tags=["arm"], dependencies=deps)
    def get_calibration():
        """The real arm's calibration (channels, centre offsets, directions, rest pose);
        new real sessions take a snapshot of it."""
        return calibration().model_dump(mode="json")

    @app.put("/api/calibration", tags=["arm"], dependencies=deps)
    def put_calibration(body: LynxCalibration):
        settings.calibration_path.parent.mkdir(parents=True, exist_ok=True)
        body.save(settings.calibration_path)
        return body.model_dump(mode="json")

    @app.post("/api/sessions/{session_id:int}/stop", tags=["arm"], dependencies=deps)
    def stop(row: SessionRow = Depends(session_row)):
        manager.stop(row.id)
        return {"stopping": True}

    def store_estop(session_id: int, active: bool) -> bool:
        with Session(engine) as d:
            r = d.get(SessionRow, session_id)
            if r is None:
                return False
            r.estop = active
            d.add(r)
            add_event(d, session_id, "estop", active=active)
            d.commit()
            return True

    @app.post("/api/sessions/{session_id:int}/estop", tags=["arm"], dependencies=deps,
              response_model=schemas.EStopPublic)
    async def estop(session_id: DBInt):
        """Hold the arm now, cancel the job, refuse jobs, moves and captures until cleared.
        Async and off the thread pool: the session's e-stop event reaches the worker's
        watchdog directly (server/safety.py), not through the request pipe."""
        loop = asyncio.get_running_loop()
        with Session(engine) as d:  # a WAL read: never waits for a writer
            if d.get(SessionRow, session_id) is None:
                raise HTTPException(404, f"no session {session_id}")
        t0 = time.monotonic()
        line = manager.estop(session_id)
        held = None
        if manager.running(session_id) is not None:
            while not line.held.is_set() and time.monotonic() - t0 < ESTOP_WAIT:
                await asyncio.sleep(0.002)
            held = line.held.is_set()
        after = time.monotonic() - t0
        await loop.run_in_executor(safety_pool, store_estop, session_id, True)
        return {"estop": True, "held": held, "held_after_s": after if held else None}

    @app.post("/api/sessions/{session_id:int}/estop/clear", tags=["arm"], dependencies=deps)
    def clear_estop(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        """The worker releases the arm's e-stop latch first; only then is the flag cleared."""
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is still winding down")
        line = manager.line(row.id)
        line.estop.clear()
        try:
            if manager.running(row.id) is not None:
                ask(row.id, "clear")
            else:
                line.held.clear()
        except Exception:
            line.estop.set()
            raise
        store_estop(row.id, False)
        return {"estop": False}

    @app.post("/api/sessions/{session_id:int}/arm/move", tags=["arm"], dependencies=deps)
    def move_arm(body: schemas.MoveIn, row: SessionRow = Depends(session_row),
                 d: Session = Depends(db)):
        """Ramp the arm to the given pulse widths (jogging between jobs)."""
        if row.estop:
            raise HTTPException(409, "e-stop is active: clear it first")
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        confirmed(row)
        return ask(row.id, "move", body.model_dump())

    @app.post("/api/sessions/{session_id:int}/resume", status_code=201,
              response_model=schemas.JobPublic, tags=["jobs"], dependencies=deps)
    def resume(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        """Continue the last interrupted job from the last committed trial: a learn job gets
        the iterations it had left, a trial job runs again if its trial was not committed."""
        manager.reap()
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        last = d.exec(select(JobRow).where(JobRow.session_id == row.id)
                      .order_by(JobRow.id.desc())).first()
        if last is None or last.status != "interrupted":
            raise HTTPException(409, "the last job was not interrupted: nothing to resume")
        done = len(d.exec(select(TrialRow.id).where(TrialRow.job_id == last.id)).all())
        params = dict(last.params)
        params.pop("cancel", None)
        if last.kind == "learn":
            params["iterations"] = int(params.get("iterations", 1)) - done
        elif last.kind == "test":
            params["runs"] = int(params.get("runs", 1)) - done
        elif done:
            raise HTTPException(409, "the interrupted trial was committed: nothing to resume")
        if min(params.get("iterations", 1), params.get("runs", 1)) < 1:
            raise HTTPException(409, "the interrupted job had finished its trials")
        return queue_job(d, row.id, last.kind, {**params, "resumes": last.id}, resumes=last.id)

    # -- camera --------------------------------------------------------------------------------
    @app.get("/api/sessions/{session_id:int}/camera/latest.jpg", tags=["camera"],
             dependencies=[Depends(auth_or_query)], response_class=FileResponse)
    def latest_jpeg(row: SessionRow = Depends(session_row)):
        path = settings.data / "sessions" / str(row.id) / "latest.jpg"
        h = manager.running(row.id)
        if h is None or not path.exists():
            ask(row.id, "frame")
        return FileResponse(path, media_type="image/jpeg",
                            headers={"Cache-Control": "no-store"})

    @app.get("/api/sessions/{session_id:int}/camera/stream", tags=["camera"],
             dependencies=[Depends(auth_or_query)])
    def mjpeg(row: SessionRow = Depends(session_row),
              fps: Annotated[float, Query(gt=0, le=30)] = 10.0):
        """MJPEG: the latest frame whenever it changes, at most ``fps`` a second. Frames in
        between are dropped, never queued."""
        path = settings.data / "sessions" / str(row.id) / "latest.jpg"
        if not path.exists():
            ask(row.id, "frame")
        period = 1.0 / min(max(fps, 0.5), 30.0)

        async def frames():
            last = None
            while True:
                try:
                    stamp = path.stat().st_mtime_ns
                    if stamp != last:
                        data = path.read_bytes()
                        last = stamp
                        yield (b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                               + str(len(data)).encode() + b"\r\n\r\n" + data + b"\r\n")
                except FileNotFoundError:
                    pass
                await asyncio.sleep(period)

        return StreamingResponse(frames(), media_type="multipart/x-mixed-replace; boundary=frame")

    @app.websocket("/api/sessions/{session_id:int}/ws")
    async def live(websocket: WebSocket, session_id: DBInt, after: int = 0):
        """Live updates: every new event (trials, jobs, tracker, e-stop, errors) and the
        running job's progress, as JSON messages ``{"type": ..., ...}``."""
        if token is not None and not token_ok(websocket.query_params.get("token"), token):
            await websocket.close(code=4401)
            return
        with Session(engine) as d:
            if d.get(SessionRow, session_id) is None:
                await websocket.close(code=4404)
                return
        await websocket.accept()
        app.state.live_sockets += 1
        gone = asyncio.ensure_future(_disconnected(websocket))
        last_progress = None
        try:
            while not gone.done():
                manager.reap()
                with Session(engine) as d:
                    new = d.exec(select(EventRow).where(EventRow.session_id == session_id,
                                                        EventRow.id > after)
                                 .order_by(EventRow.id).limit(200)).all()
                    job = active_job(d, session_id)
                for e in new:
                    after = e.id
                    await websocket.send_json({"type": "event", "id": e.id, "kind": e.kind,
                                               "time": e.time.isoformat(), **e.payload})
                progress = None if job is None else (job.id, job.status, dict(job.progress))
                if progress is not None and progress != last_progress:
                    await websocket.send_json({"type": "progress", "job": job.id,
                                               "kind": job.kind, "status": job.status,
                                               "iterations": job.params.get("iterations", 1),
                                               **job.progress})
                last_progress = progress
                await asyncio.wait([gone], timeout=0.2)
        except (WebSocketDisconnect, RuntimeError):  # the client went away mid-send
            return
        finally:
            gone.cancel()
            app.state.live_sockets -= 1

    # -- jobs ----------------------------------------------------------------------------------
    @app.post("/api/sessions/{session_id:int}/jobs", status_code=201,
              response_model=schemas.JobPublic,
              tags=["jobs"], dependencies=deps)
    def create_job(body: schemas.JobCreate, row: SessionRow = Depends(session_row),
                   d: Session = Depends(db)):
        if row.estop:
            raise HTTPException(409, "e-stop is active: clear it first")
        job = active_job(d, row.id)
        if job is not None:
            raise HTTPException(409, f"job {job.id} ({job.kind}) is {job.status}")
        confirmed(row)
        if row.seed_pixel is None:
            raise HTTPException(409, "the tracker is not seeded: seed it on the block first")
        if row.start_state is None or row.target is None:
            raise HTTPException(409, "capture the start state and the target first")
        if body.kind in ("learn", "test") and not has_data(d, row):
            raise HTTPException(409, "run the random trial first")
        params = {"iterations": body.iterations} if body.kind == "learn" else (
            {"runs": body.runs} if body.kind == "test" else {})
        return queue_job(d, row.id, body.kind, params)

    def queue_job(d: Session, session_id: int, kind: str, params: dict, **event) -> JobRow:
        """Start the session's worker (503 stores nothing), then queue the job: the worker
        claims it itself."""
        start_worker(session_id)
        job = JobRow(session_id=session_id, kind=kind, params=params)
        d.add(job)
        add_event(d, session_id, "job", status="queued", job=kind, **event)
        d.commit()
        d.refresh(job)
        return job

    @app.get("/api/sessions/{session_id:int}/jobs", response_model=list[schemas.JobPublic],
             tags=["jobs"], dependencies=deps)
    def list_jobs(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        return d.exec(select(JobRow).where(JobRow.session_id == row.id).order_by(JobRow.id)).all()

    def job_row(job_id: DBInt, d: Session = Depends(db)) -> JobRow:
        manager.reap()
        job = d.get(JobRow, job_id)
        if job is None:
            raise HTTPException(404, f"no job {job_id}")
        return job

    @app.get("/api/jobs/{job_id:int}",
             response_model=schemas.JobPublic, tags=["jobs"], dependencies=deps)
    def get_job(job: JobRow = Depends(job_row)):
        return job

    @app.post("/api/jobs/{job_id:int}/cancel", response_model=schemas.JobPublic, tags=["jobs"],
              dependencies=deps)
    def cancel_job(job: JobRow = Depends(job_row), d: Session = Depends(db)):
        if job.status not in ACTIVE:
            raise HTTPException(409, f"job {job.id} is already {job.status}")
        if job.status == "queued":
            job.status = "cancelled"
        job.params = {**job.params, "cancel": True}
        d.add(job)
        d.commit()
        d.refresh(job)
        manager.stop(job.session_id)
        return job

    # -- trials and snapshots ------------------------------------------------------------------
    def summary(t: TrialRow) -> dict:
        return dict(index=t.index, kind=t.kind, started=t.started, finished=t.finished,
                    complete=t.complete, excluded=t.excluded, cost=t.cost,
                    predicted_cost=t.predicted_cost, distance_cm=t.distance_cm,
                    collisions=t.collisions, deposit=t.deposit, lost_steps=len(t.lost))

    def trial_row(d: Session, session_id: int, index: int) -> TrialRow:
        t = d.exec(select(TrialRow).where(TrialRow.session_id == session_id,
                                          TrialRow.index == index)).first()
        if t is None:
            raise HTTPException(404, f"session {session_id} has no trial {index}")
        return t

    @app.get("/api/sessions/{session_id:int}/trials", response_model=list[schemas.TrialSummary],
             tags=["trials"], dependencies=deps)
    def list_trials(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        rows = d.exec(select(TrialRow).where(TrialRow.session_id == row.id)
                      .order_by(TrialRow.index))
        return [summary(t) for t in rows]

    @app.get("/api/sessions/{session_id:int}/trials/{index:int}",
             response_model=schemas.TrialPublic,
             tags=["trials"], dependencies=deps)
    def get_trial(index: DBInt, row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        t = trial_row(d, row.id, index)
        return {**summary(t), "states": t.states, "controls": t.controls,
                "state_times": t.state_times, "control_times": t.control_times,
                "true_states": t.true_states, "lost": t.lost}

    @app.patch("/api/sessions/{session_id:int}/trials/{index:int}",
               response_model=schemas.TrialSummary,
               tags=["trials"], dependencies=deps)
    def patch_trial(index: DBInt, body: schemas.TrialPatch, row: SessionRow = Depends(session_row),
                    d: Session = Depends(db)):
        """Exclude a trial from training (or include it again); trials are never deleted."""
        if active_job(d, row.id) is not None:
            raise HTTPException(409, "a job is queued or running")
        t = trial_row(d, row.id, index)
        t.excluded = body.excluded
        d.add(t)
        d.commit()
        d.refresh(t)
        manager.close(row.id)  # the learner is rebuilt from the database with the change
        return summary(t)

    @app.get("/api/sessions/{session_id:int}/predictions",
             response_model=list[schemas.PredictionPublic],
             tags=["trials"], dependencies=deps)
    def predictions(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        return d.exec(select(PredictionRow).where(PredictionRow.session_id == row.id)
                      .order_by(PredictionRow.trial_index)).all()

    @app.get("/api/sessions/{session_id:int}/models",
             response_model=list[schemas.ModelSnapshotPublic],
             tags=["trials"], dependencies=deps)
    def models(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        return d.exec(select(ModelSnapshotRow).where(ModelSnapshotRow.session_id == row.id)
                      .order_by(ModelSnapshotRow.trial_index)).all()

    @app.get("/api/sessions/{session_id:int}/policies",
             response_model=list[schemas.PolicySnapshotPublic],
             tags=["trials"], dependencies=deps)
    def policies(row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        return d.exec(select(PolicySnapshotRow).where(PolicySnapshotRow.session_id == row.id)
                      .order_by(PolicySnapshotRow.trial_index)).all()

    @app.get("/api/sessions/{session_id:int}/events", response_model=list[schemas.EventPublic],
             tags=["sessions"], dependencies=deps)
    def events(after: Annotated[int, Query(ge=0, le=2**62)] = 0,
               row: SessionRow = Depends(session_row), d: Session = Depends(db)):
        return d.exec(select(EventRow).where(EventRow.session_id == row.id, EventRow.id > after)
                      .order_by(EventRow.id).limit(500)).all()

    @app.exception_handler(RequestValidationError)
    def invalid(_request: Request, exc: RequestValidationError):
        """422 with one readable message (the offending input is not echoed: it may be NaN,
        which JSON cannot carry)."""
        parts = [f"{'.'.join(str(p) for p in e['loc'] if p != 'body')}: {e['msg']}"
                 for e in exc.errors()]
        return JSONResponse({"detail": "; ".join(parts)}, status_code=422)

    @app.exception_handler(Refused)
    def refused(_request: Request, exc: Refused):
        return JSONResponse(exc.data, status_code=exc.status)

    @app.exception_handler(ValueError)
    def value_error(_request: Request, exc: ValueError):
        return JSONResponse({"detail": str(exc)}, status_code=422)

    openapi.install(app, token_required=token is not None)
    if settings.web.is_dir():
        app.router.routes.append(WebMount("/", StaticFiles(directory=settings.web, html=True),
                                          name="web"))
    return app
