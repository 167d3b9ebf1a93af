"""Cameras behind the camera contract besides the simulation's: a recorder and a replay
camera that plays recorded RGB-D frames back through the same code path (tests without a
device, and offline tracker development). The OpenNI2 and RealSense backends are still to come.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .base import Camera, Clock, DriverError, Frame, Intrinsics


def record(camera: Camera, clock: Clock, frames: int, path: str | Path,
           period: float | None = None) -> Path:
    """Record ``frames`` distinct frames from a connected camera to one ``.npz`` file."""
    K = camera.intrinsics
    period = period or 1 / 30
    rgb, depth, stamps, last = [], [], [], None
    while len(rgb) < frames:
        f = camera.latest()
        if f.index != last:
            rgb.append(f.rgb)
            depth.append(f.depth)
            stamps.append(f.timestamp)
            last = f.index
        clock.sleep_until(clock.now() + period / 2)
    path = Path(path)
    np.savez_compressed(path, rgb=np.array(rgb), depth=np.array(depth),
                        timestamps=np.array(stamps),
                        intrinsics=np.array([K.width, K.height, K.fx, K.fy, K.cx, K.cy]))
    return path


class ReplayCamera(Camera):
    """Recorded frames, delivered at their recorded pace on ``clock`` from ``connect`` on (and
    the last frame thereafter, or from the start again with ``loop``)."""

    def __init__(self, path: str | Path, clock: Clock, loop: bool = True):
        super().__init__()
        self.path, self.clock, self.loop = Path(path), clock, loop
        with np.load(self.path) as z:
            self._rgb, self._depth = z["rgb"], z["depth"]
            self._t = z["timestamps"] - z["timestamps"][0]
            w, h, fx, fy, cx, cy = z["intrinsics"]
        self._K = Intrinsics(int(w), int(h), float(fx), float(fy), float(cx), float(cy))
        self._span = float(self._t[-1] + (self._t[-1] - self._t[0]) / max(len(self._t) - 1, 1))

    @property
    def intrinsics(self) -> Intrinsics:
        return self._K

    def _connect(self) -> None:
        if len(self._t) == 0:
            raise DriverError(f"{self.path} holds no frames")
        self._t0 = self.clock.now()

    def _disconnect(self) -> None:
        pass

    def _latest(self) -> Frame:
        elapsed = self.clock.now() - self._t0
        lap, within = (divmod(elapsed, self._span) if self.loop and self._span > 0
                       else (0, elapsed))
        i = int(np.searchsorted(self._t, within, side="right") - 1)
        i = max(0, min(i, len(self._t) - 1))
        index = int(lap) * len(self._t) + i
        return Frame(self._rgb[i], self._depth[i], self._t0 + lap * self._span + self._t[i],
                     self._K, index)
