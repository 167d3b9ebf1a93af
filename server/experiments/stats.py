"""Statistics of learning results over seeds: a result is a distribution, so a difference
between two settings counts only when it is larger than the seed-to-seed spread.

``bootstrap_diff`` gives the difference of the means of two settings with a 95% percentile
bootstrap interval: paired by seed where both settings ran the same seeds (each resample
draws seeds, and both settings' results of a drawn seed go together, which removes what the
seeds share), unpaired otherwise. The difference is called larger than the spread when the
interval excludes zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

RESAMPLES = 10_000


@dataclass(frozen=True)
class Difference:
    mean: float  # mean(b) - mean(a)
    low: float  # 95% bootstrap interval
    high: float
    paired: bool

    @property
    def significant(self) -> bool:
        """The interval excludes zero: larger than the seed-to-seed spread."""
        return self.low > 0 or self.high < 0


def bootstrap_diff(
    a: ArrayLike,
    b: ArrayLike,
    paired: bool,
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> Difference:
    """mean(b) - mean(a) and its percentile bootstrap interval; ``paired`` needs a[i] and b[i]
    to come from the same seed."""
    x, y = np.asarray(a, float), np.asarray(b, float)
    if len(x) == 0 or len(y) == 0:
        raise ValueError("both settings need at least one result")
    rng = np.random.default_rng(seed)
    if paired:
        if len(x) != len(y):
            raise ValueError("paired results need the same seeds")
        d = y - x
        idx = rng.integers(0, len(d), (resamples, len(d)))
        boots = d[idx].mean(1)
    else:
        boots = y[rng.integers(0, len(y), (resamples, len(y)))].mean(1) - x[
            rng.integers(0, len(x), (resamples, len(x)))
        ].mean(1)
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(boots, [tail, 100 - tail])
    return Difference(float(y.mean() - x.mean()), float(low), float(high), paired)


def describe(values: ArrayLike) -> dict[str, float | int | None]:
    """Mean, median, seed-to-seed standard deviation, min and max of finite values."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"n": 0, "mean": None, "median": None, "std": None, "min": None, "max": None}
    return {
        "n": int(len(v)),
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
        "min": float(v.min()),
        "max": float(v.max()),
    }
