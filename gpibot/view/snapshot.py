"""What the view is handed, and what it makes of it.

The loop hands over a `LoopFrame` (`gpibot.loop.publish`) on the control thread, once per
frame: references to objects the loop has finished with (the frame, the measurement, the
step) and a handful of integers, no copy and no conversion, so publishing costs the loop a
few microseconds. `to_view` runs on the view thread and turns it into a `ViewFrame`: plain
numbers in floor metres and image pixels, ready for JSON. `gpibot replay --view` and
`gpibot view` build `ViewFrame`s directly.

A group's loop hands over one `LoopFrame` per robot per frame, each with its `robot`
(1..N) and whether the safety layer changed its input (`intervened`); each becomes its own
`ViewFrame`, keyed by `robot`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpibot.loop.publish import LINK_KEYS, LoopFrame
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.geometry import plane_to_pixels
from gpibot.vision.pipeline import Measurement
from gpibot.vision.tracker import TrackerConfig

HEADING_ARROW_M = 0.08
"""Length of the heading arrow drawn from the marker, m on the marker's plane."""

XY = tuple[float, float]

PATHS = ("reference", "estimate", "measured", "truth")
"""The floor points each frame may carry, drawn as paths."""


@dataclass
class ViewFrame:
    """One frame for the page. Positions on the floor are m, pixel positions are raw camera
    pixels (px), times s, wheel speeds rad/s, pulses PULSOUT units (750 = stop).

    `t` is the frame's capture time (s; the hub and the replay count it from the first
    frame they see); `driving` whether controller time had started. Each of `reference`,
    `estimate`, `measured`, `truth` is a floor point (m) or None; the `*_px` fields are the
    same points projected into the image (the floor plane for paths, the marker's plane for
    the marker and its heading). `robot` is the robot (1..N; 1 for a single robot),
    `intervened` whether the safety layer changed its input on this frame.
    """

    frame: int
    t: float
    image: np.ndarray | None = None
    driving: bool = False
    found: bool = False
    reason: str = ""
    marker_px: XY | None = None
    heading_px: XY | None = None
    window_px: tuple[float, float, float, float] | None = None
    measured: XY | None = None
    estimate: XY | None = None
    reference: XY | None = None
    truth: XY | None = None
    tracking_error_mm: float | None = None
    wheel_rad_s: XY | None = None
    pulses: tuple[int, int] | None = None
    latency_ms: float | None = None
    host_ms: float | None = None
    link: dict[str, int] | None = None
    connected: bool | None = None
    extra: dict[str, Any] | None = None
    paths_px: dict[str, XY] | None = None
    robot: int = 1
    intervened: bool = False

    def point(self) -> dict[str, Any]:
        """The plot and path sample of this frame (JSON-ready); `project_paths` first for
        the pixel positions."""
        out: dict[str, Any] = {"frame": self.frame, "t": self.t, "robot": self.robot,
                               "intervened": self.intervened,
                               "error_mm": self.tracking_error_mm, "latency_ms": self.latency_ms,
                               "host_ms": self.host_ms, "wheel_rad_s": self.wheel_rad_s,
                               "pulses": self.pulses, "found": self.found, "reason": self.reason}
        px = self.paths_px or {}
        for name in PATHS:
            out[name] = getattr(self, name)
            out[name + "_px"] = px.get(name)
        return out

    def project_paths(self, floor: FloorCalibration | None) -> None:
        """Fill `paths_px`: the floor points of `PATHS` in the image (px), one projection."""
        names = [n for n in PATHS if getattr(self, n) is not None]
        px = pixels(floor, [getattr(self, n) for n in names])
        self.paths_px = dict(zip(names, px, strict=True)) if px else None

    def state(self) -> dict[str, Any]:
        """The per-frame part of GET /api/state (JSON-ready)."""
        return {"frame": self.frame, "t": self.t, "robot": self.robot,
                "intervened": self.intervened, "driving": self.driving, "found": self.found,
                "reason": self.reason, "tracking_error_mm": self.tracking_error_mm,
                "wheel_rad_s": self.wheel_rad_s, "pulses": self.pulses,
                "latency_ms": self.latency_ms, "host_ms": self.host_ms, "link": self.link,
                "connected": self.connected, **(self.extra or {})}

    def overlay(self) -> dict[str, Any]:
        """What is drawn over this frame's image (px)."""
        return {"marker": self.marker_px, "heading": self.heading_px, "window": self.window_px,
                "robot": self.robot, "intervened": self.intervened}


def pixels(floor: FloorCalibration | None, points_m: list[XY], z_m: float = 0.0
           ) -> list[XY] | None:
    """Where floor points (m) on the plane Z = `z_m` appear in the image (px, rounded to
    0.1); None without a floor calibration or points."""
    if floor is None or not points_m:
        return None
    px = plane_to_pixels(np.asarray(points_m, dtype=float), floor.camera, floor.pose, z_m)
    return [(round(float(u), 1), round(float(v), 1)) for u, v in px]


def marker_centre_m(tracker: TrackerConfig, axle_m: XY, theta: float | None,
                    ahead_m: float = 0.0) -> XY:
    """The marker's centre (m, on the floor plan) for the axle midpoint at `axle_m` and
    heading `theta` (rad; 0 if unknown), moved `ahead_m` along the heading."""
    c, s = math.cos(theta or 0.0), math.sin(theta or 0.0)
    ox, oy = tracker.marker.offset_m
    return (axle_m[0] + c * (ox + ahead_m) - s * oy, axle_m[1] + s * (ox + ahead_m) + c * oy)


def marker_overlay(floor: FloorCalibration | None, tracker: TrackerConfig,
                   m: Measurement) -> XY | None:
    """The tip of the heading arrow (px) of the marker measured in `m`, or None."""
    if m.xy_m is None or m.theta_rad is None:
        return None
    tip = pixels(floor, [marker_centre_m(tracker, m.xy_m, m.theta_rad, HEADING_ARROW_M)],
                 tracker.marker.height_m)
    return tip[0] if tip else None


def to_view(lf: LoopFrame, previous: ViewFrame | None) -> ViewFrame:
    """The `ViewFrame` of `lf`; `previous` (the last frame converted) gives the prediction
    the tracker searched around: the search window is `roi_half_px` around where the
    previous estimate puts the marker, or around the marker's last pixel before go. Runs on
    the view thread; two projections in all."""
    m, step, f = lf.measurement, lf.step, lf.frame
    floor, tracker = lf.measurer.floor, lf.measurer.tracker.config
    vf = ViewFrame(frame=f.index, t=f.t, image=f.image, driving=step is not None,
                   found=m.found, reason=m.reason, marker_px=m.pixel, measured=m.xy_m,
                   link=dict(zip(LINK_KEYS, lf.link, strict=True)), connected=lf.connected,
                   latency_ms=None if lf.latency_s is None else 1e3 * lf.latency_s,
                   robot=lf.robot, intervened=lf.intervened)
    truth = f.truths[lf.robot - 1] if lf.robot <= len(f.truths) else (
        f.truth if lf.robot == 1 else None)
    if truth is not None:
        vf.truth = (float(truth[0]), float(truth[1]))
    if step is not None:
        cmd = step.command
        vf.estimate = (float(cmd.position[0]), float(cmd.position[1]))
        vf.reference = (float(cmd.reference[0, 0]), float(cmd.reference[1, 0]))
        vf.wheel_rad_s = (float(cmd.wheel_speeds[0]), float(cmd.wheel_speeds[1]))
        vf.pulses = (int(cmd.pulses[0]), int(cmd.pulses[1]))
        vf.host_ms = 1e3 * step.host_s
        position = vf.truth if vf.truth is not None else vf.measured
        if position is not None:
            vf.tracking_error_mm = 1e3 * math.dist(position, vf.reference)
    vf.project_paths(floor)
    # On the marker's plane: the heading arrow's tip and the search window's centre.
    wanted: list[XY] = []
    if m.xy_m is not None and m.theta_rad is not None:
        wanted.append(marker_centre_m(tracker, m.xy_m, m.theta_rad, HEADING_ARROW_M))
    predicted = previous.estimate if previous is not None and previous.driving else None
    if predicted is not None:
        wanted.append(marker_centre_m(tracker, predicted, m.theta_rad))
    px = pixels(floor, wanted, tracker.marker.height_m) or []
    if m.xy_m is not None and m.theta_rad is not None and px:
        vf.heading_px = px.pop(0)
    centre = px[0] if px else (previous.marker_px if previous is not None else None)
    half = tracker.roi_half_px
    if centre is not None and half > 0:
        vf.window_px = (centre[0] - half, centre[1] - half, centre[0] + half, centre[1] + half)
    return vf
