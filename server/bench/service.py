"""``pilco-lab bench service``: API read latency (median, p99) while a policy optimisation runs
in a worker, and the time from a job's start to its first committed trial. The service runs
as ``pilco-lab serve`` in its own process on a free port with a fresh SQLite file.
Goal: read latency p99 under 50 ms while learning runs.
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


def serve(data: Path):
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
    ]
    proc = subprocess.Popen(
        cmd,
        env={**os.environ, "PILCO_DATA": str(data)},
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


def measure(data: Path, readers: int = 3, iterations: int = 2) -> dict:
    import httpx

    proc, c = serve(data)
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
        "learn_iterations": iterations,
        "learn_job_status": job["status"],
    }


def run(out: Path, cpu: int | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="pilco-bench-service-") as tmp:
        result = measure(Path(tmp))
    result["meta"] = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    rows = [
        ("API read latency while learning, median", f"{result['read_median_ms']:.2f} ms", "-"),
        ("API read latency while learning, p99", f"{result['read_p99_ms']:.2f} ms", "< 50 ms"),
        ("API read latency while learning, max", f"{result['read_max_ms']:.2f} ms", "-"),
        (
            "random-trial job start to trial committed",
            f"{result['random_trial_job_to_first_trial_s']:.2f} s",
            "-",
        ),
        (
            "learn job start to first trial committed (fit + policy search + trial)",
            f"{result['learn_job_to_first_trial_s']:.2f} s",
            "-",
        ),
    ]
    text = "\n".join(
        ["| what | value | goal |", "|---|---|---|", *[f"| {a} | {b} | {g} |" for a, b, g in rows]]
    )
    text += f"\n\n({result['reads']} reads by {result['readers']} clients)"
    out.mkdir(parents=True, exist_ok=True)
    (out / "service.json").write_text(json.dumps(result, indent=2))
    (out / "service.md").write_text(text + "\n")
    print(text)
    print(f"written to {out / 'service.json'} and {out / 'service.md'}")
    return result
