"""Cameras behind the camera contract besides the simulation's.

- ``RealSenseCamera`` (Intel RealSense, ``pyrealsense2``) and ``OpenNI2Camera`` (PrimeSense,
  Kinect, Xtion: the ``openni`` package with the system's libOpenNI2): depth registered to the
  colour image, metric depth in metres, the colour camera's intrinsics from the device. A grab
  thread keeps the newest frame, so ``latest`` never waits. Both are optional extras
  (``pip install pilco-lab[realsense]`` / ``[openni]``).
- ``record`` and ``ReplayCamera``: recorded RGB-D frames played back through the camera
  contract (tests without a device, and offline tracker development).
- ``open_camera(spec)``: ``"realsense"``, ``"realsense:<serial>"``, ``"openni"``,
  ``"openni:<uri or .oni file>"`` or ``"replay:<frames.npz>"``.

A frame's timestamp is its arrival on the host's monotonic clock (the driver's clock), not the
device's own time base, so the episode loop compares it with its command times directly.
"""

from __future__ import annotations

import math
import threading
from abc import abstractmethod
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from typing_extensions import Buffer

from .base import Camera, Clock, DriverError, Frame, Intrinsics, WallClock


def record(
    camera: Camera, clock: Clock, frames: int, path: str | Path, period: float | None = None
) -> Path:
    """Record ``frames`` distinct frames from a connected camera to one ``.npz`` file."""
    K = camera.intrinsics
    period = period or 1 / 30
    rgb: list[np.ndarray] = []
    depth: list[np.ndarray] = []
    stamps: list[float] = []
    last = None
    while len(rgb) < frames:
        f = camera.latest()
        if f.index != last:
            rgb.append(f.rgb)
            depth.append(f.depth)
            stamps.append(f.timestamp)
            last = f.index
        clock.sleep_until(clock.now() + period / 2)
    path = Path(path)
    np.savez_compressed(
        path,
        rgb=np.array(rgb),
        depth=np.array(depth),
        timestamps=np.array(stamps),
        intrinsics=np.array([K.width, K.height, K.fx, K.fy, K.cx, K.cy]),
    )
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
        lap, within = divmod(elapsed, self._span) if self.loop and self._span > 0 else (0, elapsed)
        i = int(np.searchsorted(self._t, within, side="right") - 1)
        i = max(0, min(i, len(self._t) - 1))
        index = int(lap) * len(self._t) + i
        return Frame(
            self._rgb[i], self._depth[i], self._t0 + lap * self._span + self._t[i], self._K, index
        )


class StreamingCamera(Camera):
    """Base of device cameras: ``_start`` opens the device, ``_grab`` blocks for the next
    (rgb, depth in metres) pair; a daemon thread keeps the newest as a ``Frame``."""

    first_frame_timeout = 5.0

    def __init__(self, clock: Clock | None = None):
        super().__init__()
        self.clock = clock or WallClock()
        self._K: Intrinsics | None = None
        self._frame: Frame | None = None
        self._error: Exception | None = None
        self._running = False
        self._got = threading.Event()

    @property
    def intrinsics(self) -> Intrinsics:
        if self._K is None:
            raise DriverError("the camera is not connected")
        return self._K

    def _connect(self) -> None:
        self._K = self._start()
        self._running, self._index = True, 0
        self._thread = threading.Thread(target=self._loop, daemon=True, name=type(self).__name__)
        self._thread.start()
        if not self._got.wait(self.first_frame_timeout):
            self._disconnect()
            raise DriverError(
                f"{type(self).__name__}: no frame within "
                f"{self.first_frame_timeout:.0f} s ({self._error or 'no error'})"
            )

    def _loop(self) -> None:
        K = self.intrinsics  # set by _connect before the thread starts
        while self._running:
            try:
                rgb, depth = self._grab()
            except Exception as e:  # reported by latest(); the thread goes on trying
                self._error = e
                continue
            self._index += 1
            self._frame = Frame(rgb, depth, self.clock.now(), K, self._index)
            self._got.set()

    def _disconnect(self) -> None:
        self._running = False
        if getattr(self, "_thread", None) is not None:
            self._thread.join(timeout=2.0)
        self._stop()

    def _latest(self) -> Frame:
        if self._frame is None:
            raise DriverError(f"{type(self).__name__}: no frame yet ({self._error})")
        return self._frame

    @abstractmethod
    def _start(self) -> Intrinsics:
        """Open the device and start its streams; the colour stream's intrinsics."""

    @abstractmethod
    def _grab(self) -> tuple[np.ndarray, np.ndarray]:
        """The next RGB (uint8) and depth (float32 metres) pair; blocks until it comes."""

    @abstractmethod
    def _stop(self) -> None: ...


class RealSenseCamera(StreamingCamera):
    """An Intel RealSense (D400/D500) through ``pyrealsense2``: depth aligned to colour by
    librealsense's ``align``, scaled by the device's depth units; the colour stream's
    intrinsics (distortion is ignored, as the tracker's pinhole model does).

    ``device`` is for devices a pipeline cannot open, such as librealsense's software device
    in the tests: its depth and colour sensors stream into a syncer instead, and every frame
    then takes the same path (align, scale, convert) as a pipeline's.
    """

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        serial: str | None = None,
        device: Any = None,  # a pyrealsense2 device (untyped)
        clock: Clock | None = None,
    ):
        super().__init__(clock)
        self.width, self.height, self.fps, self.serial, self.device = (
            width,
            height,
            fps,
            serial,
            device,
        )

    def _start(self) -> Intrinsics:
        try:
            import pyrealsense2 as rs
        except ImportError as e:
            raise DriverError(
                "the RealSense camera needs pyrealsense2: pip install 'pilco-lab[realsense]'"
            ) from e
        self._align = rs.align(rs.stream.color)
        if self.device is None:
            # the pipeline waits 15 s for a device that is not there; the context answers at once
            serials = [d.get_info(rs.camera_info.serial_number) for d in rs.context().devices]
            if not serials or (self.serial and self.serial not in serials):
                which = f"serial {self.serial}" if self.serial else "any"
                raise DriverError(f"no RealSense camera connected ({which}; found {serials})")
            cfg = rs.config()
            if self.serial:
                cfg.enable_device(self.serial)
            cfg.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
            cfg.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)
            self._pipe = rs.pipeline()
            try:
                profile = self._pipe.start(cfg)
            except RuntimeError as e:
                raise DriverError(f"cannot start the RealSense camera: {e}") from e
            device, self._wait = profile.get_device(), self._pipe.wait_for_frames
            color = profile.get_stream(rs.stream.color)
        else:
            device, self._pipe = self.device, None
            self._sync, self._sensors, opened = rs.syncer(), [], []
            for sensor in device.query_sensors():
                wanted = [
                    p
                    for p in sensor.get_stream_profiles()
                    if p.stream_type() in (rs.stream.depth, rs.stream.color)
                ]
                sensor.open(wanted)
                sensor.start(self._sync)
                self._sensors.append(sensor)
                opened += wanted
            color = next(p for p in opened if p.stream_type() == rs.stream.color)
            self._wait = self._synced
        self._scale = device.first_depth_sensor().get_depth_scale()
        k = color.as_video_stream_profile().get_intrinsics()
        return Intrinsics(k.width, k.height, k.fx, k.fy, k.ppx, k.ppy)

    def _synced(self, timeout_ms: int = 1000) -> Any:
        frames = self._sync.wait_for_frames(timeout_ms)
        while frames.size() < 2:  # the syncer hands out a lone frame until it has a pair
            frames = self._sync.wait_for_frames(timeout_ms)
        return frames

    def _grab(self) -> tuple[np.ndarray, np.ndarray]:
        aligned = self._align.process(self._wait(1000))
        depth, color = aligned.get_depth_frame(), aligned.get_color_frame()
        if not depth or not color:
            raise DriverError("RealSense frameset without depth or colour")
        z = np.asanyarray(depth.get_data()).astype(np.float32) * np.float32(self._scale)
        return np.array(np.asanyarray(color.get_data()), np.uint8), z

    def _stop(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()
        for sensor in getattr(self, "_sensors", []):
            sensor.stop()
            sensor.close()
        self._sensors = []


def fov_intrinsics(width: int, height: int, hfov: float, vfov: float) -> Intrinsics:
    """The pinhole model of a camera known by its fields of view (radians), as OpenNI2
    reports them: the principal point at the image centre."""
    return Intrinsics(
        width,
        height,
        width / (2 * math.tan(hfov / 2)),
        height / (2 * math.tan(vfov / 2)),
        (width - 1) / 2,
        (height - 1) / 2,
    )


def openni_depth_m(buffer: Buffer, width: int, height: int, millimetres: bool = True) -> np.ndarray:
    """An OpenNI2 depth buffer (uint16, 1 mm or 100 um units) as metres, 0 where unknown."""
    z = np.frombuffer(memoryview(buffer), np.uint16, width * height).reshape(height, width)
    return z.astype(np.float32) * np.float32(1e-3 if millimetres else 1e-4)


class OpenNI2Camera(StreamingCamera):
    """A PrimeSense-type camera (Kinect for Xbox 360, Xtion, Carmine) through OpenNI2: depth
    registered to colour by the device (``IMAGE_REGISTRATION_DEPTH_TO_COLOR``) and frame-synced,
    1 mm depth units, intrinsics from the colour stream's fields of view. ``uri`` may be a
    device URI or a recorded ``.oni`` file, which OpenNI2 plays back as a device."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        uri: str | None = None,
        library_dir: str | None = None,
        clock: Clock | None = None,
    ):
        super().__init__(clock)
        self.width, self.height, self.fps = width, height, fps
        self.uri, self.library_dir = uri, library_dir

    def _start(self) -> Intrinsics:
        try:
            from openni import openni2
        except ImportError as e:
            raise DriverError(
                "the OpenNI2 camera needs the openni package and libOpenNI2: "
                "pip install 'pilco-lab[openni]'; apt install libopenni2-0"
            ) from e
        try:
            openni2.initialize(self.library_dir)
            dev = (
                openni2.Device.open_file(self.uri.encode())
                if self.uri and self.uri.endswith(".oni")
                else openni2.Device.open_any()
                if not self.uri
                else openni2.Device(self.uri)
            )
            depth, color = dev.create_depth_stream(), dev.create_color_stream()
            depth.set_video_mode(
                openni2.VideoMode(
                    pixelFormat=openni2.PIXEL_FORMAT_DEPTH_1_MM,
                    resolutionX=self.width,
                    resolutionY=self.height,
                    fps=self.fps,
                )
            )
            color.set_video_mode(
                openni2.VideoMode(
                    pixelFormat=openni2.PIXEL_FORMAT_RGB888,
                    resolutionX=self.width,
                    resolutionY=self.height,
                    fps=self.fps,
                )
            )
            dev.set_image_registration_mode(openni2.IMAGE_REGISTRATION_DEPTH_TO_COLOR)
            dev.set_depth_color_sync_enabled(True)
            depth.start()
            color.start()
        except Exception as e:  # openni2.OpenNIError, InitializationError
            raise DriverError(f"cannot open the OpenNI2 camera {self.uri or ''}: {e}") from e
        self._dev, self._depth, self._color = dev, depth, color
        return fov_intrinsics(
            self.width, self.height, color.get_horizontal_fov(), color.get_vertical_fov()
        )

    def _grab(self) -> tuple[np.ndarray, np.ndarray]:
        d, c = self._depth.read_frame(), self._color.read_frame()
        z = openni_depth_m(d.get_buffer_as_uint16(), d.width, d.height)
        rgb = np.frombuffer(c.get_buffer_as_uint8(), np.uint8, c.width * c.height * 3).reshape(
            c.height, c.width, 3
        )
        return rgb.copy(), z

    def _stop(self) -> None:
        for stream in (getattr(self, "_depth", None), getattr(self, "_color", None)):
            if stream is not None:
                stream.stop()
        if getattr(self, "_dev", None) is not None:
            self._dev.close()
            self._dev = None


def open_camera(spec: str, clock: Clock | None = None) -> Camera:
    """A camera from its command-line spelling (see the module's docstring)."""
    kind, _, arg = spec.partition(":")
    if kind == "realsense":
        return RealSenseCamera(serial=arg or None, clock=clock)
    if kind == "openni":
        return OpenNI2Camera(uri=arg or None, clock=clock)
    if kind == "replay" and arg:
        return ReplayCamera(arg, clock or WallClock())
    raise ValueError(
        f"unknown camera {spec!r}: realsense[:serial], openni[:uri or file.oni] "
        "or replay:<frames.npz>"
    )
