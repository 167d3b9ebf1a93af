"""The web process's side of the session workers: start one per active session, send it quick
requests (with ids, so a late answer is never taken for the next one), notice when it died and
mark its running job ``interrupted``."""

from __future__ import annotations

import itertools
import multiprocessing as mp
import threading
import time

from sqlmodel import Session, select

from .db import JobRow, add_event, utcnow
from .worker import Reply

START_TIMEOUT = 180.0  # s: imports, the first jax compile is not here (it is in jobs)


class WorkerGone(RuntimeError):
    pass


class WorkerHandle:
    def __init__(self, session_id: int, db_path: str, data_dir: str):
        from . import worker

        ctx = mp.get_context("spawn")  # a fresh interpreter: EGL and jax are not fork-safe
        self.session_id = session_id
        self.conn, child = ctx.Pipe()
        self.stop = ctx.Event()
        self.process = ctx.Process(target=worker.main, name=f"pilco-worker-{session_id}",
                                   args=(session_id, db_path, data_dir, child, self.stop),
                                   daemon=True)
        self.process.start()
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        reply = self._wait(0, START_TIMEOUT)
        if not reply.ok:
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
                got, reply = self.conn.recv()
                if got == rid:
                    return reply
        raise TimeoutError(f"the worker of session {self.session_id} did not answer in "
                           f"{timeout:.0f} s")

    def request(self, kind: str, args: dict | None = None, timeout: float = 60.0) -> Reply:
        with self._lock:
            rid = next(self._ids)
            try:
                self.conn.send((rid, kind, args or {}))
            except (BrokenPipeError, OSError) as e:
                raise WorkerGone(str(e)) from e
            return self._wait(rid, timeout)

    def close(self, timeout: float = 5.0) -> None:
        try:
            with self._lock:
                self.conn.send((-1, "quit", {}))
        except (BrokenPipeError, OSError):
            pass
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()


class Manager:
    """At most ``max_workers`` workers run at once (each holds a simulation, a renderer and a
    compiled learner); starting one more closes the least recently used idle worker."""

    def __init__(self, engine, db_path: str, data_dir: str, max_workers: int = 4):
        self.engine, self.db_path, self.data_dir = engine, db_path, data_dir
        self.max_workers = max_workers
        self.handles: dict[int, WorkerHandle] = {}
        self._used: dict[int, float] = {}
        self._lock = threading.Lock()

    def worker(self, session_id: int) -> WorkerHandle:
        """The session's worker, started (again) if it is not running."""
        with self._lock:
            self._used[session_id] = time.monotonic()
            h = self.handles.get(session_id)
            if h is not None and h.alive:
                return h
            if h is not None:
                self.mark_interrupted(session_id, "the worker process died")
            self._make_room()
            h = WorkerHandle(session_id, self.db_path, self.data_dir)
            self.handles[session_id] = h
            return h

    def _make_room(self) -> None:
        with Session(self.engine) as db:
            busy = set(db.exec(select(JobRow.session_id).where(
                JobRow.status.in_(("queued", "running")))).all())
        idle = sorted((self._used.get(sid, 0.0), sid) for sid in self.handles if sid not in busy)
        while len(self.handles) >= self.max_workers and idle:
            _, sid = idle.pop(0)
            self.handles.pop(sid).close()
        if len(self.handles) >= self.max_workers:
            raise WorkerGone(f"all {self.max_workers} workers are busy with jobs; try later")

    def running(self, session_id: int) -> WorkerHandle | None:
        h = self.handles.get(session_id)
        return h if h is not None and h.alive else None

    def reap(self) -> None:
        """Mark the jobs of workers that died as interrupted."""
        with self._lock:
            for sid, h in list(self.handles.items()):
                if not h.alive:
                    self.mark_interrupted(sid, "the worker process died")
                    del self.handles[sid]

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
                    add_event(db, job.session_id, "job", id=job.id, status="interrupted",
                              error=reason)
            db.commit()
            return len(jobs)

    def stop(self, session_id: int) -> None:
        h = self.running(session_id)
        if h is not None:
            h.stop.set()

    def close(self, session_id: int | None = None) -> None:
        with self._lock:
            ids = [session_id] if session_id is not None else list(self.handles)
            for sid in ids:
                h = self.handles.pop(sid, None)
                if h is not None:
                    h.close()
