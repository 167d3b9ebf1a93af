"""The task's cost, pointwise and in numpy: the one place that says what the tower's obstacle
penalty is (RSS 2011, Sec. V-C: one Gaussian per tower block, covariance (3/4 b)^2 I in units
of the block edge b, weight 1). The learner's ``Cost`` is built from ``penalties``; the 3-D
view, the report's Fig. 5b and the API's per-step costs evaluate ``cost_at``, which needs
neither jax nor the learner (the web process loads neither)."""

from __future__ import annotations

import numpy as np

WIDTHS = (0.25, 0.5, 1.0, 2.0)  # the saturating terms' widths, in block edges (b/4 .. 2b)
PENALTY_STD = 0.75  # an obstacle's std, in block edges
PENALTY_WEIGHT = 1.0


def penalties(centres, edge: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """``(centre, covariance, weight)`` per obstacle centre, as ``learner.Cost`` takes them."""
    cov = (PENALTY_STD * edge) ** 2 * np.eye(3)
    return [(np.asarray(c, float), cov, PENALTY_WEIGHT) for c in centres]


def cost_at(points, target, edge: float, centres=()) -> np.ndarray:
    """c(x) = 1 - mean_k exp(-|x - z|^2 / (2 w_k^2)) + sum_j exp(-|x - mu_j|^2 / (2 s^2)) at
    each row of ``points`` (..., 3): the learner's cost at a point, without its expectation."""
    x = np.asarray(points, float)
    d2 = np.sum((x - np.asarray(target, float)) ** 2, -1)
    w = edge * np.asarray(WIDTHS)
    c = 1.0 - np.mean(np.exp(-d2[..., None] / (2 * w**2)), -1)
    s2 = (PENALTY_STD * edge) ** 2
    for mu in centres:
        c = c + PENALTY_WEIGHT * np.exp(-np.sum((x - np.asarray(mu, float)) ** 2, -1) / (2 * s2))
    return c
