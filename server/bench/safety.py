"""``pilco-lab bench safety``: e-stop to hold in every state a worker can be in, on the simulated
arm paced to the wall clock (``"realtime": true``), through a real ``pilco-lab serve`` with a
fresh SQLite file. For each try: the time until ``POST .../estop`` answered, and the time until
the worker reported the arm held (``held_after_s``: the web process sets the session's e-stop
event, the worker's watchdog holds the arm and sets ``held``). Median and max over the tries.
Goal: every max hold <= 0.15 s (one 10 ms poll plus the command in flight).
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

GOAL_S = 0.15
GOAL = [1.2, 1.8, 1.2, 1.6]


class Rig:
    """A service on free ports and one helper per operator action."""

    def __init__(self, data: Path):
        from .service import serve

        self.proc, self.c = serve(data)
        self.url = str(self.c.base_url).rstrip("/")

    def close(self) -> None:
        self.c.close()
        self.proc.terminate()
        self.proc.wait(30)

    def session(self, capture: bool = True) -> int:
        c = self.c
        sid = c.post("/api/sessions", json={"driver": "sim", "realtime": True}).json()["id"]
        c.post(
            f"/api/sessions/{sid}/tracker/seed",
            json=c.get(f"/api/sessions/{sid}/tracker/suggest").json(),
        ).raise_for_status()
        if capture:
            c.post(f"/api/sessions/{sid}/capture", json={}).raise_for_status()
        return sid

    def job(self, sid: int, **body) -> int:
        r = self.c.post(f"/api/sessions/{sid}/jobs", json=body)
        r.raise_for_status()
        return r.json()["id"]

    def progress(self, job: int) -> dict:
        j = self.c.get(f"/api/jobs/{job}").json()
        return {"status": j["status"], **j["progress"]}

    def wait(self, job: int, ok: Callable[[dict], bool], timeout: float = 300) -> None:
        deadline = time.monotonic() + timeout
        while not ok(self.progress(job)):
            if time.monotonic() > deadline:
                raise TimeoutError(f"job {job}: {self.progress(job)}")
            time.sleep(0.01)

    def settle(self, sid: int) -> None:
        """Wait until the session has no job, then clear the e-stop."""
        while self.c.get(f"/api/sessions/{sid}").json()["job"] is not None:
            time.sleep(0.05)
        self.c.post(f"/api/sessions/{sid}/estop/clear").raise_for_status()

    def estop(self, sid: int) -> tuple[float, float | None]:
        t0 = time.monotonic()
        body = self.c.post(f"/api/sessions/{sid}/estop").json()
        return time.monotonic() - t0, body["held_after_s"] if body["held"] else None


def _background(fn) -> threading.Thread:
    th = threading.Thread(target=fn, daemon=True)
    th.start()
    return th


def _in_request(rig: Rig, sid: int, path: str, body, delay: float):
    """Start a slow request in the background; e-stop ``delay`` seconds into it."""
    th = _background(lambda: rig.c.post(f"/api/sessions/{sid}/{path}", json=body))
    time.sleep(delay)
    out = rig.estop(sid)
    th.join(30)
    rig.settle(sid)
    return out


def _in_trial(rig: Rig, sid: int, when: Callable[[dict], bool], delay: float = 0.0):
    job = rig.job(sid, kind="random_trial")
    rig.wait(job, lambda p: p["status"] == "running" and when(p))
    time.sleep(delay)
    out = rig.estop(sid)
    rig.settle(sid)
    return out


def _in_learning(rig: Rig, sid: int, when: Callable[[dict], bool]):
    job = rig.job(sid, kind="learn", iterations=1)
    rig.wait(job, when)
    out = rig.estop(sid)
    rig.settle(sid)
    return out


def _with_stuck_requests(rig: Rig, sid: int):
    """40 requests stuck behind a jog on the worker's pipe fill the web thread pool."""
    import httpx

    th = _background(
        lambda: rig.c.post(f"/api/sessions/{sid}/arm/move", json={"pulses": GOAL, "duration": 8})
    )
    time.sleep(0.5)
    with httpx.Client(base_url=rig.url, timeout=60) as other:
        stuck = [
            _background(lambda: other.get(f"/api/sessions/{sid}/tracker/suggest"))
            for _ in range(40)
        ]
        time.sleep(0.5)
        out = rig.estop(sid)
        th.join(30)
        for t in stuck:
            t.join(60)
    rig.settle(sid)
    return out


def _quick_requests(rig: Rig, sid: int):
    import httpx

    stop = threading.Event()

    def hammer():
        with httpx.Client(base_url=rig.url, timeout=60) as other:
            while not stop.is_set():
                other.get(f"/api/sessions/{sid}/tracker/suggest")

    threads = [_background(hammer) for _ in range(4)]
    time.sleep(0.3)
    out = rig.estop(sid)
    stop.set()
    for t in threads:
        t.join(30)
    rig.settle(sid)
    return out


def measure(data: Path, tries: int = 5) -> list[dict]:
    rig = Rig(data)
    try:
        sid = rig.session()
        learned = rig.session()
        job = rig.job(learned, kind="random_trial")
        rig.wait(job, lambda p: p["status"] == "done")
        uncaptured = rig.session(capture=False)
        states: list[tuple[str, Callable]] = [
            ("idle", lambda: (rig.estop(sid), rig.settle(sid))[0]),
            (
                "jog: arm/move over 8 s, 1 s in",
                lambda: _in_request(rig, sid, "arm/move", {"pulses": GOAL, "duration": 8}, 1.0),
            ),
            (
                "capture: ramp to the start pose",
                lambda: _in_request(rig, uncaptured, "capture", {}, 0.6),
            ),
            ("capture: observe wait", lambda: _in_request(rig, uncaptured, "capture", {}, 1.8)),
            (
                "camera survey: between its poses",
                lambda: _in_request(rig, uncaptured, "camera/survey", None, 2.5),
            ),
            (
                "limits/confirm: approach ramp",
                lambda: _in_request(rig, sid, "limits/confirm", None, 0.6),
            ),
            ("trial: ramp to the start pose", lambda: _in_trial(rig, sid, lambda p: True, 0.3)),
            ("trial: observe wait", lambda: _in_trial(rig, sid, lambda p: True, 1.7)),
            (
                "trial: control steps",
                lambda: _in_trial(
                    rig, sid, lambda p: p.get("phase") == "trial" and p.get("step", 0) >= 2
                ),
            ),
            ("GP fit", lambda: _in_learning(rig, learned, lambda p: p.get("phase") == "model")),
            (
                "policy search",
                lambda: _in_learning(
                    rig, learned, lambda p: p.get("optimisation_iteration", 0) >= 1
                ),
            ),
            ("quick requests (4 clients)", lambda: _quick_requests(rig, sid)),
            ("jog with 40 requests stuck on the pipe", lambda: _with_stuck_requests(rig, sid)),
        ]
        rows = []
        for name, fn in states:
            answers, holds = [], []
            for _ in range(tries):
                answer, hold = fn()
                answers.append(answer)
                holds.append(hold)
            rows.append({"state": name, "tries": tries, "answer_s": answers, "hold_s": holds})
            print(f"  {name}: hold {holds}", flush=True)
        return rows
    finally:
        rig.close()


def _row(r: dict) -> str:
    held = [h for h in r["hold_s"] if h is not None]
    ok = len(held) == r["tries"] and max(held) <= GOAL_S
    med = statistics.median
    return (
        f"| {r['state']} | {r['tries']} | {1e3 * med(r['answer_s']):.0f} / "
        f"{1e3 * max(r['answer_s']):.0f} | "
        + (f"{1e3 * med(held):.1f} / {1e3 * max(held):.1f}" if held else "not held")
        + f" | {len(held)}/{r['tries']} | {'yes' if ok else 'NO'} |"
    )


def run(out: Path, tries: int = 5) -> list[dict]:
    with tempfile.TemporaryDirectory(prefix="pilco-bench-safety-") as tmp:
        rows = measure(Path(tmp), tries)
    text = "\n".join(
        [
            "| state | tries | e-stop answered, median / max (ms) | arm held, median / max (ms) "
            "| held | max <= 150 ms |",
            "|---|---|---|---|---|---|",
            *map(_row, rows),
        ]
    )
    meta = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "goal_s": GOAL_S,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "safety.json").write_text(json.dumps({"rows": rows, "meta": meta}, indent=2))
    (out / "safety.md").write_text(text + "\n")
    print(text)
    print(f"written to {out / 'safety.json'} and {out / 'safety.md'}")
    return rows
