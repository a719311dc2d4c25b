"""Frame sources, each opened from one string.

=====================================  ===================================================
``0``, ``/dev/video2``                 a camera through OpenCV (V4L2 on Linux)
``clip.avi``                           a video file (any format OpenCV's FFmpeg reads)
``shots/``, ``shots/left*.jpg``        a folder of images, or a glob, in sorted order
``board.png``                          a single image, as a one-frame source
``sim://?marker.kind=disc&drop=0.05``  the synthetic overhead camera (`render.py`)
=====================================  ===================================================

Every `Frame` carries a capture time (s) and a sequence number; a gap in the numbers is a
dropped frame. Cameras do not number their frames through OpenCV, so for a live source the
number is inferred from the timing of its reads (`gpibot.vision.frame_timing`), which also
finds stale frames (ones that waited in the driver's queue while the reader was held up):
those are counted and never delivered. A gap between frames longer than `stall_s` is a
stall. `FrameSource.stats` counts all four.

Time: a live camera stamps frames with ``clock()`` (`gpibot.clock.now` unless injected) when
the read returns. Files and the simulator stamp frame n with ``clock()`` if a clock is given,
and otherwise with their own media time (n / fps, or the container's timestamps), so replays
and tests are deterministic. ``sim://`` with a webcam fault (``frame_delay_s``,
``camera_buffers``, ``low_light_fps``) is a live simulated webcam (`sim_webcam.py`).
"""

from __future__ import annotations

import glob as globmod
import logging
import math
import numbers
import os
import struct
import sys
import time
import urllib.parse
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import cast

import cv2
import numpy as np

from gpibot.clock import Clock, now
from gpibot.config import ConfigError, replace_path
from gpibot.errors import GpibotError
from gpibot.vision.backends import (
    DRIVER_BUFFERS,
    SLOW_OPEN_S,
    CameraOptions,
    api,
    auto_exposure_value,
    exposure_value,
    fourcc_text,
    list_cameras,
    open_hint,
    resolve,
)
from gpibot.vision.frame_timing import ReadTiming
from gpibot.vision.render import OUT_OF_VIEW, Pose, RenderConfig, Renderer, SyntheticCamera

_log = logging.getLogger(__name__)


"""A source of time in seconds."""

PoseProvider = Callable[[float], Pose | Sequence[tuple[int, Pose]]]
"""Where the simulated robot is at time t (s): (x m, y m, theta rad) on the floor; or, for
several robots, each one's (marker id, pose), in a fixed order."""

DRIVER_STAMP_BOUND_S = 0.5
"""A V4L2 buffer stamp is used when it is at most this much before the host clock (s)."""

SLOW_RATE = 0.8
"""A live camera measured under this share of its nominal rate gets a warning."""

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")


class CameraError(GpibotError):
    """A camera or file that cannot be opened, or that does not give the requested mode."""


@dataclass(frozen=True)
class Frame:
    """One image from a source.

    `image` is (H, W, 3) uint8 BGR (or (H, W) grey from a mono camera), `t` the capture time
    (s), `index` the sequence number (gaps are dropped frames), `truth` the true robot pose
    (x m, y m, theta rad) for simulated frames, else None; `truths` every simulated robot's
    true pose, in the pose provider's order (`truth` is the first; empty for real frames).
    `t_exposure` is the true middle of the exposure (s) of a simulated webcam's frame,
    which is stamped on arrival as a real one is: for scoring against the truth only, never
    for the loop.
    """

    image: np.ndarray
    t: float
    index: int
    truth: Pose | None = None
    t_exposure: float | None = None
    truths: tuple[Pose, ...] = ()


@dataclass
class FrameStats:
    """Running counters of a source: frames delivered, frames dropped (sequence gaps), stale
    frames found and not delivered (a live camera's queued frames after a stall), stalls
    (gaps longer than the stall limit) and the longest gap between frames seen (s)."""

    delivered: int = 0
    dropped: int = 0
    stalls: int = 0
    longest_gap_s: float = 0.0
    stale: int = 0

    def __str__(self) -> str:
        return (f"{self.delivered} frames, {self.dropped} dropped, {self.stale} stale, "
                f"{self.stalls} stalls, longest gap {self.longest_gap_s * 1e3:.0f} ms")


class FrameSource(ABC):
    """A stream of `Frame`s. Subclasses implement `_next`; `read` adds the bookkeeping.

    `live`: the source delivers frames in real time by itself (a camera); the others (files,
    folders, the synthetic camera) give the next frame at once and are paced by the reader.
    A live source's `_next` stamps its frame and leaves the sequence number to `read`.
    """

    live = False
    fourcc = ""
    """The pixel format the frames come in (a camera's FOURCC, e.g. MJPG); empty if none."""

    def __init__(self, url: str, fps: float, stall_s: float | None) -> None:
        if not _positive(fps):
            raise CameraError(f"{url}: fps must be a number > 0, got {fps!r}")
        if stall_s is not None and not _positive(stall_s):
            raise CameraError(f"{url}: stall_s must be a number of seconds > 0, got {stall_s!r}")
        self.url = url
        self.fps = fps
        self.stall_s = stall_s if stall_s is not None else max(0.25, 5.0 / fps)
        self.stats = FrameStats()
        self._last: tuple[int, float] | None = None
        self._clock: Clock | None = None
        self._timing = ReadTiming(1.0 / fps)
        self._live_index = -1
        self._stale_run = 0

    @property
    def true_latency_s(self) -> float | None:
        """The median age of the delivered frames at their stamps (s), where the source knows
        it (the simulated webcam); None for every real source."""
        return None

    @property
    def measured_fps(self) -> float | None:
        """A live source's rate over its first second of fresh frames (Hz); None before."""
        return self._timing.measured_fps if self.live else None

    @property
    def period_s(self) -> float:
        """Nominal time between frames, s."""
        return 1.0 / self.fps

    def rate_report(self) -> str:
        """The rate measured over the first second against the nominal one, with a warning
        and its likely cause when under `SLOW_RATE` of it."""
        fps = self.measured_fps
        if fps is None:
            return f"{self.fps:g} fps nominal (not measured)"
        text = f"{fps:.1f} fps measured over the first second ({self.fps:g} nominal)"
        if fps < SLOW_RATE * self.fps:
            why = ("YUYV's USB bandwidth: ask for MJPG (camera.fourcc: MJPG)"
                   if self.fourcc in ("YUYV", "YUY2") else
                   "auto-exposure lengthening the exposure in dim light: more light, or "
                   "camera.auto_exposure: false with a shorter camera.exposure")
            text += f"; warning: under {SLOW_RATE:.0%} of the nominal rate, likely {why}"
        return text

    @property
    @abstractmethod
    def size(self) -> tuple[int, int]:
        """(width, height) of the frames, px."""

    @abstractmethod
    def _next(self) -> Frame | None:
        """The next frame, or None at the end of the stream."""

    def read(self) -> Frame | None:
        """The next frame, or None when a file or folder is exhausted; a live source's stale
        frames are counted and passed over."""
        frame = self._next_fresh() if self.live else self._next()
        if frame is None:
            return None
        s = self.stats
        s.delivered += 1
        if self._last is not None:
            index, t = self._last
            s.dropped += max(frame.index - index - 1, 0)
            gap = frame.t - t
            s.longest_gap_s = max(s.longest_gap_s, gap)
            if gap > self.stall_s:
                s.stalls += 1
                _log.warning("%s: no frame for %.0f ms (stall %d)", self.url, gap * 1e3,
                             s.stalls)
        self._last = (frame.index, frame.t)
        return frame

    def _next_fresh(self) -> Frame | None:
        """A live source's next frame that did not wait in a queue, numbered."""
        clock = self._clock or now
        while True:
            t_called = clock()
            frame = self._next()
            if frame is None:
                return None
            verdict = self._timing.read(t_called, clock())
            if verdict.stale:
                self.stats.stale += 1
                self._stale_run += 1
                continue
            if self._stale_run:
                _log.warning("%s: %d stale frames (queued by the driver while the reader was "
                             "held up) passed over; %d so far", self.url, self._stale_run,
                             self.stats.stale)
                self._stale_run = 0
            self._live_index += verdict.step
            return replace(frame, index=self._live_index)

    @abstractmethod
    def close(self) -> None:
        """Release the device or file and end the stream. Safe to call twice."""

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.read()) is not None:
            yield frame

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        w, h = self.size
        return f"<{type(self).__name__} {self.url!r} {w}x{h} @ {self.fps:g} fps>"


def open_source(url: str, *, width: int = 352, height: int = 288, fps: float = 30.0,
                clock: Clock | None = None, poses: PoseProvider | None = None,
                stall_s: float | None = None,
                options: CameraOptions | None = None) -> FrameSource:
    """Open the frame source named by `url` (see the module docstring).

    `width`, `height` (px) and `fps` (Hz) are the mode requested from a camera and the default
    of the simulator (its URL may override them); files keep their own. `clock` stamps frames
    (see the module docstring); `poses` drives the simulated robot (default: a circle);
    `options` are a live camera's backend, format and exposure.
    """
    if not url.strip():
        raise CameraError("no frame source given (an empty URL); give a camera (0, "
                          "/dev/video0), a video, a folder, an image glob or sim://")
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value <= 0:
            raise CameraError(f"{url}: {name} must be a whole number of px > 0, got {value!r}")
    if not _positive(fps):
        raise CameraError(f"{url}: fps must be a number > 0, got {fps!r}")
    if stall_s is not None and not _positive(stall_s):
        raise CameraError(f"{url}: stall_s must be a number of seconds > 0, got {stall_s!r}")
    if url.startswith("sim://"):
        from gpibot.vision.sim_webcam import open_sim  # it builds on this module

        return open_sim(url, width=width, height=height, fps=fps, clock=clock, poses=poses,
                        stall_s=stall_s)
    if url.isdigit() or url.startswith("/dev/video"):
        return DeviceSource(url, width=width, height=height, fps=fps, clock=clock,
                            stall_s=stall_s, options=options)
    if any(ch in url for ch in "*?["):
        return ImageSource(url, sorted(globmod.glob(url)), fps=fps, clock=clock,
                           stall_s=stall_s)
    path = Path(url)
    if path.is_dir():
        files = sorted(str(p) for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        return ImageSource(url, files, fps=fps, clock=clock, stall_s=stall_s)
    if path.is_file():
        if path.suffix.lower() in IMAGE_SUFFIXES:
            return ImageSource(url, [url], fps=fps, clock=clock, stall_s=stall_s)
        return VideoFileSource(url, clock=clock, stall_s=stall_s)
    raise CameraError(f"no camera, file or folder called {url!r}; {list_cameras()}")


def _positive(value: object) -> bool:
    """Whether `value` is a finite real number > 0."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value) and float(value) > 0)


# -- live cameras --------------------------------------------------------------------------


class _CaptureSource(FrameSource):
    """A source read through one `cv2.VideoCapture` (a live camera or a video file): the
    capture, the frame size and closing, shared by both."""

    _cap: cv2.VideoCapture | None = None
    _size: tuple[int, int] = (0, 0)

    @property
    def size(self) -> tuple[int, int]:
        return self._size

    def _grab(self) -> np.ndarray | None:
        """One image from the capture; None once closed or when the read fails."""
        if self._cap is None:
            return None
        ok, image = self._cap.read()
        return image if ok and image is not None else None

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class DeviceSource(_CaptureSource):
    """A live camera through `cv2.VideoCapture` on the backend `options` name
    (`gpibot.vision.backends`), with its pixel format, exposure and buffer depth set and read
    back. Opening checks that the camera gives the requested size and, where the driver
    reports it, the frame rate.

    Stamps: on V4L2 each buffer's own timestamp (`CAP_PROP_POS_MSEC`, the monotonic clock,
    for UVC cameras at the start of the frame), when the session clock is that clock and
    the stamp agrees with it within `DRIVER_STAMP_BOUND_S`; else the host clock when the
    read returns. `stamp` says which is in use."""

    live = True
    _clock: Clock

    def __init__(self, url: str, *, width: int, height: int, fps: float,
                 clock: Clock | None = None, stall_s: float | None = None,
                 max_failures: int = 10, options: CameraOptions | None = None) -> None:
        super().__init__(url, fps, stall_s)
        options = options or CameraOptions()
        self._clock = clock or now
        self._max_failures = max_failures
        target: int | str = int(url) if url.isdigit() else url
        path = f"/dev/video{url}" if url.isdigit() else url
        if sys.platform.startswith("linux") and not Path(path).exists():
            raise CameraError(f"camera {url!r}: {path} does not exist; {list_cameras()}")
        self.backend = backend = resolve(options.backend)
        t0 = now()
        cap = cv2.VideoCapture(target, api(backend))
        self.open_s = now() - t0
        if not cap.isOpened():
            raise CameraError(f"camera {url!r} would not open with {backend} "
                              f"({open_hint(backend)}); {list_cameras()}")
        if self.open_s > SLOW_OPEN_S:
            _log.warning("camera %s took %.1f s to open with %s%s", url, self.open_s, backend,
                         "; camera.backend: dshow opens faster" if backend == "msmf" else "")
        try:
            self._configure(cap, width, height, fps, options)
        except BaseException:
            cap.release()
            raise
        ok, image = cap.read()
        got = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        got_fps = float(cap.get(cv2.CAP_PROP_FPS))
        if not ok or image is None:
            cap.release()
            raise CameraError(f"camera {url!r} opened but gave no frame "
                              f"({open_hint(backend)}); {list_cameras()}")
        if (image.shape[1], image.shape[0]) != (width, height) or \
                (got_fps > 0 and abs(got_fps - fps) > 0.5):
            cap.release()
            modes = v4l2_modes(path)
            listing = ("; it offers: " + ", ".join(modes)) if modes else ""
            raise CameraError(f"camera {url!r} will not give {width}x{height} @ {fps:g} fps: "
                              f"it gave {got[0]}x{got[1]} @ {got_fps:g} fps{listing}")
        self._cap = cap
        self._size = (width, height)
        self.stamp = "host"
        if backend == "v4l2" and _session_clock_is_monotonic():
            driver = float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1e3
            if 0 <= self._clock() - driver <= DRIVER_STAMP_BOUND_S:
                self.stamp = "driver"

    def _configure(self, cap: cv2.VideoCapture, width: int, height: int, fps: float,
                   options: CameraOptions) -> None:
        """Ask for the mode, format, buffer depth and exposure; refuse what is not kept."""
        url, backend = self.url, self.backend
        if options.fourcc:
            # V4L2 takes the format before the size.
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*options.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        cap.set(cv2.CAP_PROP_FPS, fps)
        self.fourcc = fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))
        if options.fourcc and self.fourcc != options.fourcc:
            modes = v4l2_modes(f"/dev/video{url}" if url.isdigit() else url)
            listing = ("; it offers: " + ", ".join(modes)) if modes else ""
            raise CameraError(f"camera {url!r}: camera.fourcc: it will not give "
                              f"{options.fourcc}, it gives {self.fourcc or 'no format'}"
                              f"{listing}")
        if backend == "v4l2":
            cap.set(cv2.CAP_PROP_BUFFERSIZE, DRIVER_BUFFERS)
        wanted = []
        if options.auto_exposure is not None:
            wanted.append(("camera.auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE,
                           auto_exposure_value(backend, options.auto_exposure),
                           str(options.auto_exposure).lower()))
        if options.exposure_s is not None:
            if backend == "avfoundation":
                raise CameraError(f"camera {url!r}: camera.exposure: OpenCV cannot set the "
                                  f"exposure through AVFoundation; leave it empty")
            wanted.append(("camera.exposure", cv2.CAP_PROP_EXPOSURE,
                           exposure_value(backend, options.exposure_s),
                           f"{options.exposure_s:g} s"))
        for key, prop, value, said in wanted:
            cap.set(prop, value)
            kept = float(cap.get(prop))
            if not math.isclose(kept, value, rel_tol=0.05, abs_tol=0.5):
                raise CameraError(f"camera {url!r}: {key}: the camera will not take {said} "
                                  f"({backend} value {value:g}, it reads {kept:g})")

    def _next(self) -> Frame | None:
        if self._cap is None:
            return None
        for _ in range(self._max_failures):
            image = self._grab()
            t = self._clock()
            if image is not None:
                if self.stamp == "driver":
                    t = float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) / 1e3
                return Frame(image, t, 0)
        raise CameraError(f"camera {self.url!r} stopped delivering frames "
                          f"({self._max_failures} failed reads in a row)")


def _session_clock_is_monotonic() -> bool:
    """Whether `gpibot.clock.now` (time.perf_counter) reads CLOCK_MONOTONIC, the clock V4L2
    stamps buffers with (so on Linux)."""
    info = time.get_clock_info("perf_counter").implementation
    return "CLOCK_MONOTONIC" in info and "RAW" not in info


def _ioc_rw(nr: int, size: int) -> int:
    return (3 << 30) | (size << 16) | (ord("V") << 8) | nr


_FMTDESC = struct.Struct("=II I 32s I I 3I")  # struct v4l2_fmtdesc, 64 bytes
_FRMSIZE = struct.Struct("=III 6I 2I")  # struct v4l2_frmsizeenum, 44 bytes
_VIDIOC_ENUM_FMT = _ioc_rw(2, _FMTDESC.size)
_VIDIOC_ENUM_FRAMESIZES = _ioc_rw(74, _FRMSIZE.size)
_CAPTURE = 1  # V4L2_BUF_TYPE_VIDEO_CAPTURE
_DISCRETE = 1  # V4L2_FRMSIZE_TYPE_DISCRETE


def v4l2_modes(path: str) -> list[str]:
    """Pixel formats and frame sizes a V4L2 device advertises ("MJPG 640x480", ...); empty
    when the device cannot be asked (not Linux, busy, not V4L2)."""
    modes: list[str] = []
    try:
        import fcntl  # POSIX only, and only needed here

        fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    except (ImportError, OSError):
        return modes
    try:
        for fi in range(64):
            buf = bytearray(_FMTDESC.pack(fi, _CAPTURE, 0, b"", 0, 0, 0, 0, 0))
            try:
                fcntl.ioctl(fd, _VIDIOC_ENUM_FMT, buf)
            except OSError:
                break
            fourcc = _FMTDESC.unpack(buf)[4]
            name = struct.pack("<I", fourcc).decode("ascii", "replace").strip()
            for si in range(256):
                sbuf = bytearray(_FRMSIZE.pack(si, fourcc, 0, 0, 0, 0, 0, 0, 0, 0, 0))
                try:
                    fcntl.ioctl(fd, _VIDIOC_ENUM_FRAMESIZES, sbuf)
                except OSError:
                    break
                fields = _FRMSIZE.unpack(sbuf)
                if fields[2] == _DISCRETE:
                    modes.append(f"{name} {fields[3]}x{fields[4]}")
                else:
                    modes.append(f"{name} {fields[3]}..{fields[4]}x{fields[6]}..{fields[7]}")
                    break
    finally:
        os.close(fd)
    return modes


# -- files ---------------------------------------------------------------------------------


class ImageSource(FrameSource):
    """A list of image files played as frames, in the order given, at `fps`."""

    def __init__(self, url: str, files: list[str], *, fps: float = 30.0,
                 clock: Clock | None = None, stall_s: float | None = None) -> None:
        super().__init__(url, fps, stall_s)
        if not files:
            raise CameraError(f"{url!r}: no images found (looked for "
                              f"{', '.join(IMAGE_SUFFIXES)})")
        self.files = list(files)
        self._clock = clock
        self._pos = 0
        first = cv2.imread(self.files[0], cv2.IMREAD_UNCHANGED)
        if first is None:
            raise CameraError(f"{self.files[0]}: not an image OpenCV can read")
        self._size = (first.shape[1], first.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        return self._size

    def _next(self) -> Frame | None:
        if self._pos >= len(self.files):
            return None
        path = self.files[self._pos]
        image = cv2.imread(path, cv2.IMREAD_COLOR)
        if image is None:
            raise CameraError(f"{path}: not an image OpenCV can read")
        if (image.shape[1], image.shape[0]) != self._size:
            raise CameraError(f"{path}: {image.shape[1]}x{image.shape[0]}, but "
                              f"{self.files[0]} is {self._size[0]}x{self._size[1]}; the "
                              f"frames of one source must all be the same size")
        index = self._pos
        self._pos += 1
        t = self._clock() if self._clock else index / self.fps
        return Frame(image, t, index)

    def close(self) -> None:
        self._pos = len(self.files)


class VideoFileSource(_CaptureSource):
    """A video file, frame by frame, stamped with the container's timestamps."""

    def __init__(self, url: str, *, clock: Clock | None = None,
                 stall_s: float | None = None) -> None:
        cap = cv2.VideoCapture(url)
        if not cap.isOpened():
            raise CameraError(f"{url}: not a video OpenCV can read")
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        fps = fps if _positive(fps) else 30.0  # some containers give 0 or NaN
        super().__init__(url, fps, stall_s)
        self._cap = cap
        self._clock = clock
        self._size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                      int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self.fourcc = fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))
        self.frame_count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        """Frames the container says it holds (0 if it does not say)."""

    def _next(self) -> Frame | None:
        image = self._grab()
        if image is None or self._cap is None:
            return None
        index = int(self._cap.get(cv2.CAP_PROP_POS_FRAMES)) - 1
        t = self._clock() if self._clock else float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) / 1e3
        return Frame(image, t, index)


# -- the simulator -------------------------------------------------------------------------


def circle_poses(radius_m: float = 0.3, speed_m_s: float = 0.12) -> PoseProvider:
    """A robot driving anticlockwise round a circle about the floor origin."""
    w = speed_m_s / radius_m

    def pose(t: float) -> Pose:
        a = w * t
        return (radius_m * math.cos(a), radius_m * math.sin(a), a + math.pi / 2)

    return pose


def _as_pose(pose: Pose) -> Pose:
    return (float(pose[0]), float(pose[1]), float(pose[2]))


def _nowhere(t: float) -> Pose:
    return OUT_OF_VIEW


class SimSource(FrameSource):
    """The synthetic camera as a frame source.

    Frame n is rendered at time ``clock()`` (or n / fps) with the robot at ``poses(t)``, and
    carries that pose as `Frame.truth`; with ``exposure_s`` > 0 the robot is also blurred
    along ``poses`` over an exposure centred on t. `drop` is the probability that a frame is
    lost (its sequence number is skipped), drawn from a generator seeded by the scene's seed.

    A provider that returns (marker id, pose) pairs films several robots, each carrying its
    own fiducial id: `Frame.truths` holds their poses in that order and `Frame.truth` the
    first. The provider must return the same number of robots at every time.
    """

    def __init__(self, config: RenderConfig | None = None, *, poses: PoseProvider | None = None,
                 clock: Clock | None = None, drop: float = 0.0, url: str = "sim://",
                 stall_s: float | None = None) -> None:
        self.camera: Renderer = SyntheticCamera(config)
        super().__init__(url, self.camera.config.fps, stall_s)
        if not 0.0 <= drop < 1.0:
            raise CameraError(f"{url}: drop must be in [0, 1), got {drop}")
        self._poses = poses or circle_poses()
        self._clock = clock
        self._drop = drop
        self._rng = np.random.default_rng([self.camera.config.seed, 0xD0])
        self._index = -1
        self._closed = False

    @classmethod
    def from_url(cls, url: str, *, width: int = 352, height: int = 288, fps: float = 30.0,
                 clock: Clock | None = None, poses: PoseProvider | None = None,
                 stall_s: float | None = None) -> SimSource:
        """Build from ``sim://?key=value&...``: any `RenderConfig` field by its dotted name
        (``marker.kind=disc``, ``noise_sigma=3``, ``board.cols=9``), plus ``drop`` (the
        probability of losing a frame) and ``robot=none`` (an empty floor, for floor
        calibration). An explicit `poses` provider wins over ``robot``."""
        parsed = urllib.parse.urlsplit(url)
        config = RenderConfig(width=width, height=height, fps=fps)
        drop = 0.0
        for key, value in urllib.parse.parse_qsl(parsed.query, keep_blank_values=True,
                                                 strict_parsing=False):
            if key == "robot":
                if value not in ("none", "circle"):
                    raise CameraError(f"{url}: robot: expected none or circle, got {value!r}")
                if value == "none" and poses is None:
                    poses = _nowhere
                continue
            if key == "drop":
                try:
                    drop = float(value)
                except ValueError:
                    raise CameraError(f"{url}: drop: expected a number, got {value!r}") from None
                continue
            # Errors name the item alone: a bench's sim:// URL carries its whole scene first.
            item = f"sim://?{key}={value}"
            try:
                config = replace_path(config, key, value, where=item)
            except ConfigError as exc:
                raise CameraError(str(exc)) from None
            except GpibotError as exc:
                raise CameraError(f"{item}: {key}: {exc}") from None
        try:
            return cls(config, poses=poses, clock=clock, drop=drop, url=url, stall_s=stall_s)
        except CameraError:
            raise
        except GpibotError as exc:
            raise CameraError(f"{url}: {exc}") from None

    @property
    def size(self) -> tuple[int, int]:
        return (self.camera.config.width, self.camera.config.height)

    def close(self) -> None:
        self._closed = True

    def _next(self) -> Frame | None:
        if self._closed:
            return None
        return self.shoot(self._clock() if self._clock else None)

    def shoot(self, t: float | None) -> Frame:
        """The next frame (numbered, maybe after dropped ones), exposed at time `t` (s; None:
        the media time, its number / fps)."""
        self._index += 1
        while self._drop and self._rng.random() < self._drop:
            self._index += 1
        if t is None:
            t = self._index / self.fps
        cfg = self.camera.config
        ids, poses = self._robots(t)
        paths: list[list[Pose]] = [[] for _ in poses]
        if cfg.exposure_s > 0:
            # The frame's time stamp is the middle of its exposure.
            offsets = np.linspace(-0.5, 0.5, cfg.exposure_samples) * cfg.exposure_s
            during = [self._robots(t + dt)[1] for dt in offsets]
            paths = [[step[k] for step in during] for k in range(len(poses))]
        if ids is None:  # one robot with the configured marker: the single-robot call
            shot = self.camera.render(poses[0], t, frame_index=self._index, path=paths[0])
        else:
            shot = self.camera.render(poses[0], t, frame_index=self._index, path=paths[0],
                                      marker_id=ids[0], others=poses[1:], other_ids=ids[1:],
                                      other_paths=paths[1:] if paths[0] else ())
        truths = (shot.pose, *(_as_pose(p) for p in poses[1:]))
        return Frame(shot.image, t, self._index, shot.pose, truths=truths)

    def _robots(self, t: float) -> tuple[tuple[int, ...] | None, list[Pose]]:
        """The marker ids (None: one robot carrying the configured marker) and the poses of
        the robots at time `t` (s)."""
        got = self._poses(t)
        if len(got) == 3 and all(isinstance(v, numbers.Real) for v in got):
            return None, [cast(Pose, got)]
        pairs = cast(Sequence[tuple[int, Pose]], got)
        if not pairs:
            raise CameraError(f"{self.url}: the pose provider gave no robot at t = {t:g} s")
        return tuple(int(i) for i, _ in pairs), [p for _, p in pairs]
