"""The simulated Kinect-like RGB-D camera: MuJoCo's offscreen renderer (EGL, or osmesa where
MUJOCO_GL says so) plus the sensor's imperfections.

Depth: z-depth in metres with noise ``sigma_z = k z^2`` that is correlated over patches of
pixels (structured light matches blocks of pixels), quantised in disparity (steps of
``z^2 subpixel / (focal baseline)``: about 1 cm at 2 m), invalid (0) outside the measurable
range, at random pixels and in the shadows of depth discontinuities. Colour: sensor noise
(uniform, ``rgb_noise`` std).
Timing: exposures on a jittered 30 Hz schedule, delivered after a latency (SimWorld keeps the
schedule); ``latest`` renders the newest delivered exposure once and never waits.
"""

from __future__ import annotations

import os

import cv2
import mujoco
import numpy as np

from ..base import Camera, DriverError, Frame, Intrinsics
from ..config import CameraSettings
from .world import SimWorld


def intrinsics_of(cam: CameraSettings) -> Intrinsics:
    # MuJoCo's principal point is the image centre; pixel indices put it at (W-1)/2, (H-1)/2.
    return Intrinsics(
        cam.width, cam.height, cam.focal, cam.focal, (cam.width - 1) / 2, (cam.height - 1) / 2
    )


def degrade_depth(z: np.ndarray, cam: CameraSettings, rng: np.random.Generator) -> np.ndarray:
    """The sensor's depth from the true z-depth (float32, 0 = no measurement)."""
    H, W = z.shape
    p = cam.noise_patch
    coarse = rng.standard_normal((-(-H // p), -(-W // p))).astype(np.float32)
    field = np.repeat(np.repeat(coarse, p, 0), p, 1)[:H, :W]
    noisy = z + np.float32(cam.depth_noise) * z * z * field
    fb = np.float32(cam.focal * cam.baseline)
    step = np.float32(cam.subpixel)
    disparity = np.maximum(np.round(fb / np.maximum(noisy, 1e-3) / step), 1.0) * step
    out = fb / disparity
    invalid = (z < cam.min_depth) | (z > cam.max_depth) | (rng.random(z.shape) < cam.dropout)
    # Shadows: the projector does not see behind a depth edge.
    edge = np.abs(cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3)) > 0.4
    invalid |= edge & (rng.random(z.shape) < 0.6)
    out[invalid] = 0.0
    return out


def degrade_rgb(rgb: np.ndarray, cam: CameraSettings, rng: np.random.Generator) -> np.ndarray:
    """Colour noise: uniform integers with the std ``rgb_noise`` (drawing 1e6 Gaussians per
    frame would cost more than rendering it)."""
    k = max(1, int(round((np.sqrt(1 + 12 * cam.rgb_noise**2) - 1) / 2)))  # k(k+1)/3 = std^2
    noise = rng.integers(-k, k + 1, rgb.shape, dtype=np.int16)
    return np.clip(rgb.astype(np.int16) + noise, 0, 255).astype(np.uint8)


class SimCamera(Camera):
    """The camera of a SimWorld. Renders on the thread that calls ``connect``."""

    def __init__(self, world: SimWorld):
        super().__init__()
        self.world = world
        self.settings = world.settings.camera
        self._intrinsics = intrinsics_of(self.settings)
        self._cache: Frame | None = None
        self.rng = np.random.default_rng(world.rng.integers(2**63))

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def _connect(self) -> None:
        m, cam = self.world.model, self.settings
        self._scratch = mujoco.MjData(m)
        try:
            self._rgb = mujoco.Renderer(m, cam.height, cam.width)
            self._depth = mujoco.Renderer(m, cam.height, cam.width)
        except Exception as e:  # no GL context: say what to do
            raise DriverError(
                f"offscreen rendering failed with MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL')!r} ({e}); install EGL/Mesa "
                "(make system-deps) or set MUJOCO_GL=osmesa"
            ) from e
        self._depth.enable_depth_rendering()
        for r in (self._rgb, self._depth):
            for flag in (
                mujoco.mjtRndFlag.mjRND_SHADOW,
                mujoco.mjtRndFlag.mjRND_REFLECTION,
                mujoco.mjtRndFlag.mjRND_SKYBOX,
            ):
                r.scene.flags[flag] = False
        while self.world.latest_capture() is None:  # start-up: wait for the first frame
            self.world.advance_to(self.world.time + 0.01)

    def _disconnect(self) -> None:
        self._rgb.close()
        self._depth.close()
        self._cache = None

    def render_state(self, qpos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free RGB and z-depth of the world in configuration ``qpos`` (default: the
        world's configuration now)."""
        self._scratch.qpos[:] = self.world.data.qpos if qpos is None else qpos
        mujoco.mj_kinematics(self.world.model, self._scratch)
        mujoco.mj_camlight(self.world.model, self._scratch)
        self._rgb.update_scene(self._scratch, "kinect")
        self._depth.update_scene(self._scratch, "kinect")
        return self._rgb.render(), self._depth.render()

    def _latest(self) -> Frame:
        cap = self.world.latest_capture()
        if cap is None:
            raise DriverError("the camera has not delivered a frame yet")
        if self._cache is not None and self._cache.index == cap.index:
            return self._cache
        rgb, z = self.render_state(cap.qpos)
        frame = Frame(
            degrade_rgb(rgb, self.settings, self.rng),
            degrade_depth(z, self.settings, self.rng),
            cap.time,
            self._intrinsics,
            cap.index,
        )
        self._cache = frame
        return frame
