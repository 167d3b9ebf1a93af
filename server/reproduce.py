"""``pilco-lab reproduce``: the paper's experiments on the simulated arm (Tables I-III, Fig. 5).

Runs (each one process, stored as JSON the moment it finishes, so an interrupted reproduction
resumes; spread over the machine's cores):

- independent (block, seed), setup 1: the seed's shared random trial, then ``iterations``
  learning iterations; after each, ``test_runs`` test runs of the current policy;
- sequential (seed): B2 as above, then each next block starts from the previous block's data,
  model and policy (``Learner.transfer``) with ``sequential_trials`` more trials; test runs of
  each block's final policy;
- collision (block, seed, with/without obstacles), setup 2: the shared random trial, then
  ``collision_trials`` training trials, planning with or without the tower's Gaussian penalties;
  test runs of the final policy.

The shared random trial of a seed is the random trial at B2's start pose of the setup, the same
data for every block. Interaction time counts 5 s per trial, as the paper does.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

EXPERIMENTS = ("independent", "sequential", "collision")


@dataclass(frozen=True)
class Plan:
    blocks: tuple[int, ...] = (2, 3, 4, 5, 6)
    seeds: tuple[int, ...] = (0, 1, 2, 3)
    iterations: int = 9
    test_runs: int = 10
    sequential_trials: int = 2
    collision_trials: int = 10
    experiments: tuple[str, ...] = EXPERIMENTS

    def runs(self) -> list[tuple]:
        out = []
        if "independent" in self.experiments:
            out += [("independent", b, s) for s in self.seeds for b in self.blocks]
        if "sequential" in self.experiments:
            out += [("sequential", s) for s in self.seeds]
        if "collision" in self.experiments:
            out += [("collision", b, s, w) for s in self.seeds for b in self.blocks
                    for w in (True, False)]
        return out


def run_name(spec: tuple) -> str:
    if spec[0] == "collision":
        return f"collision-B{spec[1]}-seed{spec[2]}-{'with' if spec[3] else 'without'}"
    if spec[0] == "sequential":
        return f"sequential-seed{spec[1]}"
    return f"independent-B{spec[1]}-seed{spec[2]}"


# -- one run ---------------------------------------------------------------------------------
def _outcome(record, true_target) -> dict:
    return {"distance_cm": 100 * float(np.linalg.norm(record.true_states[-1] - true_target)),
            "collisions": int(record.collisions), "deposit": bool(record.deposit),
            "lost_steps": len(record.lost)}


def _shared_random(seed: int, setup: int):
    from .headless import start_run
    from .robot.episode import run_trial
    from .robot.tasks import Task

    run = start_run(Task(2, setup), seed)
    r = run.robot
    rec = run_trial(r.arm, r.camera, r.clock, run.tracker, run.task.start_pulses(r.settings),
                    run.episode, None, rng=run.rng, truth=r)
    r.__exit__(None, None, None)
    return rec


class _Session:
    """A learner on one task's simulated world (tracker seeded, start and target captured)."""

    def __init__(self, block: int, setup: int, seed: int, obstacles: bool | None = None,
                 learner=None):
        from .headless import start_run
        from .robot.tasks import Task

        self.run = start_run(Task(block, setup), seed, obstacles=obstacles)
        if learner is not None:  # transfer: this task's cost and p(x0), the old data and model
            new = self.run.learner
            self.run.learner = learner.transfer(cost=new.cost, m0=new.m0, S0=new.S0)
            self.run.learner.policy = learner.policy

    def trial(self, policy, kind: str):
        from .robot.episode import run_trial

        r, run = self.run.robot, self.run
        return run_trial(r.arm, r.camera, r.clock, run.tracker,
                         run.task.start_pulses(r.settings), run.episode, policy, kind=kind,
                         rng=run.rng, truth=r)

    def learn(self) -> dict:
        """One learning iteration: fit, improve, one training trial (added to the data)."""
        learner = self.run.learner
        t0 = time.perf_counter()
        learner.fit_model()
        learner.improve_policy()
        seconds = time.perf_counter() - t0
        predicted = float(np.sum(learner.predict()[2]))
        rec = self.trial(learner.policy, "policy")
        learner.add_trial(rec.states, rec.controls)
        from .db import arr

        return {**_outcome(rec, self.run.true_target), "learn_seconds": seconds,
                "predicted_cost": predicted, "n": int(len(learner.model.X)),
                "states": arr(rec.states)}

    def tests(self, n: int) -> list[dict]:
        return [_outcome(self.trial(self.run.learner.policy, "test"), self.run.true_target)
                for _ in range(n)]

    def close(self) -> None:
        self.run.robot.__exit__(None, None, None)


def run_one(spec: tuple, plan: Plan) -> dict:
    t0 = time.perf_counter()
    kind = spec[0]
    if kind == "independent":
        _, block, seed = spec
        shared = _shared_random(seed, 1)
        s = _Session(block, 1, seed)
        s.run.learner.add_trial(shared.states, shared.controls)
        iterations = []
        for _ in range(plan.iterations):
            it = s.learn()
            it["tests"] = s.tests(plan.test_runs)
            iterations.append(it)
        s.close()
        out = {"block": block, "seed": seed, "random": _outcome(shared, s.run.true_target),
               "iterations": iterations, "trials": 1 + plan.iterations}
    elif kind == "sequential":
        _, seed = spec
        shared = _shared_random(seed, 1)
        blocks, learner, trials = [], None, 1
        for block in plan.blocks:
            s = _Session(block, 1, seed, learner=learner)
            if learner is None:
                s.run.learner.add_trial(shared.states, shared.controls)
            n = plan.iterations if learner is None else plan.sequential_trials
            its = [s.learn() for _ in range(n)]
            trials += n
            blocks.append({"block": block, "iterations": its, "tests": s.tests(plan.test_runs),
                           "trials_so_far": trials})
            learner = s.run.learner
            s.close()
        out = {"seed": seed, "blocks": blocks, "trials": trials}
    else:
        _, block, seed, with_obstacles = spec
        shared = _shared_random(seed, 2)
        s = _Session(block, 2, seed, obstacles=with_obstacles)
        s.run.learner.add_trial(shared.states, shared.controls)
        training = [s.learn() for _ in range(plan.collision_trials)]
        out = {"block": block, "seed": seed, "obstacles": with_obstacles,
               "training": training, "tests": s.tests(plan.test_runs),
               "trials": 1 + plan.collision_trials}
        s.close()
    return {"kind": kind, "name": run_name(spec), **out,
            "wall_seconds": time.perf_counter() - t0}


def _worker(args):
    spec, plan_dict, runs_dir = args
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    from learner import enable_compilation_cache

    enable_compilation_cache(os.environ.get("PILCO_JAX_CACHE", "data/jax-cache"))
    plan = Plan(**{k: tuple(v) if isinstance(v, list) else v for k, v in plan_dict.items()})
    result = run_one(tuple(spec), plan)
    path = Path(runs_dir) / f"{run_name(tuple(spec))}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result))
    os.replace(tmp, path)  # a run is stored whole or not at all
    return result["name"], result["wall_seconds"]


def execute(plan: Plan, out: Path, processes: int | None = None, progress=None) -> list[str]:
    """Run what is not stored yet, in parallel; returns the names of the runs done now."""
    import multiprocessing as mp

    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_text(json.dumps(asdict(plan)))
    todo = [s for s in plan.runs() if not (runs_dir / f"{run_name(s)}.json").exists()]
    done_before = len(plan.runs()) - len(todo)
    finished = []
    if progress:
        progress(done_before, len(plan.runs()), None)
    if todo:
        ctx = mp.get_context("spawn")
        with ctx.Pool(processes or os.cpu_count() or 1, maxtasksperchild=1) as pool:
            for name, seconds in pool.imap_unordered(
                    _worker, [(list(s), asdict(plan), str(runs_dir)) for s in todo]):
                finished.append(name)
                if progress:
                    progress(done_before + len(finished), len(plan.runs()), (name, seconds))
    return finished


# -- aggregation and the report ----------------------------------------------------------------
PAPER = {  # ../shared/paper-rss2011.md, Tables I-III
    "table1": {"independent": {"B2-B6": {"trials": 46, "seconds": 230}},
               "sequential": {"B2-B6": {"trials": 18, "seconds": 90}}, "speedup": 2.56},
    "table2": {"independent": {"B2": 0.925, "B3": 0.80, "B4": 0.425, "B5": 0.96, "B6": 1.0},
               "sequential": {"B2": 0.925, "B3": 0.875, "B4": 0.825, "B5": 0.95, "B6": 0.95}},
    "table3": {
        "without": {"collisions": [0.30, 0.275, 0.325, 0.45, 0.525],
                    "deposit": [0.50, 0.43, 0.37, 0.47, 0.33],
                    "distance_cm": [1.39, 0.73, 0.65, 0.71, 0.59]},
        "with": {"collisions": [0.0, 0.05, 0.025, 0.075, 0.025],
                 "deposit": [0.90, 0.97, 0.90, 0.70, 0.97],
                 "distance_cm": [0.89, 0.65, 0.67, 0.80, 1.34]}},
}


def _mean_se(x) -> dict:
    x = np.asarray(x, float)
    if not len(x):
        return {"mean": None, "se95": None, "n": 0}
    se = float(1.96 * x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0
    return {"mean": float(x.mean()), "se95": se, "n": int(len(x))}


def aggregate(out: Path) -> dict:
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    plan = json.loads((out / "plan.json").read_text())
    ind = [r for r in runs if r["kind"] == "independent"]
    seq = [r for r in runs if r["kind"] == "sequential"]
    col = [r for r in runs if r["kind"] == "collision"]
    blocks = [f"B{b}" for b in plan["blocks"]]
    group = f"{blocks[0]}-{blocks[-1]}" if len(blocks) > 1 else blocks[0]
    planned = [run_name(x) for x in Plan(**{k: tuple(v) if isinstance(v, list) else v
                                              for k, v in plan.items()}).runs()]
    res: dict = {"plan": plan, "runs": [r["name"] for r in runs], "group": group,
                 "missing": [n for n in planned if n not in {r["name"] for r in runs}]}
    # Table I: interaction (trials, seconds at 5 s a trial) to learn the whole group
    ind_trials = 1 + plan["iterations"] * len(blocks)
    seq_trials = 1 + plan["iterations"] + plan["sequential_trials"] * (len(blocks) - 1)
    res["table1"] = {"independent": {group: {"trials": ind_trials, "seconds": 5 * ind_trials}},
                     "sequential": {group: {"trials": seq_trials, "seconds": 5 * seq_trials}},
                     "speedup": ind_trials / seq_trials,
                     "runs": {"independent": len(ind), "sequential": len(seq)}}
    # Table II: deposit success of the final controllers in the test runs
    res["table2"] = {"independent": {}, "sequential": {}}
    for b in plan["blocks"]:
        tests = [t for r in ind if r["block"] == b for t in r["iterations"][-1]["tests"]]
        res["table2"]["independent"][f"B{b}"] = (float(np.mean([t["deposit"] for t in tests]))
                                                 if tests else None)
        tests = [t for r in seq for blk in r["blocks"] if blk["block"] == b for t in blk["tests"]]
        res["table2"]["sequential"][f"B{b}"] = (float(np.mean([t["deposit"] for t in tests]))
                                                if tests else None)
    # Table III: collision avoidance
    res["table3"] = {}
    for key, flag in (("without", False), ("with", True)):
        res["table3"][key] = {}
        for b in plan["blocks"]:
            rs = [r for r in col if r["block"] == b and r["obstacles"] == flag]
            train = [t for r in rs for t in r["training"]]
            tests = [t for r in rs for t in r["tests"]]
            d = [t["distance_cm"] for t in tests]
            res["table3"][key][f"B{b}"] = {
                "collisions": float(np.mean([t["collisions"] > 0 for t in train])) if train
                else None,
                "deposit": float(np.mean([t["deposit"] for t in tests])) if tests else None,
                "distance_cm": {"mean": float(np.mean(d)) if d else None,
                                "std": float(np.std(d)) if d else None}, "runs": len(rs)}
    # Fig. 5a: distance at T per iteration (the random trial, then the test runs)
    fig = [_mean_se([r["random"]["distance_cm"] for r in ind])]
    for i in range(plan["iterations"]):
        fig.append(_mean_se([t["distance_cm"] for r in ind if len(r["iterations"]) > i
                             for t in r["iterations"][i]["tests"]]))
    res["fig5a"] = fig
    learn = [it["learn_seconds"] for r in ind for it in r["iterations"]]
    learn += [it["learn_seconds"] for r in col for it in r["training"]]
    res["learn_seconds_per_iteration"] = _mean_se(learn) | {
        "max": float(np.max(learn)) if learn else None}
    res["paper"] = PAPER
    return res


def _fmt(v, pct=False) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.0f}%" if pct else f"{v:.2f}"


def write_report(out: Path) -> Path:
    res = aggregate(out)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    _plots(out, res)
    g, P = res["group"], PAPER
    t1 = res["table1"]
    lines = [
        "# pilco-lab reproduction of Deisenroth, Rasmussen & Fox (RSS 2011), in simulation", "",
        f"Plan: blocks {res['plan']['blocks']}, seeds {res['plan']['seeds']}, "
        f"{res['plan']['iterations']} learning iterations, {res['plan']['test_runs']} test runs;"
        f" {len(res['runs'])} runs stored"
        + (f", {len(res['missing'])} planned runs missing" if res["missing"] else "")
        + ". Rebuilt from the stored runs by `pilco-lab reproduce report`.", "",
        "## Table I: interaction to learn the tower", "",
        "| controllers | trials (ours) | seconds (ours) | trials (paper) | seconds (paper) |",
        "|---|---|---|---|---|",
        f"| independent, {g} | {t1['independent'][g]['trials']} | "
        f"{t1['independent'][g]['seconds']} | 46 | 230 |",
        f"| sequential, {g} | {t1['sequential'][g]['trials']} | "
        f"{t1['sequential'][g]['seconds']} | 18 | 90 |",
        f"| speed-up | {t1['speedup']:.2f} | | 2.56 | |", "",
        "## Table II: deposit success of the final controllers (test runs)", "",
        "| block | independent (ours) | sequential (ours) | independent (paper) | "
        "sequential (paper) |", "|---|---|---|---|---|"]
    for b in res["table2"]["independent"]:
        lines.append(f"| {b} | {_fmt(res['table2']['independent'][b], True)} | "
                     f"{_fmt(res['table2']['sequential'][b], True)} | "
                     f"{_fmt(P['table2']['independent'].get(b), True)} | "
                     f"{_fmt(P['table2']['sequential'].get(b), True)} |")
    lines += ["", "## Table III: collision avoidance (setup 2)", "",
              "| block | planning | collisions (ours) | deposit (ours) | distance at T, cm (ours) |"
              " collisions (paper) | deposit (paper) | distance (paper) |",
              "|---|---|---|---|---|---|---|---|"]
    for key in ("without", "with"):
        for b, v in res["table3"][key].items():
            d = v["distance_cm"]
            pd = P["table3"][key]
            j = int(b[1:]) - 2
            lines.append(
                f"| {b} | {key} obstacles | {_fmt(v['collisions'], True)} | "
                f"{_fmt(v['deposit'], True)} | "
                f"{_fmt(d['mean'])} +- {_fmt(d['std'])} | {_fmt(pd['collisions'][j], True)} | "
                f"{_fmt(pd['deposit'][j], True)} | {pd['distance_cm'][j]:.2f} |")
    lines += ["", "## Fig. 5a: learning curve", "", "![learning curve](fig5a.png)", "",
              "| iteration | distance at T, cm (mean) | 95% s.e. | n |", "|---|---|---|---|"]
    for i, f in enumerate(res["fig5a"]):
        lines.append(f"| {i} | {_fmt(f['mean'])} | {_fmt(f['se95'])} | {f['n']} |")
    lines += ["", "## Findings against the paper's claims", "", *_findings(res)]
    ls = res["learn_seconds_per_iteration"]
    lines += ["", "## Fig. 5b: cost slice and an observed trajectory", "", "![cost](fig5b.png)",
              "", "## Computation", "",
              f"Model fit + policy search per learning iteration: {_fmt(ls['mean'])} s mean, "
              f"{_fmt(ls['max'])} s max over {ls['n']} iterations (the paper: 1-3 minutes).", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _findings(res: dict) -> list[str]:
    """Each claim of the paper with our number and whether the simulation agrees."""
    out = []
    last = res["fig5a"][-1]["mean"] if res["fig5a"] else None
    if last is not None:
        ok = last <= 1.5
        out.append(f"- Distance at T after {len(res['fig5a'])} trials: {last:.2f} cm (paper: about "
                   f"1 cm, at noise level): {'agrees' if ok else 'does not agree'}.")
    t2 = res["table2"]
    ind = [v for v in t2["independent"].values() if v is not None]
    seq = [v for v in t2["sequential"].values() if v is not None]
    if ind and seq:
        out.append(f"- Sequential transfer: {res['table1']['sequential'][res['group']]['trials']}"
                   f" vs {res['table1']['independent'][res['group']]['trials']} trials (speed-up "
                   f"{res['table1']['speedup']:.2f}, by the protocol, as in the paper), mean "
                   f"deposit success {100 * np.mean(seq):.0f}% sequential vs "
                   f"{100 * np.mean(ind):.0f}% independent: "
                   f"{'at least the same' if np.mean(seq) >= np.mean(ind) else 'lower'}"
                   " (paper: at least the same).")
    t3 = res["table3"]
    cw = [v["collisions"] for v in t3["with"].values() if v["collisions"] is not None]
    co = [v["collisions"] for v in t3["without"].values() if v["collisions"] is not None]
    dw = [v["deposit"] for v in t3["with"].values() if v["deposit"] is not None]
    do = [v["deposit"] for v in t3["without"].values() if v["deposit"] is not None]
    if cw and co:
        both = np.mean(cw) < np.mean(co) and np.mean(dw) > np.mean(do)
        out.append(f"- Collision avoidance: training collisions {100 * np.mean(co):.0f}% "
                   f"without vs {100 * np.mean(cw):.0f}% with obstacle penalties (paper: 27-52% "
                   f"vs 0-7.5%); deposit success {100 * np.mean(do):.0f}% vs "
                   f"{100 * np.mean(dw):.0f}% (paper: 33-50% vs 70-97%). The direction agrees"
                   f"{'' if both else ' only in part'}; the size does not.")
    ls = res["learn_seconds_per_iteration"]
    if ls["mean"] is not None:
        out.append(f"- Computation: {ls['mean']:.1f} s per learning iteration (model fit and "
                   "policy search) against the paper's 1-3 minutes.")
    out += ["", "Where the simulation disagrees, the likely reasons (not yet separated by "
            "experiment):",
            "- the simulated arm's noise (about 1 cm per move, more vertically) and its soft, "
            "sagging servos make the last centimetre harder than the paper's arm; the learner's "
            "5 mm noise floor keeps the model from being over-confident but not exact;",
            "- a collision here is any touch of an arm link, or of the held block anywhere but "
            "the top face, with the tower: sliding the block onto the top block's edge on the "
            "final approach counts, which the paper's operators may not have counted;",
            "- a deposit needs the released block to rest within half an edge of the tower's "
            "axis, within 1 cm of the right height; at 3-4 cm from the target at T most "
            "releases miss;",
            "- the policy is the paper's linear one on the camera-frame state, and some policy "
            "searches end early (L-BFGS-B's own stopping rule), visible as iterations of 1-2 s."]
    return out


def _plots(out: Path, res: dict) -> None:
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
    from learner import Cost, block_widths

    from .robot.config import SimSettings
    from .robot.tasks import Task
    from .view3d import camera_pose

    settings = SimSettings()
    runs = sorted((out / "runs").glob("collision-*-with.json"))
    task = Task(int(runs[-1].name.split("-")[1][1:]) if runs else 4, 2)
    R, c = camera_pose(settings.camera.model_dump())
    edge = settings.block.edge
    target = task.target_position(settings)
    obstacles = [((o - c) @ R, (0.75 * edge) ** 2 * np.eye(3), 1.0)
                 for o in task.obstacles(settings)]
    cost = Cost((target - c) @ R, block_widths(edge), obstacles)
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


@dataclass
class _Bar:
    start: float = field(default_factory=time.monotonic)

    def __call__(self, done: int, total: int, last) -> None:
        import sys

        width = 30
        filled = round(width * done / max(total, 1))
        tail = f"  {last[0]} ({last[1]:.0f} s)" if last else ""
        print(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} runs  "
              f"[{time.monotonic() - self.start:6.0f} s]{tail}" + " " * 10, end="",
              file=sys.stderr, flush=True)
        if done == total:
            print(file=sys.stderr)


def main(what: str, out: Path, plan: Plan, processes: int | None) -> Path:
    if what != "report":
        experiments = EXPERIMENTS if what == "all" else (what,)
        plan = Plan(**{**asdict(plan), "experiments": experiments})
        execute(plan, out, processes, progress=_Bar())
    return write_report(out)
