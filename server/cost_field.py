"""The task's cost, pointwise and in numpy: the one place that says what the tower's obstacle
penalties are. The learner's ``Cost`` is built from ``penalties``; the 3-D view, the report's
Fig. 5b and the API's per-step costs evaluate ``cost_at``, which needs neither jax nor the
learner (the web process loads neither).

Two shapes (``EpisodeSettings.tower_penalty``), every penalty an isotropic Gaussian of weight 1
(RSS 2011 Eq. 14, nu_j = 1):

- ``"centres"``, the paper's (Sec. V-C): one per tower block, on its centre, covariance
  (3/4 b)^2 I in units of the block edge b. It cannot rank a contact above the placement: the
  target is one edge above the top block's centre, and a held block touching the top block
  has its centre at least one edge from it (a face, an edge or a corner apart), so the top
  block's penalty there is at most the target's, exp(-1/2 (4/3)^2) = 0.41; the side grazes that
  the setup-2 runs count cost 0.14-0.18 (docs/reproduction.md).
- ``"rim"``: the lower blocks' as the paper's, and for the top block ``RIM_POINTS`` Gaussians
  of std ``RIM_STD`` b on a circle around its axis where the held block's centre is when it or
  a finger touches the top block from the side: ``RIM_RADIUS`` b out (a held block's face is
  one edge out, its corner 1.41, a finger 0.2 more) and ``RIM_HEIGHT`` b above the top block's
  centre (the side contacts' band is 0 to 1 b; the target is at 1 b). The target pays 0.40
  there, about the paper's 0.41, and a graze 1.2-1.3. "Up" is the target's direction from the
  top block's centre, which every session stores (the target is measured on the top face).
"""

from __future__ import annotations

import numpy as np

WIDTHS = (0.25, 0.5, 1.0, 2.0)  # the saturating terms' widths, in block edges (b/4 .. 2b)
PENALTY_STD = 0.75  # an obstacle's std, in block edges
PENALTY_WEIGHT = 1.0
RIM_POINTS, RIM_RADIUS, RIM_HEIGHT, RIM_STD = 8, 1.2, 0.75, 0.5  # in block edges
SHAPES = ("centres", "rim")

Penalty = tuple[np.ndarray, np.ndarray, float]  # (centre, covariance, weight), as learner.Cost


def _rim(top: np.ndarray, target: np.ndarray, edge: float) -> list[np.ndarray]:
    """The rim's centres around the top block's centre ``top``, "up" towards ``target``."""
    up = target - top
    up = up / np.linalg.norm(up)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    angles = 2 * np.pi * np.arange(RIM_POINTS) / RIM_POINTS
    ring = np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2
    return list(top + edge * (RIM_HEIGHT * up + RIM_RADIUS * ring))


def penalty_spots(centres, edge: float, shape: str = "centres", target=None):
    """``(centre, std)`` of each Gaussian penalty for the tower blocks at ``centres``, in the
    frame of ``centres`` and ``target``. The rim's top block is the one nearest the target
    (the target rests on it), in whatever order the centres come (an operator lists them)."""
    centres = [np.asarray(c, float) for c in centres]
    if shape not in SHAPES:
        raise ValueError(f"tower penalty shape {shape!r}: one of {SHAPES}")
    if shape == "centres" or not centres:
        return [(c, PENALTY_STD * edge) for c in centres]
    if target is None:
        raise ValueError("the rim penalty needs the target, which says where up is")
    target = np.asarray(target, float)
    top = int(np.argmin([np.linalg.norm(c - target) for c in centres]))
    rim = [(p, RIM_STD * edge) for p in _rim(centres[top], target, edge)]
    return [(c, PENALTY_STD * edge) for j, c in enumerate(centres) if j != top] + rim


def penalties(centres, edge: float, shape: str = "centres", target=None) -> list[Penalty]:
    """``(centre, covariance, weight)`` per Gaussian penalty, as ``learner.Cost`` takes them."""
    return [
        (c, s**2 * np.eye(len(c)), PENALTY_WEIGHT)
        for c, s in penalty_spots(centres, edge, shape, target)
    ]


def cost_at(points, target, edge: float, centres=(), shape: str = "centres") -> np.ndarray:
    """c(x) = 1 - mean_k exp(-|x - z|^2 / (2 w_k^2)) + sum_j exp(-|x - mu_j|^2 / (2 s_j^2)) at
    each row of ``points`` (..., 3): the learner's cost at a point, without its expectation."""
    x = np.asarray(points, float)
    d2 = np.sum((x - np.asarray(target, float)) ** 2, -1)
    w = edge * np.asarray(WIDTHS)
    c = 1.0 - np.mean(np.exp(-d2[..., None] / (2 * w**2)), -1)
    for mu, s in penalty_spots(centres, edge, shape, target):
        c = c + PENALTY_WEIGHT * np.exp(-np.sum((x - mu) ** 2, -1) / (2 * s**2))
    return c
