"""``pilco-lab compare BASE OTHER...``: sweeps side by side, run for run.

Each folder's runs are grouped by the settings they changed (a *variant*); the first variant of
the first folder is the baseline. Runs are paired by block, setup and seed, and only the runs
that every variant has are compared, so the numbers of one row and the next come from the same
tasks and seeds. Per variant, overall and per block:

- the median and the mean over runs of the final policy's median test distance at T, the runs
  at most 2 cm (the issue's robustness criterion) and the runs that did not converge (median
  above one block edge, ``summary.DIVERGED_CM``);
- over all test runs: the deposits, the deposits of the tests that end within 1 cm, the tests
  that displaced the tower and those with a collision;
- against the baseline, paired by seed, the percentile bootstrap interval (95%) of the change
  in a run's final median, in the share of runs at most 2 cm, and in a run's deposit and
  displaced shares: an interval that excludes 0 is a change larger than the seed-to-seed
  spread.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..experiments.stats import bootstrap_diff
from .grid import _describe
from .summary import DIVERGED_CM
from .summary import final_median_cm as _final_median

Key = tuple[int, int, int]  # block, setup, seed
ROBUST_CM = 2.0  # the robustness sweep's criterion: a final median at most this


@dataclass
class Variant:
    name: str
    runs: dict[Key, dict[str, Any]]


def load(folder: Path) -> list[Variant]:
    """A sweep folder's runs (``runs/*.json``), one variant per set of changed settings."""
    groups: dict[str, dict[Key, dict[str, Any]]] = {}
    for path in sorted((Path(folder) / "runs").glob("*.json")):
        run = json.loads(path.read_text())
        changes = _describe(run["changes"]) if run.get("changes") else ""
        key = (int(run["block"]), int(run["setup"]), int(run["seed"]))
        groups.setdefault(changes, {})[key] = run
    if not groups:
        raise ValueError(f"{folder}: no runs in {Path(folder) / 'runs'}")
    return [
        Variant(f"{Path(folder).name}" + (f" ({c})" if c else ""), runs)
        for c, runs in groups.items()
    ]


def _share(values: Sequence[bool]) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def metrics(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    finals = [_final_median(r) for r in runs]
    tests = [t for r in runs for t in r["tests"]]
    near = [t for t in tests if t["distance_cm"] is not None and t["distance_cm"] <= 1.0]
    return {
        "runs": len(runs),
        "median_cm": float(np.median(finals)),
        "mean_cm": float(np.mean(finals)),
        "robust": sum(f <= ROBUST_CM for f in finals),
        "not_converged": [
            f"B{r['block']} s{r['seed']} ({f:.2f})" for r, f in zip(runs, finals) if f > DIVERGED_CM
        ],
        "tests": len(tests),
        "deposits": _share([bool(t["deposit"]) for t in tests]),
        "near": len(near),
        "near_deposits": _share([bool(t["deposit"]) for t in near]),
        "displaced": _share([bool(t["tower_displaced"]) for t in tests]),
        "collided": _share([t["collisions"] > 0 for t in tests]),
    }


def _per_run(run: dict[str, Any]) -> tuple[float, float, float, float]:
    final = _final_median(run)
    return (
        final,
        float(final <= ROBUST_CM),
        _share([bool(d) for d in run["deposits"]]),
        _share([bool(d) for d in run["test_tower_displaced"]]),
    )


def differences(base: Variant, other: Variant, keys: Sequence[Key]) -> dict[str, Any]:
    """Paired bootstrap (95%) of other - base per run: final median, at most 2 cm (0 or 1:
    the difference is that of the shares of runs), deposits, displaced."""
    a = np.array([_per_run(base.runs[k]) for k in keys])
    b = np.array([_per_run(other.runs[k]) for k in keys])
    names = ("final median (cm)", "runs <= 2 cm", "deposit share", "displaced share")
    return {n: bootstrap_diff(a[:, i], b[:, i], paired=True) for i, n in enumerate(names)}


def _pct(x: float) -> str:
    return "-" if np.isnan(x) else f"{100 * x:.0f}%"


def _row(name: str, m: dict[str, Any]) -> str:
    nc = ", ".join(m["not_converged"]) or "none"
    return (
        f"| {name} | {m['runs']} | {m['median_cm']:.2f} | {m['mean_cm']:.2f} | "
        f"{m['robust']} / {m['runs']} | {nc} | {_pct(m['deposits'])} of {m['tests']} | "
        f"{_pct(m['near_deposits'])} of {m['near']} | {_pct(m['displaced'])} | "
        f"{_pct(m['collided'])} |"
    )


HEADER = (
    "| variant | runs | median final (cm) | mean | runs <= 2 cm | did not converge | deposits "
    "| deposits within 1 cm | tower displaced | tests with a collision |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def markdown(variants: Sequence[Variant]) -> str:
    if len(variants) < 2:
        raise ValueError("compare needs two variants at least (a baseline and another)")
    keys = sorted(set.intersection(*(set(v.runs) for v in variants)))
    if not keys:
        raise ValueError("the variants have no block, setup and seed in common")
    base = variants[0]
    seeds = sorted({k[2] for k in keys})
    lines = [
        f"# {' vs '.join(v.name for v in variants)}",
        "",
        f"{len(keys)} runs in common (blocks "
        f"{', '.join(f'B{b}' for b in sorted({k[0] for k in keys}))}; setups "
        f"{', '.join(str(s) for s in sorted({k[1] for k in keys}))}; seeds "
        f"{', '.join(str(s) for s in seeds)}). Final: a run's median test distance at T.",
        "",
        "## All runs",
        "",
        HEADER,
        *(_row(v.name, metrics([v.runs[k] for k in keys])) for v in variants),
        "",
        f"## Against {base.name}, paired by seed (bootstrap, 95%)",
        "",
        "| variant | what | change | interval | larger than the seed-to-seed spread |",
        "|---|---|---|---|---|",
    ]
    for v in variants[1:]:
        for what, d in differences(base, v, keys).items():
            lines.append(
                f"| {v.name} | {what} | {d.mean:+.2f} | [{d.low:+.2f}, {d.high:+.2f}] | "
                f"{'yes' if d.significant else 'no'} |"
            )
    for block in sorted({k[0] for k in keys}):
        ks = [k for k in keys if k[0] == block]
        lines += ["", f"## B{block}", "", HEADER]
        lines += [_row(v.name, metrics([v.runs[k] for k in ks])) for v in variants]
        lines += [
            "",
            "Per seed (final cm, deposits):",
            "",
            *(
                f"- {v.name}: "
                + ", ".join(
                    f"s{k[2]} {_final_median(v.runs[k]):.2f} "
                    f"{sum(bool(d) for d in v.runs[k]['deposits'])}/{len(v.runs[k]['deposits'])}"
                    for k in ks
                )
                for v in variants
            ),
        ]
    return "\n".join(lines) + "\n"


def main(folders: Sequence[Path], out: Path | None = None) -> str:
    variants = [v for f in folders for v in load(f)]
    text = markdown(variants)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return text
