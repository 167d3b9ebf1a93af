"""The task's cost, pointwise and in numpy: the one place that says what the tower's obstacle
penalties are. The learner's ``Cost`` is built from ``penalties``; the 3-D view, the report's
Fig. 5b and the API's per-step costs evaluate ``cost_at``, which needs neither jax nor the
learner (the web process loads neither).

Three shapes (``EpisodeSettings.tower_penalty``), every penalty a Gaussian of weight 1 (RSS 2011
Eq. 14, nu_j = 1):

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
- ``"solid"``: the rim, and the top block's inside, where the held block's centre is when the
  two overlap: ``CORE_POINTS`` + 1 flat Gaussians (std ``CORE_STD`` b across, ``CORE_HEIGHT_STD``
  b along up) on the axis and a circle ``CORE_RADIUS`` b around it, in layers ``CORE_LAYERS`` b
  above the top block's centre. The rim prices the first touch from the side, the core a move
  that cuts through the block (at 2 Hz a move from beside the tower to its top can, and its
  path points, ``EpisodeSettings.path_points``, lie inside). Where the two blocks overlap
  (centres less than an edge apart across, 3 cm along up) it charges 2.0 (median; 95% of
  them at least 1.0; the rim alone 0.33), at the target 0.035 more than the rim, 5 mm below
  it 0.2 more (a placement pressed into the foam).
"""

from __future__ import annotations

import numpy as np

WIDTHS = (0.25, 0.5, 1.0, 2.0)  # the saturating terms' widths, in block edges (b/4 .. 2b)
PENALTY_STD = 0.75  # an obstacle's std, in block edges
PENALTY_WEIGHT = 1.0
RIM_POINTS, RIM_RADIUS, RIM_HEIGHT, RIM_STD = 8, 1.2, 0.75, 0.5  # in block edges
CORE_LAYERS, CORE_POINTS, CORE_RADIUS = (-0.5, 0.0, 0.5), 8, 0.9  # in block edges
CORE_STD, CORE_HEIGHT_STD = 0.45, 0.175  # in block edges
SHAPES = ("centres", "rim", "solid")

Penalty = tuple[np.ndarray, np.ndarray, float]  # (centre, covariance, weight), as learner.Cost
Spot = tuple[np.ndarray, np.ndarray]  # (centre, covariance)


def _ring(up: np.ndarray, n: int) -> np.ndarray:
    """n unit vectors (n, 3) evenly around the axis ``up`` (a unit vector)."""
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    angles = 2 * np.pi * np.arange(n) / n
    return np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2


def _rim(top: np.ndarray, up: np.ndarray, edge: float) -> list[Spot]:
    """The rim's Gaussians around the top block's centre ``top``."""
    cov = (RIM_STD * edge) ** 2 * np.eye(3)
    ring = top + edge * (RIM_HEIGHT * up + RIM_RADIUS * _ring(up, RIM_POINTS))
    return [(c, cov) for c in ring]


def _core(top: np.ndarray, up: np.ndarray, edge: float) -> list[Spot]:
    """The flat Gaussians that fill the top block's inside."""
    across, along = (CORE_STD * edge) ** 2, (CORE_HEIGHT_STD * edge) ** 2
    cov = across * np.eye(3) + (along - across) * np.outer(up, up)
    plane = np.vstack([np.zeros(3), CORE_RADIUS * _ring(up, CORE_POINTS)])
    return [(top + edge * (h * up + p), cov) for h in CORE_LAYERS for p in plane]


def penalty_spots(centres, edge: float, shape: str = "centres", target=None):
    """``(centre, covariance)`` of each Gaussian penalty for the tower blocks at ``centres``,
    in the frame of ``centres`` and ``target``. The rim's top block is the one nearest the
    target (the target rests on it), in whatever order the centres come (an operator lists
    them); "up" is the target's direction from it."""
    centres = [np.asarray(c, float) for c in centres]
    if shape not in SHAPES:
        raise ValueError(f"tower penalty shape {shape!r}: one of {SHAPES}")
    paper = (PENALTY_STD * edge) ** 2 * np.eye(len(centres[0])) if centres else None
    if shape == "centres" or not centres:
        return [(c, paper) for c in centres]
    if target is None:
        raise ValueError(f"the {shape} penalty needs the target, which says where up is")
    target = np.asarray(target, float)
    top = int(np.argmin([np.linalg.norm(c - target) for c in centres]))
    up = (target - centres[top]) / np.linalg.norm(target - centres[top])
    spots = _rim(centres[top], up, edge)
    if shape == "solid":
        spots += _core(centres[top], up, edge)
    return [(c, paper) for j, c in enumerate(centres) if j != top] + spots


def penalties(centres, edge: float, shape: str = "centres", target=None) -> list[Penalty]:
    """``(centre, covariance, weight)`` per Gaussian penalty, as ``learner.Cost`` takes them."""
    return [(c, cov, PENALTY_WEIGHT) for c, cov in penalty_spots(centres, edge, shape, target)]


def cost_at(points, target, edge: float, centres=(), shape: str = "centres") -> np.ndarray:
    """c(x) = 1 - mean_k exp(-|x - z|^2 / (2 w_k^2)) + sum_j exp(-|x - mu_j|^2 / (2 s_j^2)) at
    each row of ``points`` (..., 3): the learner's cost at a point, without its expectation."""
    x = np.asarray(points, float)
    d2 = np.sum((x - np.asarray(target, float)) ** 2, -1)
    w = edge * np.asarray(WIDTHS)
    c = 1.0 - np.mean(np.exp(-d2[..., None] / (2 * w**2)), -1)
    for mu, cov in penalty_spots(centres, edge, shape, target):
        d = x - mu
        q = np.einsum("...i,ij,...j->...", d, np.linalg.inv(cov), d)
        c = c + PENALTY_WEIGHT * np.exp(-q / 2)
    return c
