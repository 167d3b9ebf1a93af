"""A sweep's results: ``results.json`` (one entry per run), ``summary.md`` (per setting the
distribution over seeds, and every setting against the baseline with a bootstrap interval) and
``summary.png`` (the final distance of every run).

The final distance of a run is the mean true distance of the block to the target at T over the
final policy's test runs (the last trial's when there are none). A run did not converge when
the median of those distances is above one block edge (4 cm): such a block never lands on the
tower, and the seeds that end there are the failures the fidelity work must remove.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..experiments.executor import ResultStore
from ..experiments.stats import bootstrap_diff, describe
from .grid import RunSpec, SweepPlan

DIVERGED_CM = 4.0  # one block edge of the default rig
PAPER_CM = 1.0  # the paper's final distance, about 1 cm (RSS 2011, Sec. V)
#: Fewer seeds than this give no verdict: a percentile bootstrap of 2 or 3 values is only their
#: range, far too narrow an interval.
MIN_SEEDS = 4


def final_cm(run: dict[str, Any]) -> float:
    tests = [d for d in run["test_distance_cm"] if d is not None]
    if tests:
        return float(np.mean(tests))
    last = run["distance_cm"][-1]
    return float("nan") if last is None else float(last)


def final_median_cm(run: dict[str, Any]) -> float:
    """The median of the final policy's test distances at T (the last trial's without tests)."""
    tests = [d for d in run["test_distance_cm"] if d is not None] or [run["distance_cm"][-1]]
    return float("nan") if tests[0] is None else float(np.median(tests))


def converged(run: dict[str, Any]) -> bool:
    return bool(final_median_cm(run) <= DIVERGED_CM)


def collect(plan: SweepPlan, store: ResultStore) -> list[dict[str, Any]]:
    """``results.json``'s entries: every stored run of the plan, in the plan's order."""
    out = []
    for spec in plan.runs():
        if store.has(spec.name):
            run = store.load(spec.name)
            out.append({"name": spec.name, "setting": spec.setting, **run})
    return out


def _n(k: int, what: str) -> str:
    return f"{k} {what}{'' if k == 1 else 's'}"


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _rate(values: list[Any]) -> str:
    v = [x for x in values if x is not None]
    return "-" if not v else f"{100 * np.mean(v):.0f}% of {len(v)}"


def _group(runs: list[dict[str, Any]], spec_setting: str) -> list[dict[str, Any]]:
    return sorted((r for r in runs if r["setting"] == spec_setting), key=lambda r: r["seed"])


def setting_rows(plan: SweepPlan, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (block, setup, setting): the distribution of the final distances over seeds."""
    rows = []
    for setup in plan.setups:
        for block in plan.blocks:
            here = [r for r in runs if r["block"] == block and r["setup"] == setup]
            for changes in plan.settings():
                setting = RunSpec(block, setup, 0, changes).setting
                group = _group(here, setting)
                finals = [final_cm(r) for r in group]
                rows.append(
                    {
                        "block": block,
                        "setup": setup,
                        "setting": setting,
                        "seeds": [r["seed"] for r in group],
                        "finals_cm": finals,
                        "stats": describe(finals),
                        "not_converged": [r["seed"] for r in group if not converged(r)],
                        "deposits": [d for r in group for d in r["deposits"]],
                        "near_deposits": [
                            d
                            for r in group
                            for d, x in zip(r["deposits"], r["test_distance_cm"])
                            if x is not None and x <= 1.0
                        ],
                        "test_collisions": [c for r in group for c in r["test_collisions"]],
                        "train_collisions": [
                            t["collisions"]
                            for r in group
                            for t in r["trials"]
                            if t["kind"] != "random"
                        ],
                        "clamped": [
                            t["clamped"]
                            for r in group
                            for t in r["trials"]
                            if t["kind"] != "random" and "clamped" in t
                        ],
                        "tilt_deg": [
                            a for r in group for a in r.get("test_tilt_deg", []) if a is not None
                        ],
                        "tower_displaced": [
                            d
                            for r in group
                            for d in r.get("test_tower_displaced", [])
                            if d is not None
                        ],
                        "coverage": [c for r in group for c in r["coverage"] if c is not None],
                    }
                )
    return rows


def comparisons(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every setting against its block and setup's baseline (the first values swept)."""
    out = []
    for row in rows:
        base = next(r for r in rows if (r["block"], r["setup"]) == (row["block"], row["setup"]))
        if row is base or not row["finals_cm"] or not base["finals_cm"]:
            continue
        paired = row["seeds"] == base["seeds"]
        d = bootstrap_diff(base["finals_cm"], row["finals_cm"], paired)
        out.append(
            {
                **{k: row[k] for k in ("block", "setup", "setting")},
                "baseline": base["setting"],
                "seeds": min(len(row["finals_cm"]), len(base["finals_cm"])),
                "difference": d,
            }
        )
    return out


def markdown(plan: SweepPlan, out: Path, runs: list[dict[str, Any]], failed: dict[str, str]):
    rows = setting_rows(plan, runs)
    swept = "; ".join(f"{p} ({', '.join(json.dumps(v) for v in vals)})" for p, vals in plan.grid)
    total = sum(1 for _ in plan.runs())
    lines = [
        f"# Sweep `{out}`",
        "",
        f"Blocks {', '.join(f'B{b}' for b in plan.blocks)}; setups "
        f"{', '.join(map(str, plan.setups))}; seeds {', '.join(map(str, plan.seeds))}; "
        f"{_n(plan.iterations, 'learning iteration')} after the random trial; "
        f"{_n(plan.test_runs, 'test run')} of the final policy. "
        f"Swept: {swept or 'nothing (the defaults)'}.",
        f"Runs stored: {len(runs)} of {total}" + (f"; failed: {len(failed)}" if failed else ""),
        "",
        "Final distance: the mean true distance to the target at T over the final policy's test "
        "runs. Did not converge: its median above "
        f"{DIVERGED_CM:.0f} cm (one block edge). Coverage: the fraction of the policy trials' "
        "tracked states inside the predicted 95% ellipsoid (model noise included). "
        "A collision: while the block is held, an arm link, a finger or the block touching a "
        "tower block anywhere but the block's bottom on the top face. The tower is displaced "
        "when one of its blocks moved more than 3 mm or 3 degrees.",
        "",
    ]
    for setup in plan.setups:
        for block in plan.blocks:
            lines += [f"## B{block}, setup {setup}", ""]
            lines += [
                "| setting | runs | mean (cm) | median | seed-to-seed std | per-seed finals "
                "(cm) | did not converge (seeds) | deposits | deposits within 1 cm | "
                "training trials with a collision | test runs with a collision | "
                "tests with the tower displaced | median tilt at T (deg) | clamped steps per "
                "training trial | coverage |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for r in (r for r in rows if (r["block"], r["setup"]) == (block, setup)):
                st = r["stats"]
                per_seed = ", ".join(f"{s}: {_fmt(f)}" for s, f in zip(r["seeds"], r["finals_cm"]))
                cov = _fmt(100 * np.mean(r["coverage"]), 0) + "%" if r["coverage"] else "-"
                hits = [c > 0 for c in r["test_collisions"]]
                train = [c > 0 for c in r["train_collisions"]]
                tilt = _fmt(np.median(r["tilt_deg"]), 1) if r["tilt_deg"] else "-"
                clamp = _fmt(np.mean(r["clamped"]), 1) if r["clamped"] else "-"
                lines.append(
                    f"| {r['setting']} | {st['n']} | {_fmt(st['mean'])} | {_fmt(st['median'])} "
                    f"| {_fmt(st['std'])} | {per_seed} | "
                    f"{len(r['not_converged'])} ({', '.join(map(str, r['not_converged'])) or '-'})"
                    f" | {_rate(r['deposits'])} | {_rate(r['near_deposits'])} | {_rate(train)}"
                    f" | {_rate(hits)} | {_rate(r['tower_displaced'])} | {tilt} | {clamp} | {cov} |"
                )
            diffs = [c for c in comparisons(rows) if (c["block"], c["setup"]) == (block, setup)]
            if diffs:
                lines += [
                    "",
                    f"Against the baseline ({diffs[0]['baseline']}), mean final distance:",
                    "",
                    "| setting | difference (cm) | 95% bootstrap interval | paired by seed | "
                    "larger than the seed-to-seed spread |",
                    "|---|---|---|---|---|",
                ]
                for c in diffs:
                    d = c["difference"]
                    verdict = "yes" if d.significant else "no"
                    if c["seeds"] < MIN_SEEDS:
                        verdict = f"no verdict: fewer than {MIN_SEEDS} seeds"
                    lines.append(
                        f"| {c['setting']} | {d.mean:+.2f} | [{d.low:+.2f}, {d.high:+.2f}] | "
                        f"{'yes' if d.paired else 'no'} | {verdict} |"
                    )
            lines.append("")
    if failed:
        lines += (
            ["## Failed runs", ""]
            + [f"- {n}: {w.strip().splitlines()[-1]}" for n, w in failed.items()]
            + [""]
        )
    lines += ["![final distance per run](summary.png)", ""]
    return "\n".join(lines), rows


def figure(plan: SweepPlan, rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(b, s) for s in plan.setups for b in plan.blocks]
    fig, axes = plt.subplots(
        1, len(panels), figsize=(4 + 2.5 * len(panels), 4), squeeze=False, sharey=True
    )
    rng = np.random.default_rng(0)
    for ax, (block, setup) in zip(axes[0], panels):
        here = [r for r in rows if (r["block"], r["setup"]) == (block, setup)]
        for i, r in enumerate(here):
            f = np.asarray(r["finals_cm"], float)
            ax.scatter(i + rng.uniform(-0.12, 0.12, len(f)), f, s=18, alpha=0.8, zorder=3)
            if len(f):
                ax.hlines(np.nanmedian(f), i - 0.3, i + 0.3, color="k", lw=2, zorder=4)
        ax.axhline(PAPER_CM, ls="--", color="grey", lw=1, label="paper (about 1 cm)")
        ax.axhline(DIVERGED_CM, ls=":", color="tab:red", lw=1, label="did not converge above")
        ax.set_xticks(range(len(here)), [r["setting"].replace(" ", "\n") for r in here], fontsize=7)
        ax.set_title(f"B{block}, setup {setup}")
        ax.set_yscale("log")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("final distance to the target at T (cm)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=2, frameon=False)
    fig.suptitle("one dot per seed; bar: median")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(plan: SweepPlan, out: Path, store: ResultStore) -> Path:
    runs = collect(plan, store)
    (out / "results.json").write_text(json.dumps(runs, indent=1))
    text, rows = markdown(plan, out, runs, store.failures())
    (out / "summary.md").write_text(text)
    figure(plan, rows, out / "summary.png")
    return out / "summary.md"
