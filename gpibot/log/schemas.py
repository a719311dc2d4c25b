"""JSON schemas of the session log's channels, one per topic.

Every message is a JSON object (MCAP message encoding ``json``, schema encoding
``jsonschema``), which Foxglove Studio and PlotJuggler decode without plugins. Times inside
messages are seconds on the session clock (`gpibot.clock.now` on the host, unless injected);
the MCAP log and publish times are the same instants as nanoseconds since the Unix epoch.
``t`` fields named after a stage are the host clock at that stage; ``t_ctrl`` is controller
time, seconds since "go", quantised as the controller saw it (docs/run.md).
"""

from __future__ import annotations

from typing import Any

_NUM = {"type": "number"}
_OPT_NUM = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_XY = {"type": ["array", "null"], "items": _NUM, "minItems": 2, "maxItems": 2}


def _obj(title: str, description: str, props: dict[str, Any],
         optional: tuple[str, ...] = ()) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, "type": "object", "properties": props,
            "required": [p for p in props if p not in optional]}


FRAME = "/frame"
MEASUREMENT = "/measurement"
CONTROL_INPUT = "/control/input"
COMMAND = "/command"
ESTIMATE = "/estimate"
REFERENCE = "/reference"
TRUTH = "/truth"
LINK_ACK = "/link/ack"
LINK_STATS = "/link/stats"
EVENT = "/event"
IMAGE = "/camera/image"

SCHEMAS: dict[str, dict[str, Any]] = {
    FRAME: _obj("gpibot.Frame", "Timestamps of one camera frame through the host (s, host "
                "clock), and how many newer frames overtook older ones in the latest-frame slot",
                {"frame": _INT, "t_capture": _NUM, "t_available": _NUM, "t_start": _NUM,
                 "t_tracked": _NUM, "t_controlled": _NUM, "t_sent": _NUM,
                 "host_ms": _NUM, "skipped": _INT}),
    MEASUREMENT: _obj("gpibot.Measurement", "What the tracker made of the frame: axle "
                      "midpoint on the floor (m), heading (rad), marker centre (px)",
                      {"frame": _INT, "t_capture": _NUM, "found": {"type": "boolean"},
                       "x": _OPT_NUM, "y": _OPT_NUM, "theta": _OPT_NUM, "u_px": _OPT_NUM,
                       "v_px": _OPT_NUM, "reason": {"type": "string"}}),
    CONTROL_INPUT: _obj("gpibot.ControlInput", "Exactly what the controller's step was given: "
                        "controller time (s), the measurement (m) or null, its age (s), and "
                        "a group's robot the tag's heading (rad) with it (null: none; absent "
                        "in logs written before). Replay re-runs the controller on these",
                        {"frame": _INT, "t_ctrl": _NUM, "xy": _XY, "age": _NUM,
                         "late": {"type": "boolean"}, "heading": _OPT_NUM},
                        optional=("heading",)),
    COMMAND: _obj("gpibot.Command", "The controller's output for the frame: wheel speeds "
                  "(rad/s, forward positive), PULSOUT widths (2 us units), unicycle inputs "
                  "u1 (m/s) and u2 (rad/s), achieved nu (m/s^2)",
                  {"frame": _INT, "t_ctrl": _NUM, "left_rad_s": _NUM, "right_rad_s": _NUM,
                   "left_pulse": _INT, "right_pulse": _INT, "saturated": {"type": "boolean"},
                   "u1": _NUM, "u2": _NUM, "nu_x": _NUM, "nu_y": _NUM,
                   "mode": {"type": "string"}}),
    ESTIMATE: _obj("gpibot.Estimate", "Observer estimates at controller time: position (m) "
                   "and velocity (m/s)",
                   {"frame": _INT, "t_ctrl": _NUM, "x": _NUM, "y": _NUM, "vx": _NUM,
                    "vy": _NUM}),
    REFERENCE: _obj("gpibot.Reference", "The reference at controller time, with the start "
                    "offset blended in: position (m), velocity (m/s), acceleration (m/s^2)",
                    {"frame": _INT, "t_ctrl": _NUM, "x": _NUM, "y": _NUM, "vx": _NUM,
                     "vy": _NUM, "ax": _NUM, "ay": _NUM}),
    TRUTH: _obj("gpibot.Truth", "Simulated bench only: the true pose at the frame's capture "
                "(m, m, rad)",
                {"frame": _INT, "t_capture": _NUM, "x": _NUM, "y": _NUM, "theta": _NUM}),
    LINK_ACK: _obj("gpibot.LinkAck", "A command the Stamp reported applied: its sequence "
                   "number, frame, pulses, host send and acknowledgement times (s), round trip "
                   "(ms) and the Stamp's status byte",
                   {"frame": {"type": ["integer", "null"]}, "seq": _INT, "left_pulse": _INT,
                    "right_pulse": _INT, "t_sent": _NUM, "t_ack": _NUM, "rtt_ms": _NUM,
                    "status": _INT}),
    LINK_STATS: _obj("gpibot.LinkStats", "Link counters since the start (once a second)",
                     {"t": _NUM, "frames_sent": _INT, "frames_acked": _INT,
                      "frames_lost": _INT, "frames_late": _INT, "check_failures": _INT,
                      "robot_timeouts": _INT, "reconnects": _INT, "robot_resets": _INT,
                      "connected": {"type": "boolean"}}),
    EVENT: _obj("gpibot.Event", "Start sequence, safety stops and the end of the session",
                {"t": _NUM, "kind": {"type": "string"}, "message": {"type": "string"},
                 "data": {"type": "object"}}),
    IMAGE: {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "foxglove.CompressedImage",
            "description": "A camera frame, JPEG, in Foxglove's CompressedImage layout",
            "type": "object",
            "properties": {
                "timestamp": {"type": "object", "properties": {"sec": _INT, "nsec": _INT}},
                "frame_id": {"type": "string"},
                "data": {"type": "string", "contentEncoding": "base64"},
                "format": {"type": "string"}},
            "required": ["timestamp", "frame_id", "data", "format"]},
}
"""Topic -> JSON schema of a one-robot session (today's topics). The image channel uses
Foxglove's own schema name so that its image panel shows the video."""

ROBOT_SAFETY = "/safety"
"""Per robot only (``/robots/K/safety``): the safety layer changed robot K's input."""
GROUP_SAFETY = "/group/safety"

SHARED = (EVENT, IMAGE)
"""The topics a group session shares among its robots (an event about one robot carries
``"robot": K`` in its data); every other topic of `SCHEMAS` is per robot."""

GROUP_SCHEMAS: dict[str, dict[str, Any]] = {
    ROBOT_SAFETY: _obj("gpibot.Safety", "The safety layer changed this robot's unicycle "
                       "inputs on this frame: what its controller wanted and what it was "
                       "given (u1 m/s, u2 rad/s), at controller time (s). Replay passes "
                       "these to the controller's override",
                       {"frame": _INT, "t_ctrl": _NUM, "u1_wanted": _NUM, "u2_wanted": _NUM,
                        "u1": _NUM, "u2": _NUM}),
    GROUP_SAFETY: _obj("gpibot.GroupSafety", "The safety layer on one frame: robots whose "
                       "input it changed, host time in its solver (ms, 0: not solved) and the "
                       "smallest centre distance among the robots' poses (m)",
                       {"frame": _INT, "t": _NUM, "interventions": _INT, "solve_ms": _NUM,
                        "min_distance_m": _NUM}),
}
"""The group session's own topics, beside the per-robot copies of `SCHEMAS`."""


def robot_topic(base: str, robot: int | None) -> str:
    """The topic of `base` (a per-robot topic, e.g. `COMMAND`) for robot `robot` (1..N):
    ``/robots/K/command``; None: the single robot's topic, `base` itself."""
    return base if robot is None else f"/robots/{robot}{base}"


def robot_of(topic: str) -> tuple[int | None, str]:
    """(robot, base topic) of a logged topic: ``/robots/2/command`` -> (2, "/command"),
    a one-robot or shared topic -> (None, topic)."""
    head, sep, rest = topic.removeprefix("/robots/").partition("/")
    if topic.startswith("/robots/") and sep and head.isdigit():
        return int(head), "/" + rest
    return None, topic


def session_schemas(robots: int) -> dict[str, dict[str, Any]]:
    """Topic -> schema of a session with `robots` robots: `SCHEMAS` for one; for more, the
    shared topics, each per-robot topic (and `ROBOT_SAFETY`) under ``/robots/K``, and
    `GROUP_SAFETY`."""
    if robots <= 1:
        return dict(SCHEMAS)
    out = {t: SCHEMAS[t] for t in SHARED}
    for k in range(1, robots + 1):
        out.update({robot_topic(t, k): s for t, s in _PER_ROBOT.items()})
    out[GROUP_SAFETY] = GROUP_SCHEMAS[GROUP_SAFETY]
    return out


def schema_of(topic: str) -> dict[str, Any] | None:
    """The schema of a logged topic of any session (one robot or a group); None for a topic
    gpibot does not write."""
    robot, base = robot_of(topic)
    if robot is not None:
        return _PER_ROBOT.get(base)
    return GROUP_SCHEMAS[topic] if topic == GROUP_SAFETY else SCHEMAS.get(topic)


_PER_ROBOT = {**{t: s for t, s in SCHEMAS.items() if t not in SHARED},
              ROBOT_SAFETY: GROUP_SCHEMAS[ROBOT_SAFETY]}
