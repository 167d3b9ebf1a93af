"""The report from the stored runs: Tables I-III beside the paper's, the findings, the figures."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..experiments.executor import Backend, Outcome
from ..sweep.summary import DIVERGED_CM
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
        return {"mean": None, "se95": None, "median": None, "n": 0}
    se = float(1.96 * x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0
    return {"mean": float(x.mean()), "se95": se, "median": float(np.median(x)), "n": int(len(x))}


def _rate(flags: list) -> float | None:
    return float(np.mean(flags)) if flags else None


def _median(tests: list[dict], key: str) -> float:
    v = [t[key] for t in tests if t.get(key) is not None]
    return float(np.median(v)) if v else float("nan")


def _final_tests(run: dict) -> list[dict]:
    return run["iterations"][-1]["tests"] if "iterations" in run else run["tests"]


def _trials(run: dict) -> tuple[list[dict], list[dict]]:
    """A run's policy training trials and its test runs, every iteration's."""
    if run["kind"] == "collision":
        return run["training"], run["tests"]
    blocks = run["blocks"] if run["kind"] == "sequential" else [run]
    training = [it for b in blocks for it in b["iterations"]]
    return training, [t for it in training for t in it["tests"]]


def tracking(runs: list[dict]) -> dict:
    """How often the tracker lost the block, per experiment: the policy training trials and
    the test runs with a lost step, and the lost steps in all (a lost step's state is NaN:
    the learner has one point less, and a held arm may keep the block hidden)."""
    out: dict = {}
    for kind in ("independent", "sequential", "collision"):
        training, tests = [], []
        for r in runs:
            if r["kind"] == kind:
                a, b = _trials(r)
                training += a
                tests += b
        if training:
            out[kind] = {
                "training": len(training),
                "training_lost": sum(t.get("lost_steps", 0) > 0 for t in training),
                "tests": len(tests),
                "tests_lost": sum(t.get("lost_steps", 0) > 0 for t in tests),
                "steps_lost": sum(t.get("lost_steps", 0) for t in training + tests),
            }
    return out


def _deposits(res: dict, kind: str, block: str, per_seed: dict[int, list[dict]]) -> None:
    tests = [t for ts in per_seed.values() for t in ts]
    res["table2"][kind][block] = _rate([t["deposit"] for t in tests])
    res["table2_per_seed"][kind][block] = {
        s: _rate([t["deposit"] for t in ts]) for s, ts in sorted(per_seed.items())
    }


def calibration(ind: list[dict], col: list[dict], after: int = 5) -> dict:
    """The learned trials after the first ``after`` trials (the random one included): the
    coverage of the predicted 95% ellipsoids of the observed state, and the observed cost
    over the predicted one (goal: 85-99% and within 25% on average)."""
    its = [it for r in ind for it in r["iterations"][after - 1 :]]
    its += [it for r in col for it in r["training"][after - 1 :]]
    cov = [it["coverage"] for it in its if it.get("coverage") is not None]
    ratio = [
        it["observed_cost"] / it["predicted_observed_cost"]
        for it in its
        if it.get("observed_cost") is not None and it.get("predicted_observed_cost")
    ]
    return {
        "after_trials": after,
        "coverage": _mean_se(cov),
        "cost_ratio": _mean_se(ratio),
    }


RELIABILITY_BINS = (0.0, 0.02, 0.1, 0.3, 0.6, 1.0)
#: The reliability is also given for the training trials before and from this one on (1-based):
#: a model of 1-3 trials is over-confident (its ellipsoids cover too little), and so its forecast.
RELIABILITY_STAGE = 4


def reliability(col: list[dict]) -> dict:
    """The forecast (``server/forecast.py``) against what happened, over the setup-2 training
    trials: per bin of the predicted collision probability, the trials, the mean predicted
    probability and the observed frequency of a collision; the Brier score; and how often the
    true distance at T fell inside the predicted 95% interval."""
    its = [it for r in col for it in r["training"] if it.get("forecast")]
    told = [it for it in its if it["forecast"]["collision_probability"] is not None]
    p, hit = _told(told)
    rows = []
    edges = RELIABILITY_BINS
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        mine = (p >= lo) & ((p < hi) if i < len(edges) - 2 else (p <= hi))
        rows.append(
            {
                "bin": [lo, hi],
                "trials": int(mine.sum()),
                "predicted": float(p[mine].mean()) if mine.any() else None,
                "observed": float(hit[mine].mean()) if mine.any() else None,
            }
        )
    inside = [
        it["forecast"]["distance_interval_cm"][0]
        <= it["distance_cm"]
        <= it["forecast"]["distance_interval_cm"][1]
        for it in its
    ]
    return {
        "trials": len(told),
        "bins": rows,
        "observed_path": _observed_path_split(told),
        "mean_predicted": float(p.mean()) if len(p) else None,
        "observed": float(hit.mean()) if len(p) else None,
        "brier": float(np.mean((p - hit) ** 2)) if len(p) else None,
        "brier_of_base_rate": float(np.mean((hit.mean() - hit) ** 2)) if len(p) else None,
        "distance_interval_coverage": _rate(inside),
        "stages": _stages(col),
    }


def _told(told: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """The predicted collision probabilities and whether each trial collided (0/1)."""
    p = np.array([it["forecast"]["collision_probability"] for it in told], float)
    return p, np.array([it["collisions"] > 0 for it in told], float)


def _stages(col: list[dict]) -> list[dict]:
    """The forecast's Brier score (and the base rate's) and the coverage of the predicted 95%
    ellipsoids in the training trials before ``RELIABILITY_STAGE`` and from it on."""
    out = []
    for name, early in (
        (f"trials 1-{RELIABILITY_STAGE - 1}", True),
        (f"trials {RELIABILITY_STAGE}+", False),
    ):
        told = [
            it
            for r in col
            for k, it in enumerate(r["training"], 1)
            if (k < RELIABILITY_STAGE) == early
            and it.get("forecast")
            and it["forecast"]["collision_probability"] is not None
        ]
        if not told:
            continue
        p, hit = _told(told)
        cov = [it["coverage"] for it in told if it.get("coverage") is not None]
        out.append(
            {
                "trials": name,
                "n": len(told),
                "predicted": float(p.mean()),
                "observed": float(hit.mean()),
                "brier": float(np.mean((p - hit) ** 2)),
                "brier_of_base_rate": float(np.mean((hit.mean() - hit) ** 2)),
                "coverage": float(np.mean(cov)) if cov else None,
            }
        )
    return out


def _observed_path_split(told: list[dict]) -> dict | None:
    """Which of the forecast's misses are its region's and which its probabilities': whether
    each trial's observed path (the tracked states, straight between steps) entered the
    region, beside whether the trial collided. A collision whose path stayed outside is a
    miss of the geometry; one whose path entered but was given a low probability, of p(x_t)."""
    from ..forecast import Tower, entered_on_paths

    split = {"collided_inside": 0, "collided_outside": 0, "clean_inside": 0, "clean_outside": 0}
    for it in told:
        geo, states = it["forecast"].get("tower"), np.array(it.get("states") or [], float)
        if not geo or len(states) < 2:
            continue
        tower = Tower(np.array(geo["centres"]), np.array(geo["up"]), geo["edge"])
        states = states[~np.isnan(states).any(1)]
        entered = bool(entered_on_paths(tower, states[1:, None], states[:1, None]).any())
        key = ("collided_" if it["collisions"] > 0 else "clean_") + (
            "inside" if entered else "outside"
        )
        split[key] += 1
    return split if sum(split.values()) else None


def _collision_runs(res: dict) -> int:
    return sum(v["runs"] for rows in res["table3"].values() for v in rows.values())


def _table3_lines(res: dict) -> list[str]:
    """Table III, or one line where the folder holds no collision runs (setup 1 alone)."""
    P = PAPER
    lines = [
        "",
        "## Table III: collision avoidance (setup 2)",
        "",
    ]
    if not _collision_runs(res):
        return [*lines, "No collision runs in this folder (`pilco-lab reproduce collision`)."]
    lines += [
        "Collisions: the training trials in which, while the block was held, an arm link, a "
        "finger or the block touched a tower block anywhere but the block's bottom on the top "
        "face. Tower displaced: training trials after which a tower block had moved more than "
        "3 mm or 3 degrees.",
        "",
        "| block | planning | collisions (ours; per seed) | tower displaced | deposit (ours; per"
        " seed) | distance at T, cm (ours): mean +- std, median | collisions (paper) | "
        "deposit (paper) | distance (paper) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key in ("without", "with"):
        for b, v in res["table3"][key].items():
            d = v["distance_cm"]
            pd = P["table3"][key]
            j = int(b[1:]) - 2
            lines.append(
                f"| {b} | {key} obstacles | {_fmt(v['collisions'], True)} "
                f"({_seeds(v.get('collisions_per_seed', {}), True)}) | "
                f"{_fmt(v.get('tower_displaced'), True)} | {_fmt(v['deposit'], True)} "
                f"({_seeds(v.get('deposit_per_seed', {}), True)}) | "
                f"{_fmt(d['mean'])} +- {_fmt(d['std'])}, {_fmt(d.get('median'))} | "
                f"{_fmt(pd['collisions'][j], True)} | "
                f"{_fmt(pd['deposit'][j], True)} | {pd['distance_cm'][j]:.2f} |"
            )
    return lines


def _reliability_lines(res: dict) -> list[str]:
    r = res.get("forecast_reliability")
    if not r or not r["trials"]:
        if not _collision_runs(res):
            return ["No collision runs in this folder."]
        return ["No stored forecasts (runs made before the forecast was recorded)."]
    lines = [
        "Before every setup-2 training trial, the probability that the held block or the "
        "fingers enter a tower block (`server/forecast.py`), against whether the trial "
        f"collided, over {r['trials']} trials:",
        "",
        "| predicted probability | trials | mean predicted | observed frequency |",
        "|---|---|---|---|",
    ]
    for b in r["bins"]:
        lines.append(
            f"| {b['bin'][0]:.2f}-{b['bin'][1]:.2f} | {b['trials']} | "
            f"{_fmt(b['predicted'], True)} | {_fmt(b['observed'], True)} |"
        )
    lines += [
        "",
        f"Overall: {_fmt(r['mean_predicted'], True)} predicted, {_fmt(r['observed'], True)} "
        f"observed; Brier score {_fmt(r['brier'], digits=3)} (a constant forecast of the "
        f"observed rate: {_fmt(r['brier_of_base_rate'], digits=3)}). The true distance at T "
        f"was inside the forecast's 95% interval in {_fmt(r['distance_interval_coverage'], True)}"
        " of the trials.",
    ]
    if r.get("stages"):
        lines += [
            "",
            "By learning trial: a model of few trials is over-confident (its predicted 95% "
            "ellipsoids cover too few of the tracked states), and so is the forecast:",
            "",
            "| training trials | trials | mean predicted | observed | Brier score | base rate's "
            "| coverage of the 95% ellipsoids |",
            "|---|---|---|---|---|---|---|",
            *(
                f"| {g['trials']} | {g['n']} | {_fmt(g['predicted'], True)} | "
                f"{_fmt(g['observed'], True)} | {_fmt(g['brier'], digits=3)} | "
                f"{_fmt(g['brier_of_base_rate'], digits=3)} | {_fmt(g['coverage'], True)} |"
                for g in r["stages"]
            ),
        ]
    o = r.get("observed_path")
    if o:
        lines += [
            "",
            "Whose misses (the observed path, straight between the tracked states, against the "
            f"forecast's region): of {o['collided_inside'] + o['collided_outside']} trials that "
            f"collided, {o['collided_outside']} never entered the region (the geometry's "
            f"misses); of {o['clean_inside'] + o['clean_outside']} that did not, "
            f"{o['clean_inside']} entered it. The rest of the gap is the predicted p(x_t).",
        ]
    return lines


def _first_met(plan: Plan, iterations: list[dict]) -> int | None:
    """Learning iterations until the tests after one first met the criterion (None: never)."""
    return next((i + 1 for i, it in enumerate(iterations) if plan.meets(it["tests"])), None)


def _totals(counts: dict[str, dict[int, int | None]], seeds: list[int], cap: int) -> dict:
    """Per seed: 1 (the shared random trial) + the trials of every block (a block that never
    met the criterion counts its cap, and the total is then a lower bound)."""
    per_seed = {
        s: 1 + sum(c[s] if c[s] is not None else cap for c in counts.values()) for s in seeds
    }
    not_met = [f"{b} seed {s}" for b, c in counts.items() for s in seeds if c[s] is None]
    v = list(per_seed.values())
    return {
        "trials": float(np.mean(v)) if v else None,
        "seconds": 5 * float(np.mean(v)) if v else None,
        "median": float(np.median(v)) if v else None,
        "per_seed": per_seed,
        "blocks": counts,
        "not_met": not_met,
    }


def table1(plan: Plan, ind: list[dict], seq: list[dict], group: str) -> dict:
    """Table I measured: the trials each block needed until the tests after an iteration met
    the criterion, for independent controllers (each block from scratch, the random trial
    shared) and sequential ones (each block from the previous block's data and policy)."""
    blocks = [f"B{b}" for b in plan.blocks]
    by = {(r["block"], r["seed"]): r for r in ind}
    seeds_ind = [s for s in plan.seeds if all((b, s) in by for b in plan.blocks)]
    ind_counts = {
        f"B{b}": {s: _first_met(plan, by[(b, s)]["iterations"]) for s in seeds_ind}
        for b in plan.blocks
    }
    seq_by = {r["seed"]: r for r in seq}
    seeds_seq = sorted(seq_by)
    seq_counts: dict[str, dict[int, int | None]] = {b: {} for b in blocks}
    for s in seeds_seq:
        for blk in seq_by[s]["blocks"]:
            met = blk.get("met", True)
            seq_counts[f"B{blk['block']}"][s] = (
                blk.get("trials", len(blk["iterations"])) if met else None
            )
    out = {
        "criterion": {
            "median_distance_cm": plan.criterion_cm,
            "deposit": plan.criterion_deposit,
            "test_runs": plan.test_runs,
            "cap": plan.iterations,
        },
        "independent": {group: _totals(ind_counts, seeds_ind, plan.iterations)},
        "sequential": {group: _totals(seq_counts, seeds_seq, plan.iterations)},
        "runs": {"independent": len(ind), "sequential": len(seq)},
    }
    a, b = out["independent"][group]["trials"], out["sequential"][group]["trials"]
    out["speedup"] = a / b if a and b else None
    both = [s for s in seeds_ind if s in seq_by]
    out["speedup_per_seed"] = {
        s: out["independent"][group]["per_seed"][s] / out["sequential"][group]["per_seed"][s]
        for s in both
    }
    return out


def aggregate(out: Path) -> dict:
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    plan = json.loads((out / "plan.json").read_text())
    ind = [r for r in runs if r["kind"] == "independent"]
    seq = [r for r in runs if r["kind"] == "sequential"]
    col = [r for r in runs if r["kind"] == "collision"]
    blocks = [f"B{b}" for b in plan["blocks"]]
    group = f"{blocks[0]}-{blocks[-1]}" if len(blocks) > 1 else blocks[0]
    planned = [run_name(x) for x in Plan.from_dict(plan).runs()]
    res: dict = {
        "plan": plan,
        "runs": [r["name"] for r in runs],
        "group": group,
        "missing": [n for n in planned if n not in {r["name"] for r in runs}],
    }
    P = Plan.from_dict(plan)
    res["table1"] = table1(P, ind, seq, group)
    res["tracking"] = tracking(runs)
    res["not_converged"] = [
        r["name"] for r in ind + col if _median(_final_tests(r), "distance_cm") > DIVERGED_CM
    ]
    # Table II: deposit success of the final controllers in the test runs
    res["table2"] = {"independent": {}, "sequential": {}}
    res["table2_per_seed"] = {"independent": {}, "sequential": {}}
    for b in plan["blocks"]:
        per_seed = {r["seed"]: r["iterations"][-1]["tests"] for r in ind if r["block"] == b}
        _deposits(res, "independent", f"B{b}", per_seed)
        per_seed = {
            r["seed"]: blk["tests"] for r in seq for blk in r["blocks"] if blk["block"] == b
        }
        _deposits(res, "sequential", f"B{b}", per_seed)
    finals = {r["name"]: r["iterations"][-1]["tests"] for r in ind}
    d = [t["distance_cm"] for tests in finals.values() for t in tests]
    res["distance_at_T"] = {
        "mean": float(np.mean(d)) if d else None,
        "median": float(np.median(d)) if d else None,
        "per_run_median": {n: _median(tests, "distance_cm") for n, tests in finals.items()},
    }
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
                "collisions": _rate([t["collisions"] > 0 for t in train]),
                "collisions_per_seed": {
                    r["seed"]: _rate([t["collisions"] > 0 for t in r["training"]]) for r in rs
                },
                "tower_displaced": _rate(
                    [t["tower_displaced"] for t in train if "tower_displaced" in t]
                ),
                "deposit": _rate([t["deposit"] for t in tests]),
                "deposit_per_seed": {
                    r["seed"]: _rate([t["deposit"] for t in r["tests"]]) for r in rs
                },
                "distance_cm": {
                    "mean": float(np.mean(d)) if d else None,
                    "std": float(np.std(d)) if d else None,
                    "median": float(np.median(d)) if d else None,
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
    res["calibration"] = calibration(ind, col)
    res["forecast_reliability"] = reliability(col)
    res["learn_seconds_per_iteration"] = _mean_se(learn) | {
        "max": float(np.max(learn)) if learn else None
    }
    res["paper"] = PAPER
    return res


def _fmt(v, pct=False, digits: int = 2) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.0f}%" if pct else f"{v:.{digits}f}"


def write_report(out: Path) -> Path:
    res = aggregate(out)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    plots(out, res)
    P = PAPER
    lines = [
        "# pilco-lab reproduction of Deisenroth, Rasmussen & Fox (RSS 2011), in simulation",
        "",
        f"Plan: blocks {res['plan']['blocks']}, seeds {res['plan']['seeds']}, "
        f"{res['plan']['iterations']} learning iterations, {res['plan']['test_runs']} test runs;"
        f" {len(res['runs'])} runs stored"
        + (f", {len(res['missing'])} planned runs missing" if res["missing"] else "")
        + ". Rebuilt from the stored runs by `pilco-lab reproduce report`.",
        "",
        "Settings changed from the defaults: "
        + (", ".join(f"`{p}={json.dumps(v)}`" for p, v in res["plan"].get("changes", ())) or "none")
        + ". A transferred block's stalled searches start again from "
        + (
            "the previous block's policy."
            if res["plan"].get("transfer_rescue") == "previous"
            else "the new block's holding policy."
        )
        + (
            " A transferred block's first search starts from its holding policy: only the data"
            " and the model are transferred."
            if res["plan"].get("transfer_policy") == "holding"
            else ""
        ),
        "",
        "## Distance at T after the last learning iteration (setup 1, independent)",
        "",
        *_distance_lines(res),
        "",
        "## Table I: interaction to learn the tower (measured)",
        "",
        *_table1_lines(res),
        "",
        "## Table II: deposit success of the final controllers (test runs)",
        "",
        "| block | independent (ours): all tests (per seed) | sequential (ours): all tests "
        "(per seed) | independent (paper) | sequential (paper) |",
        "|---|---|---|---|---|",
    ]
    per_seed = res["table2_per_seed"]
    for b in res["table2"]["independent"]:
        lines.append(
            f"| {b} | {_fmt(res['table2']['independent'][b], True)} "
            f"({_seeds(per_seed['independent'][b], True)}) | "
            f"{_fmt(res['table2']['sequential'][b], True)} "
            f"({_seeds(per_seed['sequential'][b], True)}) | "
            f"{_fmt(P['table2']['independent'].get(b), True)} | "
            f"{_fmt(P['table2']['sequential'].get(b), True)} |"
        )
    lines += _table3_lines(res)
    lines += [
        "",
        "## Fig. 5a: learning curve",
        "",
        "![learning curve](fig5a.png)",
        "",
        "| iteration | distance at T, cm (mean) | 95% s.e. | median | n |",
        "|---|---|---|---|---|",
    ]
    for i, f in enumerate(res["fig5a"]):
        lines.append(
            f"| {i} | {_fmt(f['mean'])} | {_fmt(f['se95'])} | {_fmt(f.get('median'))} | {f['n']} |"
        )
    cal = res["calibration"]
    lines += [
        "",
        "## Calibration of the predictions",
        "",
        f"Learned trials after the first {cal['after_trials']} (setups 1 and 2): the tracked "
        "states inside the predicted 95% ellipsoids of the observed state (latent prediction "
        f"plus the model's noise): mean {_fmt(cal['coverage']['mean'], True)}, median "
        f"{_fmt(cal['coverage']['median'], True)} over {cal['coverage']['n']} trials (goal "
        "85-99%). Observed cost over the predicted cost of the observed states (the model's "
        "noise added): mean "
        f"{_fmt(cal['cost_ratio']['mean'])}, median {_fmt(cal['cost_ratio']['median'])} "
        "(goal: within 25%, 0.75-1.25).",
        "",
        "## The forecast's reliability (setup 2)",
        "",
        *_reliability_lines(res),
        "",
        "## Findings against the paper's claims",
        "",
        *_findings(res),
    ]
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


def _seeds(per_seed: dict, pct: bool = False, digits: int = 2) -> str:
    return ", ".join(f"{s}: {_fmt(v, pct, digits)}" for s, v in per_seed.items()) or "-"


def _distance_lines(res: dict) -> list[str]:
    d = res["distance_at_T"]
    runs = d["per_run_median"]
    lines = [
        f"Over every final test run of every block and seed: mean {_fmt(d['mean'])} cm, median "
        f"{_fmt(d['median'])} cm (paper: about 1 cm, at the noise level).",
        "",
        "| run | median distance at T of its final tests (cm) |",
        "|---|---|",
        *(f"| {n} | {_fmt(v)} |" for n, v in runs.items()),
        "",
        f"Runs that did not converge (final tests' median above {DIVERGED_CM:.0f} cm): "
        + (", ".join(res["not_converged"]) or "none")
        + ".",
    ]
    lost = [
        f"{kind} {v['training_lost']} of {v['training']} training trials and {v['tests_lost']} "
        f"of {v['tests']} test runs"
        for kind, v in res.get("tracking", {}).items()
    ]
    if lost:
        steps = sum(v["steps_lost"] for v in res["tracking"].values())
        lines += [
            "",
            "Trials in which the tracker lost the block for a step or more: "
            f"{'; '.join(lost)} ({steps} steps in all).",
        ]
    return lines


def _table1_lines(res: dict) -> list[str]:
    t1, g = res["table1"], res["group"]
    c = t1["criterion"]
    lines = [
        f"A block is learned when the {c['test_runs']} test runs after a learning iteration "
        f"have a median distance at T of at most {c['median_distance_cm']:g} cm and at least "
        f"{100 * c['deposit']:.0f}% deposits; at most {c['cap']} iterations per block (a block "
        "that never met it counts the cap, and its total is a lower bound). Trials include the "
        "shared random trial once.",
        "",
        "| controllers | trials: mean (median; per seed) | seconds (mean) | per block (per seed) "
        "| not met | trials (paper) | seconds (paper) |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, paper in (("independent", (46, 230)), ("sequential", (18, 90))):
        v = t1[kind][g]
        blocks = "; ".join(f"{b}: {_seeds(c_, digits=0)}" for b, c_ in v["blocks"].items())
        lines.append(
            f"| {kind}, {g} | {_fmt(v['trials'], digits=1)} ({_fmt(v['median'], digits=1)}; "
            f"{_seeds(v['per_seed'], digits=0)}) | {_fmt(v['seconds'], digits=0)} | {blocks} | "
            f"{', '.join(v['not_met']) or '-'} | "
            f"{paper[0]} | {paper[1]} |"
        )
    lines.append(
        f"| speed-up | {_fmt(t1['speedup'])} (per seed: {_seeds(t1['speedup_per_seed'])}) | | |"
        " | 2.56 | |"
    )
    return lines


def _findings(res: dict) -> list[str]:
    """Each claim of the paper with our number and whether the simulation agrees."""
    out = []
    last = res["fig5a"][-1]["mean"] if res["fig5a"] else None
    if last is not None:
        ok = last <= 1.5
        med = res["fig5a"][-1]["median"]
        out.append(
            f"- Distance at T after {len(res['fig5a'])} trials: mean {last:.2f} cm, median "
            f"{_fmt(med)} cm (paper: about 1 cm, at noise level): "
            f"{'agrees' if ok else 'does not agree'}."
        )
    t2 = res["table2"]
    ind = [v for v in t2["independent"].values() if v is not None]
    seq = [v for v in t2["sequential"].values() if v is not None]
    if ind and seq:
        out.append(
            f"- Sequential transfer: {_fmt(res['table1']['sequential'][res['group']]['trials'])}"
            f" vs {_fmt(res['table1']['independent'][res['group']]['trials'])} trials to the "
            f"criterion (measured speed-up {_fmt(res['table1']['speedup'])}; paper 2.56), mean "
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
        "What the simulation does and why it may differ from the paper is measured in "
        "docs/reproduction.md and docs/experiments.md of the repository.",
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
