"""The web process's side of the session workers: start one per active session, send it quick
requests (with ids, so a late answer is never taken for the next one), notice when it died and
mark its running job ``interrupted``."""

from __future__ import annotations

import itertools
import multiprocessing as mp
import threading
import time

from sqlmodel import Session, select

from .db import JobRow, SessionRow, add_event, utcnow
from .safety import SafetyLine
from .transport import Reply

START_TIMEOUT = 180.0  # s: imports, the first jax compile is not here (it is in jobs)


class WorkerGone(RuntimeError):
    pass


class WorkerHandle:
    def __init__(self, session_id: int, db_path: str, data_dir: str, line: SafetyLine):
        ctx = mp.get_context("spawn")  # a fresh interpreter: EGL and jax are not fork-safe
        self.session_id, self.line = session_id, line
        self.conn, child = ctx.Pipe()
        # by name, so that the web process never imports the worker (jax, MuJoCo)
        self.process = ctx.Process(
            target=_worker_main,
            name=f"pilco-worker-{session_id}",
            args=(session_id, db_path, data_dir, child, line),
            daemon=True,
        )
        self.process.start()
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        try:
            reply = self._wait(0, START_TIMEOUT)
        except TimeoutError as e:  # never leave a process that may hold the arm behind
            self.join(0.0)
            raise WorkerGone(str(e)) from e
        if not reply.ok:
            self.join(5.0)
            raise WorkerGone(reply.data.get("detail", "the worker failed to start"))

    @property
    def alive(self) -> bool:
        return self.process.is_alive()

    def _wait(self, rid: int, timeout: float) -> Reply:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not self.process.is_alive() and not self.conn.poll():
                raise WorkerGone(f"the worker of session {self.session_id} died")
            if self.conn.poll(0.05):
                try:
                    got, reply = self.conn.recv()
                except (EOFError, OSError) as e:  # it died, maybe halfway through a reply
                    raise WorkerGone(f"the worker of session {self.session_id} died: {e}") from e
                if got == rid:
                    return reply
        raise TimeoutError(
            f"the worker of session {self.session_id} did not answer in {timeout:.0f} s"
        )

    def request(self, kind: str, args: dict | None = None, timeout: float = 60.0) -> Reply:
        with self._lock:
            rid = next(self._ids)
            try:
                self.conn.send((rid, kind, args or {}))
            except (BrokenPipeError, OSError) as e:
                raise WorkerGone(str(e)) from e
            return self._wait(rid, timeout)

    def wake(self) -> None:
        """Tell the worker a job is queued (no answer): it claims it at once, and otherwise
        looks for queued jobs only every ``worker.CLAIM_EVERY`` seconds."""
        try:
            with self._lock:
                self.conn.send((0, "wake", {}))
        except (BrokenPipeError, OSError):
            pass

    def quit(self) -> None:
        """Ask the worker to finish: it ends a running trial (kept as incomplete), marks its
        job interrupted and exits."""
        self.line.stop.set()
        try:
            with self._lock:
                self.conn.send((-1, "quit", {}))
        except (BrokenPipeError, OSError):
            pass

    def join(self, timeout: float) -> None:
        self.process.join(max(0.0, timeout))
        if self.process.is_alive():
            self.process.kill()
            self.process.join()

    def close(self, timeout: float = 5.0) -> None:
        self.quit()
        self.join(timeout)


def _worker_main(*args) -> None:
    from .worker import main

    main(*args)


class Manager:
    """At most ``max_workers`` workers run at once (each holds a simulation, a renderer and a
    compiled learner); starting one more closes the least recently used idle worker.

    Each session has a ``SafetyLine`` for as long as the service runs, whether or not a worker
    is up: an e-stop set while a worker starts reaches it as soon as it has opened the arm.
    ``_start`` serialises starting workers (minutes at worst); ``_lock`` only guards the
    dictionaries, so reads (``running``, ``reap``) never wait behind a start."""

    def __init__(self, engine, db_path: str, data_dir: str, max_workers: int = 4):
        self.engine, self.db_path, self.data_dir = engine, db_path, data_dir
        self.max_workers = max_workers
        self.handles: dict[int, WorkerHandle] = {}
        self.lines: dict[int, SafetyLine] = {}
        self._used: dict[int, float] = {}
        self._lock = threading.Lock()
        self._start = threading.Lock()

    def line(self, session_id: int) -> SafetyLine:
        with self._lock:
            line = self.lines.get(session_id)
            if line is None:
                with Session(self.engine) as db:
                    row = db.get(SessionRow, session_id)
                line = self.lines[session_id] = SafetyLine.new(bool(row and row.estop))
            return line

    def worker(self, session_id: int) -> WorkerHandle:
        """The session's worker, started (again) if it is not running."""
        line = self.line(session_id)
        with self._start:
            self._used[session_id] = time.monotonic()
            h = self.handles.get(session_id)
            if h is not None and h.alive:
                return h
            self.reap()
            self._make_room()
            line.stop.clear()
            h = WorkerHandle(session_id, self.db_path, self.data_dir, line)
            with self._lock:
                self.handles[session_id] = h
            return h

    def _make_room(self) -> None:
        with Session(self.engine) as db:
            busy = set(
                db.exec(
                    select(JobRow.session_id).where(JobRow.status.in_(("queued", "running")))
                ).all()
            )
        idle = sorted((self._used.get(sid, 0.0), sid) for sid in self.handles if sid not in busy)
        while len(self.handles) >= self.max_workers and idle:
            _, sid = idle.pop(0)
            with self._lock:
                h = self.handles.pop(sid)
            h.close()
        if len(self.handles) >= self.max_workers:
            raise WorkerGone(f"all {self.max_workers} workers are busy with jobs; try later")

    def running(self, session_id: int) -> WorkerHandle | None:
        h = self.handles.get(session_id)
        return h if h is not None and h.alive else None

    def reap(self) -> None:
        """Mark the jobs of workers that died as interrupted (cheap: called on every read)."""
        for sid, h in list(self.handles.items()):
            if h.alive:
                continue
            with self._lock:
                if self.handles.get(sid) is not h:
                    continue
                del self.handles[sid]
            self.mark_interrupted(sid, "the worker process died")

    def mark_interrupted(self, session_id: int | None, reason: str) -> int:
        with Session(self.engine) as db:
            q = select(JobRow).where(JobRow.status.in_(("running", "queued")))
            if session_id is not None:
                q = q.where(JobRow.session_id == session_id)
            jobs = db.exec(q).all()
            for job in jobs:
                if job.status == "running" or session_id is None:
                    job.status, job.error, job.finished = "interrupted", reason, utcnow()
                    db.add(job)
                    add_event(
                        db, job.session_id, "job", id=job.id, status="interrupted", error=reason
                    )
            db.commit()
            return len(jobs)

    def stop(self, session_id: int) -> None:
        self.line(session_id).stop.set()

    def estop(self, session_id: int) -> SafetyLine:
        """Set the session's e-stop line (the worker's watchdog holds the arm within a poll)."""
        line = self.line(session_id)
        line.estop.set()
        line.stop.set()
        return line

    def close(self, session_id: int | None = None, timeout: float = 5.0) -> None:
        """Close one worker, or all at once (shutdown): every worker is asked to quit first,
        then all are joined against one deadline."""
        with self._lock:
            ids = [session_id] if session_id is not None else list(self.handles)
            handles = [h for h in (self.handles.pop(sid, None) for sid in ids) if h is not None]
        for h in handles:
            h.quit()
        deadline = time.monotonic() + timeout
        for h in handles:
            h.join(deadline - time.monotonic())
        for h in handles:
            self.mark_interrupted(h.session_id, "the service stopped while it ran")
