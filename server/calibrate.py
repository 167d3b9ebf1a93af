"""The simulated arm against the paper's figures (``pilco-lab calibrate``).

RSS 2011 gives no servo data sheet, only what its learning saw: GP-inferred noise std of 0.5 to
2 cm and signal-to-noise ratios of 2 to 6 (Sec. V), noise most pronounced vertically (Sec.
III-A), and converged controllers ending at about the noise level, 0.6 to 1.4 cm at T (Table
III). So the simulator is calibrated by measuring the same things on it:

- the landing error of a move, by sending the arm to a few targets near the task many times
  in shuffled order: its repeatable part (the mean error per target against the same arm
  without any servo error, play or sway) and its random part (the spread over visits);
- a short learning sweep (B2, setup 1; ``server.sweep``): the noise std and the
  signal-to-noise ratio of the last model, and the final policy's test distances.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .experiments.executor import Backend
from .pilco_rig import NOISE_FLOOR
from .robot.config import RigSettings
from .robot.tasks import Task

#: (quantity, the paper's range, its source): what the table compares.
PAPER = {
    "noise_cm": ((0.5, 2.0), "Sec. V: inferred system noise std"),
    "snr": ((2.0, 6.0), "Sec. V: signal-to-noise ratio"),
    "final_cm": ((0.6, 1.4), "Table III: distance at T, about the noise level"),
}


def landing_errors(
    settings: RigSettings, targets: int = 8, visits: int = 10, seed: int = 0
) -> dict[str, Any]:
    """Send the held block to ``targets`` poses around B2's own setup-1 start, each
    ``visits`` times in shuffled order, 0.5 s per move (the control period), and compare where
    it lands with where the same arm without servo errors, play or sway lands."""
    rng = np.random.default_rng(seed)
    start = Task(2, 1).start_pulses(settings.model_copy(update={"shared_start": ()}))  # B2's own
    poses = start + rng.normal(0.0, 0.08, (targets, 4))
    ideal_servo = settings.servo.model_copy(
        update={"jerk": 0.0, "repeatable": 0.0, "sway": 0.0, "backlash": 0.0}
    )
    ideal = _landings(
        settings.model_copy(update={"servo": ideal_servo}), poses, [list(range(targets))], seed
    )
    order = [list(rng.permutation(targets)) for _ in range(visits)]
    seen = _landings(settings, poses, order, seed)
    err = {k: np.array(v) - ideal[k][0] for k, v in seen.items()}  # (visits, 3) per target
    bias = np.array([e.mean(0) for e in err.values()])
    spread = np.array([e.std(0, ddof=1) for e in err.values()])
    every = np.concatenate(list(err.values()))
    return {
        "targets": targets,
        "visits": visits,
        "repeatable_cm": 100 * float(np.sqrt(np.mean(np.sum(bias**2, 1)))),
        "random_cm": 100 * float(np.sqrt(np.mean(np.sum(spread**2, 1)))),
        "total_cm": 100 * float(np.sqrt(np.mean(np.sum(every**2, 1)))),
        "vertical_over_horizontal": float(np.std(every[:, 2]) / np.std(every[:, :2], 0).mean()),
    }


def _landings(
    settings: RigSettings, poses: np.ndarray, order: list[list[int]], seed: int
) -> dict[int, list[np.ndarray]]:
    from tqdm import tqdm

    from .robot.sim import SimRobot

    out: dict[int, list[np.ndarray]] = {i: [] for i in range(len(poses))}
    moves = [i for visit in order for i in visit]
    with SimRobot(settings, seed=seed) as robot:
        robot.arm.move_to(poses[0], 1.5)
        for i in tqdm(moves, desc="landings", unit="move", file=sys.stderr):
            robot.arm.send(poses[i], 0.35)  # the driver clamps to the limits
            robot.clock.sleep_until(robot.clock.now() + 0.5)
            out[i].append(robot.world.block_centre())
    return out


def learning_figures(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """From a sweep's runs: the last model's noise std (cm, per axis) and signal-to-noise
    ratio, and the per-seed median test distance of the final policy."""
    last = [next(t for t in reversed(r["trials"]) if t.get("model_noise_cm")) for r in runs]
    noise = np.array([t["model_noise_cm"] for t in last])
    snr = np.array([t["model_snr"] for t in last])
    finals = [float(np.median(r["test_distance_cm"])) for r in runs]
    return {
        "seeds": [r["seed"] for r in runs],
        "noise_cm": noise.tolist(),
        "snr": snr.tolist(),
        "final_cm": finals,
    }


def _within(values: list[float], lo: float, hi: float) -> str:
    v = np.asarray(values, float).ravel()
    parts = [
        (np.mean(v < lo), "below"),
        (np.mean((v >= lo) & (v <= hi)), "inside"),
        (np.mean(v > hi), "above"),
    ]
    return ", ".join(f"{100 * share:.0f}% {where}" for share, where in parts if share)


def table(landing: dict[str, Any], learning: dict[str, Any], changes: dict[str, Any]) -> str:
    rows = [
        "| quantity | paper | simulator: median (range) | of the values |",
        "|---|---|---|---|",
    ]
    for key, ((lo, hi), source) in PAPER.items():
        v = np.asarray(learning[key], float).ravel()
        floor = (
            " (all at the learner's noise floor)"
            if key == "noise_cm" and np.allclose(v, 100 * NOISE_FLOOR)
            else ""
        )
        rows.append(
            f"| {source} | {lo:g}-{hi:g} | {np.median(v):.2f} ({v.min():.2f}-{v.max():.2f})"
            f"{floor} | {_within(v.tolist(), lo, hi)} |"
        )
    rows += [
        f"| landing error, repeatable part (RMS, cm) | - | {landing['repeatable_cm']:.2f} | - |",
        f"| landing error, random part (RMS, cm) | - | {landing['random_cm']:.2f} | - |",
        f"| landing error in all (RMS, cm) | - | {landing['total_cm']:.2f} | - |",
        "| vertical / horizontal landing spread | > 1 (Sec. III-A) | "
        f"{landing['vertical_over_horizontal']:.2f} | - |",
    ]
    setting = ", ".join(f"`{k}={v}`" for k, v in changes.items()) or "the defaults"
    head = (
        f"Simulator settings: {setting}. Learning: B2, setup 1, seeds "
        f"{', '.join(map(str, learning['seeds']))}; the noise and the signal-to-noise ratio of "
        "the last model, per axis; the final policy's median test distance per seed. Landing: "
        f"{landing['targets']} targets, {landing['visits']} visits each."
    )
    return head + "\n\n" + "\n".join(rows) + "\n"


def main(
    out: Path,
    changes: list[str],
    seeds: list[int],
    iterations: int,
    test_runs: int,
    backend: Backend,
) -> Path:
    """Measure and write ``out/calibration.md`` and ``out/calibration.json``."""
    from .sweep import main as run_sweep
    from .sweep import make_plan
    from .sweep.grid import apply

    plan = make_plan([2], [1], seeds, iterations, test_runs, changes)
    if any(len(values) > 1 for _, values in plan.grid):
        raise ValueError("calibrate measures one setting: give each --set one value")
    fixed = {p: vals[0] for p, vals in plan.grid}
    rig, _, _ = apply(fixed)
    landing = landing_errors(rig)
    run_sweep(plan, out / "sweep", backend)
    runs = json.loads((out / "sweep" / "results.json").read_text())
    learning = learning_figures(runs)
    out.mkdir(parents=True, exist_ok=True)
    (out / "calibration.json").write_text(
        json.dumps({"changes": fixed, "landing": landing, "learning": learning}, indent=1)
    )
    text = "# Calibration of the simulated arm\n\n" + table(landing, learning, fixed)
    (out / "calibration.md").write_text(text)
    return out / "calibration.md"
