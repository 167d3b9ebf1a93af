"""Click-seeded block tracker: colour region growing (OpenCV), depth deprojection, and
frame-to-frame tracking that says when it has lost the block.

Seeding: ``floodFill`` from the clicked pixel in HSV colour (tight in hue, which shading
does not change, loose in brightness) gives the block's visible region;
its depth pixels (outliers beyond one edge from the median dropped, which removes the
background at the silhouette) are deprojected through the intrinsics. The block centre
lies on the ray through the middle of the region's extents (a cube's silhouette is centrally
symmetric about the centre's image, and the gripper's thin fingers do not move its extents),
``surface_offset * edge / 2`` beyond the distance of the visible surface's centroid: for a
cube, that centroid (pixel-weighted) lies ``edge / 2 / sum_i cos(theta_i)`` in front of the
centre (the sum over the visible faces of the cosines between their normals and the ray;
about 1.55 seen from 20 degrees above). The state is that centre in the camera frame (x right,
y down, z forward; metres).

Tracking: the seed region's colour range (HSV percentiles plus margins) is matched in a window
around the last position, or in the whole image where the block is not there or the window's
edge cuts its region (a block that moved further than the window since the last frame);
matches are grouped across the gaps the fingers leave, and the group scored best by size and
closeness to the last position is the block. Too few pixels (a mostly hidden block, whose
position would be biased), no depth, a region far larger than a block or an implausible jump
all return a lost observation with the reason: never a silently wrong position.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

import cv2
import numpy as np

from .base import Frame
from .config import TrackerSettings


class TrackerError(ValueError):
    """A seed click that cannot be the block (outside the image, background, no depth)."""


@dataclass(frozen=True)
class Observation:
    ok: bool
    position: np.ndarray | None  # block centre, camera frame (m); None when lost
    pixel: tuple[float, float] | None  # image position of the region's centroid
    pixels: int  # size of the region
    timestamp: float
    reason: str = ""


def _hsv(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)


Window: TypeAlias = tuple[int, int, int, int]  # x0, y0, x1, y1 (pixels, end exclusive)


def _cut(region: np.ndarray, window: Window, shape: tuple[int, ...]) -> bool:
    """Whether ``region`` (in ``window``'s pixels) touches an edge of the window that lies
    inside the image: the window cut the block's region."""
    x0, y0, x1, y1 = window
    H, W = shape[:2]
    return bool(
        (x0 > 0 and region[:, 0].any())
        or (y0 > 0 and region[0].any())
        or (x1 < W and region[:, -1].any())
        or (y1 < H and region[-1].any())
    )


class Tracker:
    def __init__(self, edge: float, settings: TrackerSettings | None = None):
        self.edge = edge
        self.settings = settings or TrackerSettings()
        self.lo: np.ndarray | None = None  # colour model: Lab range of the block
        self.hi: np.ndarray | None = None
        self.seed_pixel: tuple[int, int] | None = None
        self.last: Observation | None = None
        self.last_region: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def seeded(self) -> bool:
        return self.lo is not None

    # -- seeding -------------------------------------------------------------------------------
    def seed(self, frame: Frame, u: int, v: int) -> Observation:
        """Learn the block's colour from the region grown at pixel (u, v) and locate it."""
        H, W = frame.depth.shape
        if not (0 <= u < W and 0 <= v < H):
            raise TrackerError(f"pixel ({u}, {v}) is outside the {W} x {H} image")
        s = self.settings
        x0, y0, x1, y1 = self._window(frame, u, v, frame.depth[v, u] or 1.5, 2 * s.search)
        lab = _hsv(frame.rgb[y0:y1, x0:x1])
        mask = np.zeros((y1 - y0 + 2, x1 - x0 + 2), np.uint8)
        # Hue is the same on every face of a uniformly coloured block; brightness is not.
        tol = (s.hue_tolerance, s.saturation_tolerance, s.value_tolerance)
        cv2.floodFill(
            lab,
            mask,
            (u - x0, v - y0),
            (0, 0, 0),
            tol,
            tol,
            4 | cv2.FLOODFILL_MASK_ONLY | cv2.FLOODFILL_FIXED_RANGE | (255 << 8),
        )
        region = mask[1:-1, 1:-1] > 0
        n = int(region.sum())
        touches = region[0].any() or region[-1].any() or region[:, 0].any() or region[:, -1].any()
        depth = frame.depth[y0:y1, x0:x1][region]
        valid = depth[depth > 0]
        z = float(np.median(valid)) if len(valid) else 1.2
        face = self._block_pixels(z, frame.intrinsics.fx) ** 2
        if touches or n > s.max_size * face:
            raise TrackerError(
                f"pixel ({u}, {v}) is on the background: its colour region is "
                "far larger than a block"
            )
        if n < s.min_visible * face:
            raise TrackerError(
                f"pixel ({u}, {v}) is not on a block: its colour region has "
                f"{n} pixels, a block about {face:.0f}"
            )
        if len(valid) < s.min_depth_pixels:
            raise TrackerError(
                f"pixel ({u}, {v}) has no depth: only {len(valid)} of the "
                f"{n} pixels of its region have a depth measurement"
            )
        colours = lab[region].astype(float)
        margin = np.array([s.hue_margin, s.saturation_tolerance, s.value_tolerance])
        self.lo = np.clip(np.percentile(colours, 2, axis=0) - margin, 0, 255)
        self.lo[2] = max(self.lo[2], s.min_value)  # near-black pixels have no reliable hue
        self.hi = np.clip(np.percentile(colours, 98, axis=0) + margin, 0, 255)
        self.seed_pixel = (u, v)
        self.last = None
        obs = self._measure(frame, region, x0, y0)
        if not obs.ok:
            self.lo = self.hi = None
            raise TrackerError(f"pixel ({u}, {v}): {obs.reason}")
        self.last = obs
        return obs

    # -- tracking ------------------------------------------------------------------------------
    def track(self, frame: Frame, near: tuple[float, float] | None = None) -> Observation:
        """Find the block near its last position (or near ``near``, a pixel)."""
        if not self.seeded or self.seed_pixel is None:
            raise TrackerError("the tracker is not seeded: click the block first")
        s = self.settings
        last = self.last if self.last is not None and self.last.position is not None else None
        if near is None:
            near = last.pixel if last is not None and last.pixel is not None else self.seed_pixel
        z = float(last.position[2]) if last is not None and last.position is not None else 1.2
        window = self._window(frame, near[0], near[1], z, s.search)
        found = self._find(frame, window, near, z)
        if found is None or _cut(found, window, frame.depth.shape):
            # Not near the last position, or only the part of it the window holds (a block
            # that moved more than the window's half-size since: a truncated region reads as
            # a hidden block, or a centre pulled towards the last position): the whole image.
            H, W = frame.depth.shape
            window = (0, 0, W, H)
            found = self._find(frame, window, near, z)
        if found is None:
            return self._lost(frame, "no region of the block's colour in the image")
        obs = self._measure(frame, found, window[0], window[1])
        if obs.position is not None and last is not None and last.position is not None:
            dt = max(frame.timestamp - last.timestamp, 1e-3)
            jump = float(np.linalg.norm(obs.position - last.position))
            if jump > s.max_speed * dt + 2 * self.edge:
                return self._lost(frame, f"implausible jump of {100 * jump:.1f} cm in {dt:.2f} s")
        self.last = obs
        return obs

    def _find(
        self, frame: Frame, window: Window, near: tuple[float, float], z: float
    ) -> np.ndarray | None:
        """The block-coloured region in ``window``: colour matches are grouped across gaps
        narrower than a third of a block (the gripper's fingers split the block's image),
        and the group scored by its size and closeness to ``near`` wins."""
        x0, y0, x1, y1 = window
        assert self.lo is not None and self.hi is not None  # seeded
        mask = cv2.inRange(_hsv(frame.rgb[y0:y1, x0:x1]), self.lo, self.hi)
        size = self._block_pixels(z, frame.intrinsics.fx)
        k = max(3, int(size / 3) | 1)
        groups = cv2.dilate(mask, np.ones((k, k), np.uint8))
        count, labels, stats, centroids = cv2.connectedComponentsWithStats(groups, connectivity=8)
        best, best_score = None, 0.0
        for i in range(1, count):
            region = (labels == i) & (mask > 0)
            area = int(region.sum())
            if area < self.settings.min_pixels:
                continue
            d = np.hypot(*(centroids[i] + (x0, y0) - np.asarray(near)))
            score = area * np.exp(-d / (2 * size))
            if score > best_score:
                best, best_score = region, score
        return best

    def forget(self) -> None:
        """Drop the last position (a new trial): the next ``track`` searches at the seed."""
        self.last = None

    # -- helpers -------------------------------------------------------------------------------
    def _lost(self, frame: Frame, reason: str) -> Observation:
        obs = Observation(False, None, None, 0, frame.timestamp, reason)
        self.last = obs
        return obs

    def _block_pixels(self, z: float, f: float = 525.0) -> float:
        return f * self.edge / max(z, 0.3)

    def _window(self, frame: Frame, u: float, v: float, z: float, blocks: float) -> Window:
        H, W = frame.depth.shape
        half = int(max(24, blocks * frame.intrinsics.fx * self.edge / max(float(z), 0.3)))
        u, v = int(round(u)), int(round(v))
        return max(0, u - half), max(0, v - half), min(W, u + half + 1), min(H, v + half + 1)

    def _measure(self, frame: Frame, region: np.ndarray, x0: int, y0: int) -> Observation:
        s = self.settings
        ys, xs = np.nonzero(region)
        n = len(xs)
        if n < s.min_pixels:
            return self._lost(frame, f"the block's region has only {n} pixels")
        xs, ys = xs + x0, ys + y0
        self.last_region = (xs, ys)  # image pixels of the block's region (outlines, overlays)
        z = frame.depth[ys, xs]
        ok = z > 0
        if ok.sum() < s.min_depth_pixels:
            return self._lost(frame, f"only {int(ok.sum())} depth pixels on the block")
        med = np.median(z[ok])
        face = self._block_pixels(med, frame.intrinsics.fx) ** 2  # one face, seen frontally
        if n > s.max_size * face:
            return self._lost(frame, f"a region of {n} pixels is too large for the block")
        if n < s.min_visible * face:
            return self._lost(
                frame, f"the block is mostly hidden ({n} pixels, {100 * n / face:.0f}% of a face)"
            )
        ok &= np.abs(z - med) < self.edge
        K = frame.intrinsics
        distance = np.linalg.norm(K.deproject(xs[ok], ys[ok], z[ok]).mean(0))
        # A cube's silhouette is centrally symmetric about its centre's image: the middle of
        # the region's extents, which occlusion by the thin fingers does not move.
        u = (np.percentile(xs, 0.5) + np.percentile(xs, 99.5)) / 2
        v = (np.percentile(ys, 0.5) + np.percentile(ys, 99.5)) / 2
        ray = K.deproject(u, v, 1.0)
        ray /= np.linalg.norm(ray)
        centre = ray * (distance + s.surface_offset * self.edge / 2)
        return Observation(True, centre, (float(u), float(v)), n, frame.timestamp)
