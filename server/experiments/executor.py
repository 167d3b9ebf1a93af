"""Many independent jobs, each in a fresh process, on this machine or on a Ray cluster.

A job is a function named ``"module:function"`` and its JSON-able keyword arguments; it returns
a JSON-able dict. Every job runs in a process of its own (the simulator's EGL context and jax
are not fork-safe, and a fresh interpreter makes a run independent of what ran before it), and
the command's own process stores each result as it comes back (``ResultStore``: one JSON file
per job, written whole), so an interrupted or partly failed command resumes where it stopped.

Two backends:

- the local pool (default): one spawned process per job, as many at a time as there are
  ``processes`` (one per core by default);
- Ray (``ray="local"`` starts a cluster on this machine, ``"auto"`` or an address joins one):
  each job is one Ray task of one CPU in a fresh worker process (``max_calls=1``).

A job whose worker process dies (killed, out of memory, a lost node) is run again up to
``retries`` times; one that raises is not (it would raise again). Either way the job is
reported in ``Outcome.failed`` with its reason, never dropped in silence.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import socket
import time
import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

#: Set in every job's process (unless already set there): single-threaded BLAS (small Cholesky
#: solves slow down a hundredfold with oversubscribed threads) and EGL rendering.
JOB_ENV = {"OPENBLAS_NUM_THREADS": "1", "MUJOCO_GL": "egl"}


def default_env() -> dict[str, str]:
    """``JOB_ENV`` and the jax compile cache the jobs share: ``PILCO_JAX_CACHE`` if set, else
    ``data/jax-cache`` (``PILCO_DATA``), as an absolute path (a Ray worker's working directory
    is not the command's)."""
    data = Path(os.environ.get("PILCO_DATA", "data"))
    cache = os.environ.get("PILCO_JAX_CACHE") or str((data / "jax-cache").resolve())
    return {**JOB_ENV, "PILCO_JAX_CACHE": cache}


@dataclass(frozen=True)
class Job:
    name: str  # unique within a command; the result's file name
    fn: str  # "module:function", importable in a fresh process
    kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Backend:
    """Where jobs run: ``ray=None`` the local pool of ``processes`` workers (default: one per
    core); otherwise Ray: ``"local"`` (a cluster of ``processes`` CPUs on this machine),
    ``"auto"`` or a cluster's address."""

    processes: int | None = None
    ray: str | None = None
    retries: int = 2  # re-runs of a job whose worker process died

    def describe(self) -> str:
        if self.ray is None:
            return f"local pool of {self.workers()} processes"
        return f"Ray ({self.ray})"

    def workers(self) -> int:
        return self.processes or os.cpu_count() or 1


@dataclass
class Outcome:
    done: list[str] = field(default_factory=list)  # stored by this call
    failed: dict[str, str] = field(default_factory=dict)  # name -> why
    skipped: list[str] = field(default_factory=list)  # stored before this call


class ResultStore:
    """``<root>/<name>.json`` per finished job, written to a temporary file and renamed, so a
    result is stored whole or not at all; beside the folder, ``<root>-failed.json`` the jobs
    that failed in the last call (with why), so the folder holds results only."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.failures_file = self.root.with_name(self.root.name + "-failed.json")

    def path(self, name: str) -> Path:
        return self.root / f"{name}.json"

    def has(self, name: str) -> bool:
        return self.path(name).exists()

    def save(self, name: str, result: dict[str, Any]) -> None:
        tmp = self.root / f".{name}.tmp"
        tmp.write_text(json.dumps(result))
        os.replace(tmp, self.path(name))

    def load(self, name: str) -> dict[str, Any]:
        return dict(json.loads(self.path(name).read_text()))

    def record_failures(self, failed: dict[str, str]) -> None:
        path = self.failures_file
        if failed:
            path.write_text(json.dumps(failed, indent=1))
        elif path.exists():
            path.unlink()

    def failures(self) -> dict[str, str]:
        path = self.failures_file
        return dict(json.loads(path.read_text())) if path.exists() else {}


def _use_compilation_cache(path: str) -> None:
    """jax's compile cache in ``path`` for this process, without importing jax: its flags take
    their defaults from the environment when it is first imported, so a job that never
    imports jax pays nothing (an import costs ~4 s of CPU). The values are those of
    ``learner.enable_compilation_cache``, which a process that has jax already uses."""
    import sys

    with contextlib.suppress(OSError):  # a node that cannot make it compiles every time
        if "jax" in sys.modules:
            from learner import enable_compilation_cache

            enable_compilation_cache(path)
            return
        os.makedirs(path, exist_ok=True)
        for flag, value in {
            "jax_compilation_cache_dir": path,
            "jax_persistent_cache_min_compile_time_secs": "0.5",
            "jax_persistent_cache_min_entry_size_bytes": "0",
        }.items():
            os.environ.setdefault(flag.upper(), value)


def run_job(fn: str, kwargs: dict[str, Any], env: dict[str, str]) -> dict[str, Any]:
    """What runs in the job's process: the environment, the jax compile cache, the call; the
    result gets where and how long it ran."""
    for k, v in {**JOB_ENV, **env}.items():
        os.environ.setdefault(k, v)
    t0 = time.perf_counter()
    if os.environ.get("PILCO_JAX_CACHE"):
        _use_compilation_cache(os.environ["PILCO_JAX_CACHE"])
    module, _, name = fn.partition(":")
    result = getattr(importlib.import_module(module), name)(**kwargs)
    return {**result, "wall_seconds": time.perf_counter() - t0, "host": socket.gethostname()}


def noop() -> dict[str, Any]:
    """A job that does nothing (``pilco-lab bench sweep``: the cost of a task itself)."""
    return {"pid": os.getpid()}


def execute(
    jobs: Iterable[Job],
    store: ResultStore,
    backend: Backend | None = None,
    *,
    env: dict[str, str] | None = None,
    desc: str = "runs",
) -> Outcome:
    """Run every job not yet in ``store`` and store each result as it arrives. ``env`` is set
    in the jobs' processes, over ``default_env()``. A progress bar on stderr shows the runs
    done, running and left."""
    backend = backend or Backend()
    jobs = list(jobs)
    names = [j.name for j in jobs]
    if len(set(names)) != len(names):
        raise ValueError("job names must be unique")
    skipped = [j.name for j in jobs if store.has(j.name)]
    todo = [j for j in jobs if not store.has(j.name)]
    env = {**default_env(), **(env or {})}
    bar = tqdm(total=len(jobs), initial=len(skipped), desc=desc, unit="run", smoothing=0)
    tally = _Tally(store, Outcome(skipped=skipped), bar)
    try:
        if todo:
            (_run_ray if backend.ray is not None else _run_local)(todo, backend, env, tally)
    finally:
        tally.bar.close()
        store.record_failures(tally.out.failed)
    return tally.out


@dataclass
class _Tally:
    """Where each job's end goes: the store, the outcome and the progress bar."""

    store: ResultStore
    out: Outcome
    bar: tqdm

    def running(self, running: int, left: int) -> None:
        self.bar.set_postfix(running=running, left=left, refresh=True)

    def finished(self, job: Job, result: dict[str, Any]) -> None:
        self.store.save(job.name, result)
        self.out.done.append(job.name)
        self.bar.update(1)

    def failed(self, job: Job, why: str) -> None:
        self.out.failed[job.name] = why
        last = why.strip().splitlines()[-1] if why.strip() else why
        self.bar.write(f"{job.name}: failed: {last}")
        self.bar.update(1)

    def note(self, text: str) -> None:
        self.bar.write(text)


def _die_with_parent() -> None:
    """Linux: the kernel kills this process when the command's process dies, however it dies
    (a SIGTERM or SIGKILL to the command would otherwise leave its jobs running)."""
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _child(conn: Connection, fn: str, kwargs: dict[str, Any], env: dict[str, str]) -> None:
    _die_with_parent()
    try:
        conn.send(("ok", run_job(fn, kwargs, env)))
    except BaseException:
        conn.send(("raised", traceback.format_exc()))
    finally:
        conn.close()


def _run_local(todo: list[Job], backend: Backend, env: dict[str, str], tally: _Tally) -> None:
    """One spawned process per job, at most ``backend.workers()`` at a time: a process that
    dies takes only its own job with it (a pool's death would take every job in flight)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue, attempts = list(todo), {j.name: 0 for j in todo}
    running: dict[Connection, tuple[Job, Any]] = {}
    try:
        while queue or running:
            while queue and len(running) < backend.workers():
                job = queue.pop(0)
                attempts[job.name] += 1
                mine, theirs = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_child, args=(theirs, job.fn, job.kwargs, env))
                proc.start()
                theirs.close()
                running[mine] = (job, proc)
            tally.running(len(running), len(queue))
            ready = mp_wait([*running, *(p.sentinel for _, p in running.values())])
            for conn in [c for c in running if c in ready or running[c][1].sentinel in ready]:
                job, proc = running.pop(conn)
                try:
                    message = conn.recv() if conn.poll() else None
                except EOFError:  # the pipe closed with nothing in it
                    message = None
                conn.close()
                proc.join()
                if message is None:  # it died before it could answer
                    why = f"its worker process died (exit code {proc.exitcode})"
                    if attempts[job.name] > backend.retries:
                        tally.failed(job, why + ", no retries left")
                    else:
                        tally.note(f"{job.name}: {why}; running it again")
                        queue.append(job)
                elif message[0] == "ok":
                    tally.finished(job, message[1])
                else:
                    tally.failed(job, message[1])
    finally:
        for _, proc in running.values():  # interrupted: stop what is still running
            proc.kill()
            proc.join()


def _run_ray(todo: list[Job], backend: Backend, env: dict[str, str], tally: _Tally) -> None:
    try:
        import ray
    except ImportError as e:
        raise SystemExit("--ray needs Ray: pip install -e '.[ray]'") from e
    runtime_env = {"env_vars": env}
    if backend.ray == "local":
        ray.init(
            num_cpus=backend.workers(),
            include_dashboard=False,
            log_to_driver=False,
            runtime_env=runtime_env,
        )
    else:
        try:
            ray.init(address=backend.ray, log_to_driver=False, runtime_env=runtime_env)
        except ConnectionError as e:
            raise SystemExit(f"--ray {backend.ray}: no Ray cluster to join there ({e})") from e
    try:
        remote = ray.remote(
            num_cpus=1, max_calls=1, max_retries=backend.retries, retry_exceptions=False
        )(run_job)
        pending = {remote.remote(j.fn, j.kwargs, env): j for j in todo}
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        while pending:
            tally.running(min(cpus, len(pending)), max(0, len(pending) - cpus))
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    tally.finished(job, ray.get(ref))
                except ray.exceptions.RayTaskError as e:  # the job raised
                    tally.failed(job, str(e))
                except ray.exceptions.RayError as e:  # its worker or node died, retries spent
                    tally.failed(job, f"{type(e).__name__}: {e}")
    finally:
        ray.shutdown()
