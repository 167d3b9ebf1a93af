"""``pilco-lab bench robot``: render time per RGB-D frame (noise-free render, and with the
sensor model), tracker time per 640 x 480 frame (goal <= 3 ms; and where the block moved
beyond the search window, so the whole image is searched), and the wall time of one
simulated trial without learning (goal <= 0.5 s). Median and 90th percentile of repeats; pin
to one core (``--cpu 0``) for numbers that mean something on a VM.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np


def _stats(samples) -> dict:
    a = 1e3 * np.asarray(samples)
    return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)), "n": len(a)}


def measure(seed: int = 0) -> dict:
    from server.headless import start_run
    from server.pilco_rig import trial as random_trial
    from server.robot.tasks import Task

    run = start_run(Task(2, 1), seed)
    robot, cam = run.robot, run.robot.camera
    render, frame_t, track_t, whole_t = [], [], [], []
    for _ in range(30):
        t = time.perf_counter()
        cam.render_state()
        render.append(time.perf_counter() - t)
    for _ in range(30):
        robot.clock.sleep_until(robot.clock.now() + 0.034)
        t = time.perf_counter()
        frame = cam.latest()
        frame_t.append(time.perf_counter() - t)
        t = time.perf_counter()
        run.tracker.track(frame)
        track_t.append(time.perf_counter() - t)
        t = time.perf_counter()  # the window misses the block: the whole image is searched
        run.tracker.track(frame, near=(0.0, 0.0))
        whole_t.append(time.perf_counter() - t)
    trial = []
    for _ in range(5):
        t = time.perf_counter()
        random_trial(robot, run.tracker, run.task, run.episode, None, rng=run.rng)
        trial.append(time.perf_counter() - t)
    robot.__exit__(None, None, None)
    return {
        "render_rgbd": _stats(render),
        "camera_frame": _stats(frame_t),
        "tracker": _stats(track_t),
        "tracker_whole": _stats(whole_t),
        "trial": _stats(trial),
        "sim_seconds_per_trial": run.episode.ramp
        + run.episode.observe
        + run.episode.horizon / run.episode.rate
        + run.episode.settle,
    }


ROWS = [
    ("render_rgbd", "render RGB + depth, 640 x 480", None),
    ("camera_frame", "camera frame (render + sensor noise)", None),
    ("tracker", "tracker, one 640 x 480 frame", 3.0),
    ("tracker_whole", "... the block beyond the search window: the whole image", None),
    ("trial", "one simulated trial, no learning", 500.0),
]


def table(result: dict) -> str:
    lines = ["| what | median (ms) | p90 (ms) | goal (ms) |", "|---|---|---|---|"]
    for key, name, goal in ROWS:
        r = result[key]
        lines.append(
            f"| {name} | {r['median_ms']:.3g} | {r['p90_ms']:.3g} | "
            f"{'-' if goal is None else f'<= {goal:g}'} |"
        )
    return "\n".join(lines)


def run(out: Path, cpu: int | None = None) -> dict:
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    result = measure()
    result["meta"] = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
        "cpus": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    }
    text = table(result)
    out.mkdir(parents=True, exist_ok=True)
    (out / "robot.json").write_text(json.dumps(result, indent=2))
    (out / "robot.md").write_text(text + "\n")
    print(text)
    print(f"\n(one trial simulates {result['sim_seconds_per_trial']:.1f} s)")
    print(f"written to {out / 'robot.json'} and {out / 'robot.md'}")
    return result
