"""What the depth image says about the workspace: the table's plane, fitted robustly, and the
tower's blocks standing on it, as block-sized Gaussians in the camera frame. Pure numpy and
scipy on a ``Frame``; the simulated and the real camera give the same input.

1. **The table** (``table_plane``): RANSAC over a grid of depth pixels for the plane with the
   most points within ``PLANE_TOLERANCE``, among planes whose normal is within 60 degrees of the
   image's up direction (-y: the camera looks down at the table without much roll; this keeps a
   wall behind the arm from winning), then a least-squares refit on its inliers. The normal is
   turned towards the camera: it is ``up``, against gravity.
2. **Columns** (``detect_tower``): the points ``MIN_HEIGHT`` to 7 edges above the table,
   binned on an 8 mm grid (two coordinates along the table, the height) and labelled as
   connected components, so an arm link above the tower is not part of it. A column is a block
   stack (``_is_stack``) when its footprint is block-sized (its spread along both principal
   axes within 0.6-1.6 edges), it stands on the table (its lowest points within 0.3 edges of
   it) and it is about a whole number of blocks high: the arm's base is wider, the held block
   does not reach down to the table.
3. **Blocks** (``_blocks``): the number of blocks is the column's height in edges, rounded.
   Each block's side faces (its height band) are fitted, as seen from above, by the boundary
   of a square of the block's edge (centre and yaw; a robust least-squares fit): the camera
   sees one or two side faces of every block, and they fix the square. The block's centre is
   the square's centre at (k + 1/2) edges above the table. It is returned as the Gaussian of
   its volume: that centre and a uniform cube's covariance, edge^2/12 I (the cost's penalty
   keeps the paper's width, ``server/cost_field.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import least_squares

from .base import Frame

PLANE_TOLERANCE = 0.006  # m: a point belongs to the plane within this distance
MIN_HEIGHT = 0.006  # m above the table: below it, a point is table
CELL = 0.008  # m: the 3-D grid the points above the table are grouped on


@dataclass(frozen=True)
class Plane:
    """Points p with ``normal @ p + offset == 0``; ``normal`` points up, towards the camera."""

    normal: np.ndarray
    offset: float

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset


@dataclass(frozen=True)
class Block:
    center: np.ndarray  # camera frame (m)
    cov: np.ndarray  # (3, 3)

    def as_dict(self) -> dict[str, object]:
        return {"center": self.center.tolist(), "cov": self.cov.tolist()}


def points(frame: Frame, stride: int = 1) -> np.ndarray:
    """The frame's valid depth pixels on a grid, as camera-frame points (n, 3)."""
    z = frame.depth[::stride, ::stride]
    v, u = np.mgrid[0 : frame.depth.shape[0] : stride, 0 : frame.depth.shape[1] : stride]
    ok = np.isfinite(z) & (z > 0)
    return frame.intrinsics.deproject(u[ok], v[ok], z[ok])


def _fit(p: np.ndarray) -> tuple[np.ndarray, float]:
    c = p.mean(0)
    n = np.linalg.svd(p - c, full_matrices=False)[2][-1]
    return n, -float(n @ c)


def table_plane(frame: Frame, iterations: int = 300, seed: int = 0) -> Plane:
    """The table's plane in the depth image (RANSAC, then least squares on the inliers)."""
    p = points(frame, 3)
    if len(p) < 100:
        raise ValueError("too few depth pixels to find the table")
    rng = np.random.default_rng(seed)
    best, best_count = None, 0
    for _ in range(iterations):
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        if abs(n[1]) < 0.5:  # more than 60 degrees from the image's vertical
            continue
        count = int(np.sum(np.abs((p - a) @ n) < PLANE_TOLERANCE))
        if count > best_count:
            best, best_count = (n, -float(n @ a)), count
    if best is None:
        raise ValueError("no plane facing the camera's up direction: is the table in view?")
    n, d = best
    inliers = p[np.abs(p @ n + d) < PLANE_TOLERANCE]
    n, d = _fit(inliers)
    if d < 0:  # the camera (the origin) is above the table: height(0) = d > 0
        n, d = -n, -d
    return Plane(n, d)


def _basis(up: np.ndarray) -> np.ndarray:
    """Two unit vectors spanning the plane orthogonal to ``up`` (2, 3)."""
    a = np.cross(up, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(up, a)])


def detect_tower(
    frame: Frame, edge: float, plane: Plane | None = None, held: np.ndarray | None = None
) -> list[Block]:
    """The blocks standing on the table in ``frame``, bottom to top per stack. ``held``: the
    held block's centre (camera frame, the tracker's), whose points within one edge of it are
    left out: in setup 2 the block starts just above the table, where it would pass for a
    block standing on it."""
    plane = plane or table_plane(frame)
    p = points(frame, 1)
    h = plane.height(p)
    keep = (h > MIN_HEIGHT) & (h < 7 * edge)
    if held is not None:
        keep &= np.linalg.norm(p - np.asarray(held, float), axis=1) > edge
    p, h = p[keep], h[keep]
    if not len(p):
        return []
    flat = p @ _basis(plane.normal).T  # (n, 2) on the table
    q = np.column_stack([flat, h])
    cells = np.floor((q - q.min(0)) / CELL).astype(int)
    grid = np.zeros(cells.max(0) + 1, bool)
    grid[tuple(cells.T)] = True
    labels, count = ndimage.label(grid, structure=np.ones((3, 3, 3)))
    of_point = labels[tuple(cells.T)]
    blocks: list[Block] = []
    for k in range(1, count + 1):
        mine = of_point == k
        if mine.sum() >= 20 and _is_stack(flat[mine], h[mine], edge):
            blocks += _blocks(p[mine], flat[mine], h[mine], plane, edge)
    return blocks


def _is_stack(flat: np.ndarray, h: np.ndarray, edge: float) -> bool:
    """A block-sized footprint, standing on the table, about a whole number of blocks high."""
    spread = np.sqrt(np.linalg.eigvalsh(np.cov(flat.T))) * np.sqrt(12)  # a uniform width
    top = np.quantile(h, 0.98) / edge
    return bool(
        0.6 * edge <= spread.min()
        and spread.max() <= 1.6 * edge
        and np.quantile(h, 0.01) < 0.3 * edge
        and top > 0.75
        and abs(top - round(top)) < 0.25
    )


def _square_residuals(params: np.ndarray, q: np.ndarray, half: float) -> np.ndarray:
    """Signed distances of 2-D points to the boundary of a square (centre, angle, half side)."""
    cx, cy, theta = params
    c, s = np.cos(theta), np.sin(theta)
    d = q - (cx, cy)
    local = np.abs(np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]))
    return np.max(local, 1) - half


def _fit_square(q: np.ndarray, edge: float, away: np.ndarray) -> np.ndarray:
    """The centre of the square of side ``edge`` whose boundary the side-face points ``q``
    (n, 2) lie on; ``away``: the horizontal direction away from the camera (the centre is
    behind the visible faces)."""
    start = q.mean(0) + 0.35 * edge * away
    fits = [
        least_squares(
            _square_residuals, [*start, theta], args=(q, edge / 2), loss="soft_l1", f_scale=0.002
        )
        for theta in np.deg2rad([-30.0, 0.0, 30.0])
    ]
    return min(fits, key=lambda f: f.cost).x[:2]


def _blocks(
    p: np.ndarray, flat: np.ndarray, h: np.ndarray, plane: Plane, edge: float
) -> list[Block]:
    """One block per edge of the column's height, each centred where its side faces say."""
    n = max(1, int(round(np.quantile(h, 0.98) / edge)))
    basis = _basis(plane.normal)
    away = p.mean(0) @ basis.T  # along the table, from the camera (the origin) to the column
    away = away / np.linalg.norm(away)
    out = []
    for k in range(n):
        band = (h > (k + 0.1) * edge) & (h < (k + 0.9) * edge)
        if band.sum() < 10:
            continue
        xy = _fit_square(flat[band], edge, away)
        foot = xy @ basis - plane.offset * plane.normal  # the point of the table under xy
        out.append(Block(foot + (k + 0.5) * edge * plane.normal, edge**2 / 12 * np.eye(3)))
    return out
