"""The session log's records, built in one place: `gpibot run` writes them and `gpibot bench`
times writing them, so the benchmark's "log" stage costs what the loop's does. Each record is
(topic, log time on the session clock in s, payload); each payload is a TypedDict whose keys
are its topic's JSON schema's properties (`gpibot.log.schemas`; `tests/log/test_records.py`
checks every builder against them, `tests/test_log_records.py` a real session). One frame's
records are assembled from these by `gpibot.loop.step.frame_records`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

if TYPE_CHECKING:
    from gpibot.control.unicycle import Command
    from gpibot.link.core import Ack, LinkStats
    from gpibot.vision.pipeline import Measurement

Record = tuple[str, float, Mapping[str, Any]]


class FrameRecord(TypedDict):
    """/frame: one camera frame's times through the host (s, session clock)."""

    frame: int
    t_capture: float
    t_available: float
    t_start: float
    t_tracked: float
    t_controlled: float
    t_sent: float
    host_ms: float
    skipped: int


class MeasurementRecord(TypedDict):
    """/measurement: what the tracker made of a frame."""

    frame: int
    t_capture: float
    found: bool
    x: float | None
    y: float | None
    theta: float | None
    u_px: float | None
    v_px: float | None
    reason: str


class ControlInputRecord(TypedDict):
    """/control/input: what the controller's step was given."""

    frame: int
    t_ctrl: float
    xy: list[float] | None
    age: float
    late: bool
    heading: float | None


class CommandRecord(TypedDict):
    """/command: the controller's output for a frame."""

    frame: int
    t_ctrl: float
    left_rad_s: float
    right_rad_s: float
    left_pulse: int
    right_pulse: int
    saturated: bool
    u1: float
    u2: float
    nu_x: float
    nu_y: float
    mode: str


class EstimateRecord(TypedDict):
    """/estimate: the observers' position (m) and velocity (m/s) at controller time."""

    frame: int
    t_ctrl: float
    x: float
    y: float
    vx: float
    vy: float


class ReferenceRecord(TypedDict):
    """/reference: the reference at controller time (m, m/s, m/s^2)."""

    frame: int
    t_ctrl: float
    x: float
    y: float
    vx: float
    vy: float
    ax: float
    ay: float


class TruthRecord(TypedDict):
    """/truth: the simulated robot's true pose at a frame's capture (m, m, rad)."""

    frame: int
    t_capture: float
    x: float
    y: float
    theta: float


class LinkAckRecord(TypedDict):
    """/link/ack: one acknowledged frame."""

    frame: int | None
    seq: int
    left_pulse: int
    right_pulse: int
    t_sent: float
    t_ack: float
    rtt_ms: float
    status: int


class LinkStatsRecord(TypedDict):
    """/link/stats: the link's counters."""

    t: float
    frames_sent: int
    frames_acked: int
    frames_lost: int
    frames_late: int
    check_failures: int
    robot_timeouts: int
    reconnects: int
    robot_resets: int
    connected: bool


class EventRecord(TypedDict):
    """/event: one step of the session."""

    t: float
    kind: str
    message: str
    data: dict[str, Any]


class SafetyRecord(TypedDict):
    """/robots/K/safety: the safety layer changed robot K's unicycle inputs on a frame."""

    frame: int
    t_ctrl: float
    u1_wanted: float
    u2_wanted: float
    u1: float
    u2: float


class GroupSafetyRecord(TypedDict):
    """/group/safety: the safety layer on one frame."""

    frame: int
    t: float
    interventions: int
    solve_ms: float
    min_distance_m: float


def safety_payload(frame: int, t_ctrl: float, wanted: Sequence[float],
                   given: Sequence[float]) -> SafetyRecord:
    """The /robots/K/safety message: the inputs (u1 m/s, u2 rad/s) robot K's controller
    `wanted` at controller time `t_ctrl` (s), and those the safety layer `given` instead
    (what `gpibot replay` passes to the controller's override)."""
    return {"frame": frame, "t_ctrl": t_ctrl, "u1_wanted": float(wanted[0]),
            "u2_wanted": float(wanted[1]), "u1": float(given[0]), "u2": float(given[1])}


def group_safety_payload(frame: int, t: float, interventions: int, solve_s: float,
                         min_distance_m: float) -> GroupSafetyRecord:
    """The /group/safety message of frame `frame` at session time `t` (s): how many robots'
    inputs were changed, the solver's host time (`solve_s`, s, logged in ms) and the
    smallest centre distance among the robots (m)."""
    return {"frame": frame, "t": t, "interventions": interventions, "solve_ms": 1e3 * solve_s,
            "min_distance_m": float(min_distance_m)}


def event_payload(t: float, kind: str, message: str, data: dict[str, Any]) -> EventRecord:
    """The /event message: one step of the session (`kind`), in words and as JSON-ready
    `data`, at session time `t` (s)."""
    return {"t": t, "kind": kind, "message": message, "data": data}


def link_stats_payload(t: float, stats: LinkStats, connected: bool) -> LinkStatsRecord:
    """The /link/stats message: the link's counters at session time `t` (s)."""
    return {"t": t, "frames_sent": stats.frames_sent, "frames_acked": stats.frames_acked,
            "frames_lost": stats.frames_lost, "frames_late": stats.frames_late,
            "check_failures": stats.check_failures, "robot_timeouts": stats.robot_timeouts,
            "reconnects": stats.reconnects, "robot_resets": stats.robot_resets,
            "connected": connected}


def frame_payload(frame: int, t_capture: float, t_available: float, t_start: float,
                  t_tracked: float, t_controlled: float, t_sent: float,
                  skipped: int) -> FrameRecord:
    """The /frame message: frame `frame`'s times (s) from capture to its command handed to
    the link, the host's share in ms, and the frames the loop passed over to take it."""
    return {"frame": frame, "t_capture": t_capture, "t_available": t_available,
            "t_start": t_start, "t_tracked": t_tracked, "t_controlled": t_controlled,
            "t_sent": t_sent, "host_ms": 1e3 * (t_sent - t_available), "skipped": skipped}


def measurement_payload(frame: int, m: Measurement) -> MeasurementRecord:
    """The /measurement message: the tracked position (m) and heading (rad), the marker's
    pixel (px), or the reason it was not found."""
    return {"frame": frame, "t_capture": m.t, "found": m.found,
            "x": None if m.xy_m is None else m.xy_m[0],
            "y": None if m.xy_m is None else m.xy_m[1], "theta": m.theta_rad,
            "u_px": None if m.pixel is None else m.pixel[0],
            "v_px": None if m.pixel is None else m.pixel[1], "reason": m.reason}


def control_input_payload(frame: int, t_ctrl: float, xy: Sequence[float] | None, age_s: float,
                          late: bool, heading: float | None = None) -> ControlInputRecord:
    """The /control_input message: what the controller was given (controller time s,
    position [x, y] m or None, age s, the tag's heading rad or None), all that `gpibot
    replay` needs to re-run it."""
    return {"frame": frame, "t_ctrl": t_ctrl,
            "xy": None if xy is None else [float(xy[0]), float(xy[1])],
            "age": age_s, "late": late, "heading": None if heading is None else float(heading)}


def command_payload(frame: int, cmd: Command) -> CommandRecord:
    """The /command message for controller output `cmd` (also what replay compares)."""
    return {"frame": frame, "t_ctrl": cmd.t, "left_rad_s": float(cmd.wheel_speeds[0]),
            "right_rad_s": float(cmd.wheel_speeds[1]), "left_pulse": int(cmd.pulses[0]),
            "right_pulse": int(cmd.pulses[1]), "saturated": bool(cmd.saturated),
            "u1": float(cmd.u1), "u2": float(cmd.u2), "nu_x": float(cmd.nu[0]),
            "nu_y": float(cmd.nu[1]), "mode": cmd.mode}


def estimate_payload(frame: int, t_ctrl: float, position: np.ndarray,
                     velocity: np.ndarray) -> EstimateRecord:
    """The /estimate message: the estimated position (2,) m and velocity (2,) m/s at
    controller time `t_ctrl` (s)."""
    return {"frame": frame, "t_ctrl": t_ctrl, "x": float(position[0]),
            "y": float(position[1]), "vx": float(velocity[0]), "vy": float(velocity[1])}


def reference_payload(frame: int, t_ctrl: float, reference: np.ndarray) -> ReferenceRecord:
    """The /reference message from `reference` (2, 3): rows x and y, columns position (m),
    velocity (m/s) and acceleration (m/s^2), at controller time `t_ctrl` (s)."""
    r = reference
    return {"frame": frame, "t_ctrl": t_ctrl, "x": float(r[0, 0]), "y": float(r[1, 0]),
            "vx": float(r[0, 1]), "vy": float(r[1, 1]), "ax": float(r[0, 2]),
            "ay": float(r[1, 2])}


def truth_payload(frame: int, t_capture: float, pose: Sequence[float]) -> TruthRecord:
    """The /truth message: the simulated robot's true pose (x m, y m, theta rad) at the
    frame's true exposure time `t_capture` (s; a simulated webcam's frame is stamped later,
    on arrival)."""
    return {"frame": frame, "t_capture": t_capture, "x": pose[0], "y": pose[1],
            "theta": pose[2]}


def ack_payload(ack: Ack) -> LinkAckRecord:
    """The /link/ack record of one acknowledged frame (times in s on the session clock)."""
    return {"frame": ack.frame_id if isinstance(ack.frame_id, int) else None, "seq": ack.seq,
            "left_pulse": ack.left, "right_pulse": ack.right, "t_sent": ack.t_sent,
            "t_ack": ack.t_ack, "rtt_ms": 1e3 * ack.rtt_s, "status": ack.status.status}
