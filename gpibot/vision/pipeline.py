"""From a frame to a measurement of the flat output: the robot's axle midpoint on the floor.

    frame -> Tracker (pixels) -> undistort -> ray onto the marker's plane -> floor metres
          -> minus the marker's offset from the axle -> Measurement

The marker sits `MarkerConfig.height_m` above the floor, so its pixels are mapped onto the
plane at that height, not onto the floor: with a camera 1.3 m up and the robot 0.5 m off
axis, a 9 cm high marker read as if on the floor would be 3.5 cm out.

A fiducial's centre is the mean of its four corners mapped onto that plane (exact for a
square under perspective and distortion, unlike the mean of the corner pixels), and its
heading is the direction from its left edge to its right edge on the plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpibot.config import ConfigError, load, load_yaml
from gpibot.errors import GpibotError
from gpibot.vision.calibration import FloorCalibration, load_floor
from gpibot.vision.camera import Frame
from gpibot.vision.geometry import plane_to_pixels
from gpibot.vision.tracker import (
    Detection,
    FrameError,
    Missing,
    Motion,
    Tracker,
    TrackerConfig,
)

_AHEAD_M = 0.01
"""How far ahead of the marker (m) its heading and scale in the image are taken."""


@dataclass(frozen=True)
class Measurement:
    """What one frame says about the robot.

    `xy_m` is the axle midpoint on the floor (m) and `theta_rad` the heading (rad, from floor
    +X, anticlockwise; None for a disc), both None when the frame gave no usable measurement,
    in which case `reason` says why. `pixel` is the marker centre in raw pixels, `t` the
    frame's capture time (s) and `frame_index` its sequence number.
    """

    t: float
    frame_index: int
    xy_m: tuple[float, float] | None
    theta_rad: float | None
    pixel: tuple[float, float] | None
    marker_id: int | None
    reason: str = ""
    searched: str = "frame"

    @property
    def found(self) -> bool:
        """Whether this frame gave a position."""
        return self.xy_m is not None


def load_tracker(path: str | Path, section: str = "tracker") -> TrackerConfig:
    """A `TrackerConfig` from the `section` of a YAML file (see configs/tracker_*.yaml)."""
    if section not in load_yaml(path):
        raise ConfigError(f"{path}: no {section} section; expected a tracker config such as "
                          f"configs/tracker_aruco.yaml ({section}: {{marker: ..., ...}})")
    try:
        return load(TrackerConfig, path, section)
    except ConfigError:
        raise
    except GpibotError as exc:  # a value the schema accepts but the marker does not
        raise ConfigError(f"{path}: {section}: {exc}") from None


class VisionMeasurer:
    """Turns frames into `Measurement`s with a floor calibration and a tracker.

    It remembers where it last saw the marker and searches there first (the tracker's region
    of interest); a caller with a better prediction (an observer) passes it to `measure`.
    `marker_id` is the fiducial id this robot carries (None: the tracker's configured
    `marker.marker_id`), so that robots with different ids can share one `Tracker`.
    """

    def __init__(self, floor: FloorCalibration,
                 tracker: Tracker | TrackerConfig | None = None, *,
                 marker_id: int | None = None) -> None:
        self.floor = floor
        self.tracker = (tracker if isinstance(tracker, Tracker)
                        else Tracker(tracker, camera=floor.camera))
        marker = self.tracker.config.marker
        if marker.kind == "disc" and any(marker.offset_m):
            raise ConfigError("marker.offset_m: a disc gives no heading, so it must sit on the "
                              "axle midpoint (offset [0, 0]); use a fiducial for an offset mark")
        self.marker_id = marker.marker_id if marker_id is None else marker_id
        self._last_px: tuple[float, float] | None = None
        self._last_theta: float | None = None
        self._last_size_px = 0.0

    @classmethod
    def from_files(cls, floor_path: str | Path,
                   tracker_path: str | Path | None = None) -> VisionMeasurer:
        """Build from a floor calibration file and, optionally, a tracker config file."""
        config = load_tracker(tracker_path) if tracker_path else None
        return cls(load_floor(floor_path), config)

    def reset(self) -> None:
        """Forget the last position, so the next frame is searched whole."""
        self._last_px = None
        self._last_theta = None

    def predicted_pixel(self, xy_m: tuple[float, float],
                        theta_rad: float | None = None) -> tuple[float, float]:
        """Where the marker should appear (px) for the axle midpoint at `xy_m` (m) and heading
        `theta_rad` (the last measured heading if None)."""
        return self._predict(xy_m, theta_rad)[0]

    def _predict(self, xy_m: tuple[float, float], theta_rad: float | None
                 ) -> tuple[tuple[float, float], float, float]:
        """The marker's predicted pixel (px), its heading in the image (rad, as
        `Detection.heading_px`) and the image's scale along that heading (px per m)."""
        m = self.tracker.config.marker
        theta = theta_rad if theta_rad is not None else (self._last_theta or 0.0)
        c, s = math.cos(theta), math.sin(theta)
        ox, oy = m.offset_m
        centre = (xy_m[0] + c * ox - s * oy, xy_m[1] + s * ox + c * oy)
        ahead = (centre[0] + _AHEAD_M * c, centre[1] + _AHEAD_M * s)
        px = plane_to_pixels(np.array([centre, ahead]), self.floor.camera, self.floor.pose,
                             m.height_m)
        du, dv = px[1] - px[0]
        return ((float(px[0, 0]), float(px[0, 1])), math.atan2(-dv, du),
                math.hypot(du, dv) / _AHEAD_M)

    def measure(self, frame: Frame, *, predict_xy: tuple[float, float] | None = None,
                predict_theta: float | None = None,
                predict_speed_mps: float | None = None) -> Measurement:
        """Measure the robot in `frame`. `predict_xy` (m) and `predict_theta` (rad), if
        given, centre the search; otherwise the last position found is used. The predicted
        heading (else the last measured one) tells copies of the marker apart, and with
        `predict_speed_mps` (m/s, the robot's speed) and the tracker's `exposure_s` it gives
        the marker's smear, which the template refinement models (`Motion`).

        Raises `FrameError` for a frame that is not the calibrated size.
        """
        self.check_size(frame)
        hint, half, motion = self.window(predict_xy, predict_theta, predict_speed_mps)
        found = self.tracker.track(frame.image, hint, half, motion, marker_id=self.marker_id)
        return self.accept(frame, found)

    def check_size(self, frame: Frame) -> None:
        """Raise `FrameError` if `frame` is not the size the floor calibration is for."""
        image = frame.image
        if image is not None and image.size:
            w, h = self.floor.camera.size
            if image.shape[1] != w or image.shape[0] != h:
                raise FrameError(f"frame {frame.index} is {image.shape[1]}x{image.shape[0]}, "
                                 f"but the calibration is for {w}x{h}; recalibrate or set the "
                                 f"camera to {w}x{h}")

    def window(self, predict_xy: tuple[float, float] | None = None,
               predict_theta: float | None = None, predict_speed_mps: float | None = None
               ) -> tuple[tuple[float, float] | None, int, Motion | None]:
        """Where to search next, as `measure` does: the window's centre (px; the prediction,
        else the last position found, else None: the whole frame), its half side (px) and
        the expected `Motion` (None without a prediction)."""
        hint, motion = self._last_px, None
        if predict_xy is not None:
            hint, heading, px_per_m = self._predict(predict_xy, predict_theta)
            known = predict_theta is not None or self._last_theta is not None
            smear = (predict_speed_mps or 0.0) * self.tracker.config.exposure_s * px_per_m
            motion = Motion(heading_px=heading if known else None, smear_px=smear)
        # The window must hold the marker whatever the resolution: at least twice its size.
        half = max(self.tracker.config.roi_half_px, round(2 * self._last_size_px))
        return hint, half, motion

    def accept(self, frame: Frame, found: Detection | Missing) -> Measurement:
        """The `Measurement` of what the tracker `found` in `frame`, remembered for the next
        window."""
        if not isinstance(found, Detection):
            self._last_px = None
            return Measurement(frame.t, frame.index, None, None, None, None, found.reason,
                               found.searched)
        self._last_px = found.centre_px
        self._last_size_px = math.sqrt(found.area_px)
        xy, theta = self._to_floor(found)
        self._last_theta = theta
        return Measurement(frame.t, frame.index, xy, theta, found.centre_px, found.marker_id,
                           "", found.searched)

    def _to_floor(self, d: Detection) -> tuple[tuple[float, float], float | None]:
        m = self.tracker.config.marker
        if d.corners_px is None:
            p = self.floor.to_floor(np.array([d.centre_px]), m.height_m)[0]
            return (float(p[0]), float(p[1])), None
        c = self.floor.to_floor(d.corners_px, m.height_m)
        centre = c.mean(axis=0)
        forward = (c[1] + c[2] - c[0] - c[3]) / 2
        theta = math.atan2(forward[1], forward[0])
        cs, sn = math.cos(theta), math.sin(theta)
        ox, oy = m.offset_m
        axle = centre - np.array([cs * ox - sn * oy, sn * ox + cs * oy])
        return (float(axle[0]), float(axle[1])), theta
