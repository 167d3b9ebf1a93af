"""Fig. 5a (learning curve) and Fig. 5b (the cost slice with an observed trajectory)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def plots(out: Path, res: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    f = [p for p in res["fig5a"] if p["mean"] is not None]
    x = np.arange(len(f))
    ax.errorbar(x, [p["mean"] for p in f], yerr=[p["se95"] for p in f], marker="o", capsize=3)
    ax.set_xlabel("learning iteration (0: the random trial)")
    ax.set_ylabel("distance to target at T (cm)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "fig5a.png", dpi=120)
    plt.close(fig)
    _fig5b(out, plt)


def _fig5b(out: Path, plt) -> None:
    """The cost over the slice through the target (x-z plane of the arm frame, setup 2, B4),
    with the tower's penalties, and the last training trajectory of a with-obstacles run."""
    from ..cost_field import cost_at
    from ..robot.config import EpisodeSettings, RigSettings
    from ..robot.kinematics import camera_pose
    from ..robot.tasks import Task

    settings = RigSettings()
    runs = sorted((out / "runs").glob("collision-*-with.json"))
    task = Task(int(runs[-1].name.split("-")[1][1:]) if runs else 4, 2)
    R, c = camera_pose(settings.camera.model_dump())
    edge = settings.block.edge
    target = task.target_position(settings)
    centres = [(o - c) @ R for o in task.obstacles(settings)]

    plan = out / "plan.json"
    stored = json.loads(plan.read_text()).get("settings", {}) if plan.exists() else {}
    shape = EpisodeSettings.from_snapshot(stored.get("episode", {}), strict=False).tower_penalty

    def cost(points):
        return cost_at(points, (target - c) @ R, edge, centres, shape)

    xs = np.linspace(target[0] - 0.12, target[0] + 0.12, 121)
    zs = np.linspace(0.0, target[2] + 0.12, 121)
    X, Z = np.meshgrid(xs, zs)
    pts = np.stack([X.ravel(), np.full(X.size, target[1]), Z.ravel()], 1)
    C = cost((pts - c) @ R).reshape(X.shape)
    fig, ax = plt.subplots(figsize=(4.6, 4))
    m = ax.pcolormesh(X, Z, C, shading="auto", cmap="viridis")
    fig.colorbar(m, ax=ax, label="cost")
    if runs:  # the last training trajectory of that run, in the arm frame
        states = json.loads(runs[-1].read_text())["training"][-1]["states"]
        w = np.array([p for p in states if p[0] is not None], float) @ R.T + c
        ax.plot(w[:, 0], w[:, 2], "w--o", ms=3, lw=1.2, label="observed (last training trial)")
    start = task.start_position(settings)
    ax.plot([start[0]], [start[2]], "ws", label="start")
    ax.plot([target[0]], [target[2]], "r*", ms=12, label="target")
    ax.set_xlabel("x (m, arm frame)")
    ax.set_ylabel("height (m)")
    ax.set_title(f"cost slice through the target, {task.name}")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig5b.png", dpi=120)
    plt.close(fig)
