"""The report from the stored runs: Tables I-III beside the paper's, the findings, the figures."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..experiments.executor import Backend, Outcome
from .figures import plots
from .plan import EXPERIMENTS, Plan, run_name
from .runs import execute_plan

PAPER = {  # the paper's Tables I-III (RSS 2011)
    "table1": {
        "independent": {"B2-B6": {"trials": 46, "seconds": 230}},
        "sequential": {"B2-B6": {"trials": 18, "seconds": 90}},
        "speedup": 2.56,
    },
    "table2": {
        "independent": {"B2": 0.925, "B3": 0.80, "B4": 0.425, "B5": 0.96, "B6": 1.0},
        "sequential": {"B2": 0.925, "B3": 0.875, "B4": 0.825, "B5": 0.95, "B6": 0.95},
    },
    "table3": {
        "without": {
            "collisions": [0.30, 0.275, 0.325, 0.45, 0.525],
            "deposit": [0.50, 0.43, 0.37, 0.47, 0.33],
            "distance_cm": [1.39, 0.73, 0.65, 0.71, 0.59],
        },
        "with": {
            "collisions": [0.0, 0.05, 0.025, 0.075, 0.025],
            "deposit": [0.90, 0.97, 0.90, 0.70, 0.97],
            "distance_cm": [0.89, 0.65, 0.67, 0.80, 1.34],
        },
    },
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
    planned = [
        run_name(x)
        for x in Plan(**{k: tuple(v) if isinstance(v, list) else v for k, v in plan.items()}).runs()
    ]
    res: dict = {
        "plan": plan,
        "runs": [r["name"] for r in runs],
        "group": group,
        "missing": [n for n in planned if n not in {r["name"] for r in runs}],
    }
    # Table I: interaction (trials, seconds at 5 s a trial) to learn the whole group
    ind_trials = 1 + plan["iterations"] * len(blocks)
    seq_trials = 1 + plan["iterations"] + plan["sequential_trials"] * (len(blocks) - 1)
    res["table1"] = {
        "independent": {group: {"trials": ind_trials, "seconds": 5 * ind_trials}},
        "sequential": {group: {"trials": seq_trials, "seconds": 5 * seq_trials}},
        "speedup": ind_trials / seq_trials,
        "runs": {"independent": len(ind), "sequential": len(seq)},
    }
    # Table II: deposit success of the final controllers in the test runs
    res["table2"] = {"independent": {}, "sequential": {}}
    for b in plan["blocks"]:
        tests = [t for r in ind if r["block"] == b for t in r["iterations"][-1]["tests"]]
        res["table2"]["independent"][f"B{b}"] = (
            float(np.mean([t["deposit"] for t in tests])) if tests else None
        )
        tests = [t for r in seq for blk in r["blocks"] if blk["block"] == b for t in blk["tests"]]
        res["table2"]["sequential"][f"B{b}"] = (
            float(np.mean([t["deposit"] for t in tests])) if tests else None
        )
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
                "collisions": float(np.mean([t["collisions"] > 0 for t in train]))
                if train
                else None,
                "deposit": float(np.mean([t["deposit"] for t in tests])) if tests else None,
                "distance_cm": {
                    "mean": float(np.mean(d)) if d else None,
                    "std": float(np.std(d)) if d else None,
                },
                "runs": len(rs),
            }
    # Fig. 5a: distance at T per iteration (the random trial, then the test runs)
    fig = [_mean_se([r["random"]["distance_cm"] for r in ind])]
    for i in range(plan["iterations"]):
        fig.append(
            _mean_se(
                [
                    t["distance_cm"]
                    for r in ind
                    if len(r["iterations"]) > i
                    for t in r["iterations"][i]["tests"]
                ]
            )
        )
    res["fig5a"] = fig
    learn = [it["learn_seconds"] for r in ind for it in r["iterations"]]
    learn += [it["learn_seconds"] for r in col for it in r["training"]]
    res["learn_seconds_per_iteration"] = _mean_se(learn) | {
        "max": float(np.max(learn)) if learn else None
    }
    res["paper"] = PAPER
    return res


def _fmt(v, pct=False) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.0f}%" if pct else f"{v:.2f}"


def write_report(out: Path) -> Path:
    res = aggregate(out)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    plots(out, res)
    g, P = res["group"], PAPER
    t1 = res["table1"]
    lines = [
        "# pilco-lab reproduction of Deisenroth, Rasmussen & Fox (RSS 2011), in simulation",
        "",
        f"Plan: blocks {res['plan']['blocks']}, seeds {res['plan']['seeds']}, "
        f"{res['plan']['iterations']} learning iterations, {res['plan']['test_runs']} test runs;"
        f" {len(res['runs'])} runs stored"
        + (f", {len(res['missing'])} planned runs missing" if res["missing"] else "")
        + ". Rebuilt from the stored runs by `pilco-lab reproduce report`.",
        "",
        "## Table I: interaction to learn the tower",
        "",
        "| controllers | trials (ours) | seconds (ours) | trials (paper) | seconds (paper) |",
        "|---|---|---|---|---|",
        f"| independent, {g} | {t1['independent'][g]['trials']} | "
        f"{t1['independent'][g]['seconds']} | 46 | 230 |",
        f"| sequential, {g} | {t1['sequential'][g]['trials']} | "
        f"{t1['sequential'][g]['seconds']} | 18 | 90 |",
        f"| speed-up | {t1['speedup']:.2f} | | 2.56 | |",
        "",
        "## Table II: deposit success of the final controllers (test runs)",
        "",
        "| block | independent (ours) | sequential (ours) | independent (paper) | "
        "sequential (paper) |",
        "|---|---|---|---|---|",
    ]
    for b in res["table2"]["independent"]:
        lines.append(
            f"| {b} | {_fmt(res['table2']['independent'][b], True)} | "
            f"{_fmt(res['table2']['sequential'][b], True)} | "
            f"{_fmt(P['table2']['independent'].get(b), True)} | "
            f"{_fmt(P['table2']['sequential'].get(b), True)} |"
        )
    lines += [
        "",
        "## Table III: collision avoidance (setup 2)",
        "",
        "| block | planning | collisions (ours) | deposit (ours) | distance at T, cm (ours) |"
        " collisions (paper) | deposit (paper) | distance (paper) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key in ("without", "with"):
        for b, v in res["table3"][key].items():
            d = v["distance_cm"]
            pd = P["table3"][key]
            j = int(b[1:]) - 2
            lines.append(
                f"| {b} | {key} obstacles | {_fmt(v['collisions'], True)} | "
                f"{_fmt(v['deposit'], True)} | "
                f"{_fmt(d['mean'])} +- {_fmt(d['std'])} | {_fmt(pd['collisions'][j], True)} | "
                f"{_fmt(pd['deposit'][j], True)} | {pd['distance_cm'][j]:.2f} |"
            )
    lines += [
        "",
        "## Fig. 5a: learning curve",
        "",
        "![learning curve](fig5a.png)",
        "",
        "| iteration | distance at T, cm (mean) | 95% s.e. | n |",
        "|---|---|---|---|",
    ]
    for i, f in enumerate(res["fig5a"]):
        lines.append(f"| {i} | {_fmt(f['mean'])} | {_fmt(f['se95'])} | {f['n']} |")
    lines += ["", "## Findings against the paper's claims", "", *_findings(res)]
    ls = res["learn_seconds_per_iteration"]
    lines += [
        "",
        "## Fig. 5b: cost slice and an observed trajectory",
        "",
        "![cost](fig5b.png)",
        "",
        "## Computation",
        "",
        f"Model fit + policy search per learning iteration: {_fmt(ls['mean'])} s mean, "
        f"{_fmt(ls['max'])} s max over {ls['n']} iterations (the paper: 1-3 minutes).",
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _findings(res: dict) -> list[str]:
    """Each claim of the paper with our number and whether the simulation agrees."""
    out = []
    last = res["fig5a"][-1]["mean"] if res["fig5a"] else None
    if last is not None:
        ok = last <= 1.5
        out.append(
            f"- Distance at T after {len(res['fig5a'])} trials: {last:.2f} cm (paper: about "
            f"1 cm, at noise level): {'agrees' if ok else 'does not agree'}."
        )
    t2 = res["table2"]
    ind = [v for v in t2["independent"].values() if v is not None]
    seq = [v for v in t2["sequential"].values() if v is not None]
    if ind and seq:
        out.append(
            f"- Sequential transfer: {res['table1']['sequential'][res['group']]['trials']}"
            f" vs {res['table1']['independent'][res['group']]['trials']} trials (speed-up "
            f"{res['table1']['speedup']:.2f}, by the protocol, as in the paper), mean "
            f"deposit success {100 * np.mean(seq):.0f}% sequential vs "
            f"{100 * np.mean(ind):.0f}% independent: "
            f"{'at least the same' if np.mean(seq) >= np.mean(ind) else 'lower'}"
            " (paper: at least the same)."
        )
    t3 = res["table3"]
    cw = [v["collisions"] for v in t3["with"].values() if v["collisions"] is not None]
    co = [v["collisions"] for v in t3["without"].values() if v["collisions"] is not None]
    dw = [v["deposit"] for v in t3["with"].values() if v["deposit"] is not None]
    do = [v["deposit"] for v in t3["without"].values() if v["deposit"] is not None]
    if cw and co:
        both = np.mean(cw) < np.mean(co) and np.mean(dw) > np.mean(do)
        out.append(
            f"- Collision avoidance: training collisions {100 * np.mean(co):.0f}% "
            f"without vs {100 * np.mean(cw):.0f}% with obstacle penalties (paper: 27-52% "
            f"vs 0-7.5%); deposit success {100 * np.mean(do):.0f}% vs "
            f"{100 * np.mean(dw):.0f}% (paper: 33-50% vs 70-97%). The direction agrees"
            f"{'' if both else ' only in part'}; the size does not."
        )
    ls = res["learn_seconds_per_iteration"]
    if ls["mean"] is not None:
        out.append(
            f"- Computation: {ls['mean']:.1f} s per learning iteration (model fit and "
            "policy search) against the paper's 1-3 minutes."
        )
    out += [
        "",
        "Where the simulation disagrees, the likely reasons (not yet separated by experiment):",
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
        "searches end early (L-BFGS-B's own stopping rule), visible as iterations of 1-2 s.",
    ]
    return out


def main(
    what: str, out: Path, plan: Plan, backend: Backend, env: dict[str, str] | None = None
) -> tuple[Path, Outcome]:
    """Run the experiment ``what`` (or ``all``) where not stored yet, then write the report
    from everything stored; ``report`` only writes it."""
    outcome = Outcome()
    if what != "report":
        experiments = EXPERIMENTS if what == "all" else (what,)
        plan = Plan(**{**asdict(plan), "experiments": experiments})
        outcome = execute_plan(plan, out, backend, env)
    return write_report(out), outcome
