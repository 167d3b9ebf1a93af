"""``pilco-lab bench service``: API read latency (median, p99) while a policy optimisation runs
in a worker, the time from a job's start to its first committed trial, and from a learn job's
start to its first L-BFGS iteration, and what an idle session's worker costs, on a fresh
service twice: cold (``--no-warmup``: the
worker compiles every shape), and compiled ahead (the service's background warm-up,
``server/warmup.py``, done before the session starts). The service runs as ``pilco-lab serve``
in its own process on a free port with a fresh SQLite file and a fresh jax cache.
Goals: read latency p99 under 50 ms while learning runs; first L-BFGS iteration <= 4 s
compiled ahead.
"""

from __future__ import annotations

import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np

READS = (
    "/api/sessions/{sid}",
    "/api/sessions/{sid}/trials",
    "/api/jobs/{job}",
    "/api/sessions/{sid}/trials/0",
    "/api/health",
)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(client, job_id: int) -> dict:
    while True:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.05)


def _first_trial_seconds(client, sid: int, job: dict) -> float:
    started = datetime.fromisoformat(job["started"])
    events = client.get(f"/api/sessions/{sid}/events").json()
    first = min(
        datetime.fromisoformat(e["time"])
        for e in events
        if e["kind"] == "trial" and datetime.fromisoformat(e["time"]) >= started
    )
    return (first - started).total_seconds()


def serve(data: Path, extra: tuple[str, ...] = ()):
    """``pilco-lab serve`` on free ports with a fresh database under ``data``, once it answers:
    (the process, an httpx client on it)."""
    import httpx

    port = _port()
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "serve",
        "--port",
        str(port),
        "--db",
        str(data / "pilco.db"),
        "--viser-port",
        str(_port()),
        *extra,
    ]
    env = {k: v for k, v in os.environ.items() if k != "PILCO_JAX_CACHE"}
    proc = subprocess.Popen(
        cmd,
        env={**env, "PILCO_DATA": str(data)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=300)
    for _ in range(300):
        try:
            client.get("/api/health")
            break
        except httpx.TransportError:
            time.sleep(0.1)
    return proc, client


def _wait_for_warmup(data: Path, timeout: float = 1800) -> float:
    """Seconds until the service's background warm-up wrote its marker."""
    from ..warmup import marker

    t0, path = time.monotonic(), marker(data / "jax-cache")
    while not path.exists():
        if time.monotonic() - t0 > timeout:
            raise RuntimeError("the warm-up did not finish")
        time.sleep(0.5)
    return time.monotonic() - t0


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux: ``/proc``; a child is its thread's)."""
    tasks = Path(f"/proc/{pid}/task").iterdir()
    return [int(c) for t in tasks for c in (t / "children").read_text().split()]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of the process ``pid`` so far (Linux: ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def _idle_cpu(service_pid: int, seconds: float = 5.0) -> float:
    """The share of one core the service's worker processes use while their sessions have no
    job."""

    def used() -> float:
        kids = children(service_pid)
        workers = [k for k in kids if "spawn_main" in Path(f"/proc/{k}/cmdline").read_text()]
        return sum(cpu_seconds(k) for k in workers)

    before = used()
    time.sleep(seconds)
    return (used() - before) / seconds


def measure(data: Path, readers: int = 3, iterations: int = 2, ahead: bool = True) -> dict:
    import httpx

    proc, c = serve(data, () if ahead else ("--no-warmup",))
    warmup_s = _wait_for_warmup(data) if ahead else None
    try:
        sid = c.post("/api/sessions", json={"driver": "sim"}).json()["id"]
        for r in (
            c.post(
                f"/api/sessions/{sid}/tracker/seed",
                json=c.get(f"/api/sessions/{sid}/tracker/suggest").json(),
            ),
            c.post(f"/api/sessions/{sid}/capture", json={}),
        ):
            if r.status_code != 200:
                raise RuntimeError(f"{r.request.url}: {r.status_code} {r.text}")
        r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"})
        r.raise_for_status()
        job = _wait(c, r.json()["id"])
        random_first = _first_trial_seconds(c, sid, job)
        job_id = c.post(
            f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": iterations}
        ).json()["id"]
        samples: list[float] = []
        during: list[bool] = []
        stop = threading.Event()

        def reader():
            with httpx.Client(base_url=c.base_url, timeout=30) as rc:
                k = 0
                while not stop.is_set():
                    path = READS[k % len(READS)].format(sid=sid, job=job_id)
                    t = time.perf_counter()
                    rc.get(path)
                    samples.append(time.perf_counter() - t)
                    phase = (
                        c.get(f"/api/jobs/{job_id}").json()["progress"].get("phase")
                        if k % 20 == 0
                        else None
                    )
                    during.append(phase == "policy")
                    k += 1

        threads = [threading.Thread(target=reader) for _ in range(readers)]
        for t in threads:
            t.start()
        job = _wait(c, job_id)
        stop.set()
        for t in threads:
            t.join()
        learn_first = _first_trial_seconds(c, sid, job)
        first_search = job["progress"].get("first_search_s")
        time.sleep(2.0)  # the job's last writes
        idle = _idle_cpu(proc.pid)
    finally:
        c.close()
        proc.terminate()
        proc.wait(30)
    ms = 1e3 * np.array(samples)
    return {
        "reads": len(ms),
        "readers": readers,
        "read_median_ms": float(np.median(ms)),
        "read_p99_ms": float(np.percentile(ms, 99)),
        "read_max_ms": float(ms.max()),
        "random_trial_job_to_first_trial_s": random_first,
        "learn_job_to_first_trial_s": learn_first,
        "learn_job_to_first_search_iteration_s": first_search,
        "warmup_s": warmup_s,
        "idle_worker_cpu": idle,
        "learn_iterations": iterations,
        "learn_job_status": job["status"],
    }


def run(out: Path, cpu: int | None = None) -> dict:
    result = {}
    for name, ahead in (("cold", False), ("ahead", True)):
        with tempfile.TemporaryDirectory(prefix="pilco-bench-service-") as tmp:
            result[name] = measure(Path(tmp), ahead=ahead)
    result["meta"] = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    cold, ahead = result["cold"], result["ahead"]
    rows = [
        ("API read latency while learning, median", f"{ahead['read_median_ms']:.2f} ms", "-"),
        ("API read latency while learning, p99", f"{ahead['read_p99_ms']:.2f} ms", "< 50 ms"),
        ("API read latency while learning, max", f"{ahead['read_max_ms']:.2f} ms", "-"),
        (
            "random-trial job start to trial committed",
            f"{ahead['random_trial_job_to_first_trial_s']:.2f} s",
            "-",
        ),
        (
            "learn job start to first L-BFGS iteration, cold (compiling)",
            f"{cold['learn_job_to_first_search_iteration_s']:.2f} s",
            "-",
        ),
        (
            "learn job start to first L-BFGS iteration, compiled ahead",
            f"{ahead['learn_job_to_first_search_iteration_s']:.2f} s",
            "<= 4 s",
        ),
        (
            "learn job start to first trial committed, cold / compiled ahead",
            f"{cold['learn_job_to_first_trial_s']:.2f} s / "
            f"{ahead['learn_job_to_first_trial_s']:.2f} s",
            "-",
        ),
        ("the service's background warm-up (server/warmup.py)", f"{ahead['warmup_s']:.0f} s", "-"),
        ("an idle session's worker, share of one core", f"{ahead['idle_worker_cpu']:.1%}", "-"),
    ]
    text = "\n".join(
        ["| what | value | goal |", "|---|---|---|", *[f"| {a} | {b} | {g} |" for a, b, g in rows]]
    )
    text += f"\n\n({ahead['reads']} reads by {ahead['readers']} clients)"
    out.mkdir(parents=True, exist_ok=True)
    (out / "service.json").write_text(json.dumps(result, indent=2))
    (out / "service.md").write_text(text + "\n")
    print(text)
    print(f"written to {out / 'service.json'} and {out / 'service.md'}")
    return result
