"""The figures a session reports: frames, drops, tracking error, latency, link counters;
`RunSummary` is the whole report (`gpibot run --json`, docs/run.md)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, TypedDict

import numpy as np
from scipy.spatial.distance import pdist

from gpibot.control.barrier import SafetyResult
from gpibot.control.group import GroupConfig
from gpibot.jsonout import plain
from gpibot.link.core import LinkStats
from gpibot.vision.camera import FrameSource
from gpibot.vision.latency import LatencyEstimate


class ErrorStats(TypedDict):
    """Distances in mm: mean, rms and max (None when there are none)."""

    mean: float | None
    rms: float | None
    max: float | None


class Percentiles(TypedDict):
    """Durations in ms: the 50th, 95th and 99th percentiles (None when there are none)."""

    p50: float | None
    p95: float | None
    p99: float | None


def error_stats_mm(errors_m: list[float] | np.ndarray) -> ErrorStats:
    """mean, rms and max of distances given in m, reported in mm (None if there are none)."""
    e = np.asarray(errors_m, dtype=float) * 1e3
    if e.size == 0:
        return {"mean": None, "rms": None, "max": None}
    return {"mean": float(np.mean(e)), "rms": float(np.sqrt(np.mean(e * e))),
            "max": float(np.max(e))}


def percentiles_ms(values_s: list[float]) -> Percentiles:
    """p50, p95 and p99 of durations given in s, in ms (None if there are none)."""
    if not values_s:
        return {"p50": None, "p95": None, "p99": None}
    p50, p95, p99 = (float(v) for v in np.percentile(np.asarray(values_s) * 1e3, (50, 95, 99)))
    return {"p50": p50, "p95": p95, "p99": p99}


@dataclass(frozen=True)
class LinkFigures:
    """The link's counters over the session (`gpibot.link.core.LinkStats`): frames
    transmitted (the stream repeats the latest command until the robot takes one, so most
    are repeats, not losses), acknowledged (applied by the robot), lost (neither
    acknowledged nor superseded by a later one), acknowledged late, rejected by their check,
    robot watchdog timeouts, reconnects, robot resets seen, and round-trip percentiles in ms
    (p50, p95, max)."""

    frames_sent: int
    frames_acked: int
    frames_lost: int
    frames_late: int
    check_failures: int
    robot_timeouts: int
    reconnects: int
    robot_resets: int
    rtt_ms: dict[str, float | None]

    @classmethod
    def of(cls, link: LinkStats) -> LinkFigures:
        """The figures of `link`'s counters."""
        return cls(link.frames_sent, link.frames_acked, link.frames_lost, link.frames_late,
                   link.check_failures, link.robot_timeouts, link.reconnects, link.robot_resets,
                   link.rtt_ms())

    @property
    def sends_per_ack(self) -> float | None:
        """Frames transmitted per frame acknowledged: how often the stream sent each
        command the robot took (None before the first acknowledgement)."""
        return self.frames_sent / self.frames_acked if self.frames_acked else None


@dataclass(frozen=True)
class CameraFigures:
    """The camera as the session used it: the latency it counted on (s), its spread (s) and
    where it came from ("config" or "robot step"; all None if the session ended before it
    was known); the pixel format (`fourcc`, empty if none); the nominal rate and the rate
    measured over the first second (Hz; None if not measured); the stale frames passed over
    (frames that waited in the driver's queue); the simulated webcam's true median frame
    age at the stamp (s; None for a real camera)."""

    latency_s: float | None
    latency_spread_s: float | None
    latency_source: str | None
    fourcc: str
    nominal_fps: float | None
    measured_fps: float | None
    stale_frames: int
    true_latency_s: float | None

    @classmethod
    def of(cls, latency: LatencyEstimate | None, source: FrameSource | None) -> CameraFigures:
        """The figures of `latency` (the start sequence's) and `source` (None: the camera
        was never opened)."""
        return cls(
            latency_s=None if latency is None else latency.latency_s,
            latency_spread_s=None if latency is None else latency.spread_s,
            latency_source=None if latency is None else latency.source,
            fourcc=source.fourcc if source is not None else "",
            nominal_fps=source.fps if source is not None else None,
            measured_fps=source.measured_fps if source is not None else None,
            stale_frames=source.stats.stale if source is not None else 0,
            true_latency_s=source.true_latency_s if source is not None else None)


@dataclass(frozen=True)
class RunSummary:
    """How a session went: the --json object of `gpibot run` (docs/run.md names every
    field). `to_json` gives it as plain JSON, its keys in this order."""

    frames: int
    dropped_frames: int
    dropped_by_camera: int
    skipped_by_loop: int
    frames_tracked: int
    frames_late: int
    saturated_frames: int
    tracking_error_mm: ErrorStats
    tracking_error_source: str
    tracking_error_after_s: float
    latency_ms: Percentiles
    latency: str = field(init=False, default="frame capture to the robot acknowledging the "
                                             "command made from it")
    host_ms: Percentiles
    link: LinkFigures
    gains: dict[str, Any]
    """`UnicycleController.gain_report` of the gains the session drove with."""
    scheduling: str
    camera: CameraFigures
    ended: str
    safety_stop: bool
    duration_s: float
    trajectory: str
    simulated: bool
    log: str | None
    log_error: str | None
    """Why the log could not be completed, if it could not."""
    robots: list[dict[str, Any]] = field(default_factory=list)
    """Each robot's own figures, robot 1 first: {robot, marker_id, port, fault,
    goal_reached_s, and every field above but these two} (docs/group.md)."""
    group: dict[str, Any] | None = None
    """The group's figures (`GroupFigures.to_json`)."""

    def to_json(self) -> dict[str, Any]:
        """The summary as plain JSON (dicts, lists, numbers, strings), keys in field order."""
        out: dict[str, Any] = plain(self)
        return out


@dataclass
class GroupFigures:
    """Accumulated by a group's loop, once per frame: the smallest distance between any two
    robot centres (m; from the simulator's truth where frames carry it, else the safety
    layer's, from the estimates), the safety layer's interventions (robot-frames whose input
    it changed) and its solve times (s)."""

    config: GroupConfig
    n: int
    min_distance_m: float = math.inf
    min_distance_source: str = "none"
    interventions: int = 0
    solve_s: list[float] = field(default_factory=list)

    def frame(self, safety: SafetyResult | None, solve_s: float,
              truths_xy: np.ndarray | None) -> None:
        """One frame: what the safety layer did (None: off), its host time if it solved a
        QP (s), and the robots' true centres (N, 2) m, or None off the simulated bench."""
        if truths_xy is not None and len(truths_xy) > 1:
            self.min_distance_m = min(self.min_distance_m, float(pdist(truths_xy).min()))
            self.min_distance_source = "truth"
        elif safety is not None:
            self.min_distance_m = min(self.min_distance_m, safety.min_distance_m)
            self.min_distance_source = "estimate"
        if safety is not None:
            self.interventions += int(safety.intervened.sum())
            if safety.solved:
                self.solve_s.append(solve_s)

    def to_json(self, reached: int, time_to_goal_s: float | None,
                faults: list[dict[str, Any]]) -> dict[str, Any]:
        """The --json `group` object; `reached` robots at their goal (a swap's), the time
        (s since go) the last of them got there (None: not all did), the robots that
        faulted."""
        swap = self.config.kind == "swap"
        out: dict[str, Any] = plain({
            "kind": self.config.kind, "n": self.n,
            "min_distance_m": None if math.isinf(self.min_distance_m) else self.min_distance_m,
            "min_distance_source": self.min_distance_source,
            "safety_distance_m": self.config.safety.safety_distance_m,
            "safety_method": self.config.safety.method if self.n > 1 else "off",
            "interventions": self.interventions,
            "solves": len(self.solve_s), "solve_ms": percentiles_ms(self.solve_s),
            "reached": reached if swap else None,
            "time_to_goal_s": time_to_goal_s if swap else None,
            "on_fault": self.config.on_fault, "faults": faults})
        return out


@dataclass
class SessionMetrics:
    """Accumulated by the loop, one call per frame and per acknowledgement."""

    settle_s: float
    error_source: str
    frames: int = 0
    frames_tracked: int = 0
    frames_late: int = 0
    skipped: int = 0
    errors_m: list[float] = field(default_factory=list)
    host_s: list[float] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    saturated: int = 0
    recent_m: deque[float] = field(default_factory=lambda: deque(maxlen=30))
    """The last second's errors (m), settled or not: for the status line."""
    _capture: dict[int, float] = field(default_factory=dict)

    def frame(self, index: int, t_capture: float, t_ctrl: float, host_s: float, tracked: bool,
              late: bool, skipped: int, saturated: bool, error_m: float | None) -> None:
        """Count one processed frame; `error_m` is |position - reference| (m) or None."""
        self.frames += 1
        self.frames_tracked += tracked
        self.frames_late += late
        self.skipped += skipped
        self.saturated += saturated
        self.host_s.append(host_s)
        self._capture[index] = t_capture
        if len(self._capture) > 1000:  # never acknowledged (a link down): forget the oldest
            del self._capture[next(iter(self._capture))]
        if error_m is not None and math.isfinite(error_m):
            self.recent_m.append(error_m)
            if t_ctrl >= self.settle_s:
                self.errors_m.append(error_m)

    def ack(self, frame: int | None, t_ack: float) -> None:
        """The robot applied the command made from `frame`: its end-to-end latency is known
        (only the first acknowledgement of a frame counts; later ones are repeats)."""
        t_capture = self._capture.pop(frame, None) if frame is not None else None
        if frame is not None and t_capture is not None:
            self.latency_s.append(t_ack - t_capture)
            # Frames before this one whose commands were never applied will not be.
            for old in [k for k in self._capture if k < frame]:
                del self._capture[old]

    def summary(self, camera_dropped: int, link: LinkStats, *, gains: dict[str, Any],
                scheduling: str, ended: str, safety_stop: bool, duration_s: float,
                trajectory: str, simulated: bool, log: str | None,
                log_error: str | None, camera: CameraFigures) -> RunSummary:
        """The session's report, these figures with how it ran and ended."""
        return RunSummary(
            frames=self.frames, dropped_frames=camera_dropped + self.skipped,
            dropped_by_camera=camera_dropped, skipped_by_loop=self.skipped,
            frames_tracked=self.frames_tracked, frames_late=self.frames_late,
            saturated_frames=self.saturated, tracking_error_mm=error_stats_mm(self.errors_m),
            tracking_error_source=self.error_source, tracking_error_after_s=self.settle_s,
            latency_ms=percentiles_ms(self.latency_s), host_ms=percentiles_ms(self.host_s),
            link=LinkFigures.of(link), gains=gains, scheduling=scheduling, camera=camera,
            ended=ended,
            safety_stop=safety_stop, duration_s=duration_s, trajectory=trajectory,
            simulated=simulated, log=log, log_error=log_error)
