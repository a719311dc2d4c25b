"""The robot step of the start sequence: the camera's latency measured with the robot itself.

With ``camera.latency_s: auto``, after the clutch the robot is watched at rest for
`REST_SEEN_S` (and until `REST_FRAMES` frames have found it), driven straight at
`STEP_SPEED` of the servo map's top speed for `STEP_S`, then back the same way for as long,
so that it ends about where it was put down, and stopped. The step ends as soon as the
frames show it at rest again (`STILL_FRAMES` frames in a row, each within `STILL_M` of the
one before), at most `TAIL_S` after the stop, and once `MIN_FRAMES` frames have seen it
since the first command. An untrimmed robot creeping faster than `STILL_M` a frame at the
stop pulse is never seen at rest: its step lasts the whole `TAIL_S`, whose frames give the
fit the creep. Every time is
longer for a camera slower than 30 fps, so that as many frames see it. The frames and the
acknowledgement of the three commands (when the Stamp applied them, less the reply's trip
back) go to `gpibot.vision.latency.robot_step_latency`, with the servo lag of the
configured servo map: the link's part and the servo's are so taken out, what is left is the
camera's, or `LatencyError` says why the step cannot be trusted and what to do. It takes
about 1 s of robot time at 30 fps (1.5 s on an untrimmed robot).

A configured number is used as it is, and the robot is not moved.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpibot.clock import Clock
from gpibot.control.servo_map import ServoMap, ServoMapConfig
from gpibot.link.api import RobotLink
from gpibot.link.check import one_way_latency_s
from gpibot.link.core import Ack
from gpibot.loop.safety import SafetyStopError
from gpibot.vision.latency import (
    CONFIGURED,
    MIN_FRAMES,
    LatencyEstimate,
    StepTrace,
    configured,
    robot_step_latency,
)
from gpibot.vision.pipeline import Measurement

STEP_S = 0.2
"""How long the robot drives each way (s, at 30 fps)."""
REST_SEEN_S = 0.1
"""How long the robot is watched at rest before the step (s, at 30 fps)."""
STEP_SPEED = 0.5
STILL_M = 0.0005
"""Frames closer than this to the one before show the robot at rest again (m)."""
STILL_FRAMES = 3
REST_FRAMES = 3
"""Frames needed at rest before the step (it waits past `REST_SEEN_S` for them)."""
TAIL_S = 0.6 + 0.3
"""The longest wait after the stop for the robot to be seen at rest (s, at 30 fps): the
longest latency looked for and five servo lags."""
MAX_SLOWNESS = 4.0
"""At a frame rate under 30 fps the step and rest last longer, up to this factor (7.5 fps)."""


@dataclass
class _Recorder:
    """The acknowledgements of the step's own commands, by frame id."""

    acks: dict[Any, Ack] = field(default_factory=dict)

    def __call__(self, ack: Ack) -> None:
        if isinstance(ack.frame_id, tuple) and ack.frame_id[:1] == ("latency step",):
            self.acks.setdefault(ack.frame_id, ack)


def camera_latency(latency_s: float | str, link: RobotLink, servo: ServoMapConfig,
                   next_measurement: Callable[[], Measurement | None], clock: Clock,
                   lost_tracking_s: float,
                   listen: Callable[[Callable[[Ack], None] | None], None],
                   source: str = CONFIGURED) -> LatencyEstimate:
    """The camera latency to use: `latency_s` if a number (found as `source` says,
    camera.latency_source), else measured by the robot step.

    `next_measurement` tracks the next frame (None if none came; it also collects the
    link's acknowledgements), `listen(f)` has the loop hand each acknowledgement to `f`
    (None: stop). Raises `SafetyStopError` if the robot is lost for `lost_tracking_s`,
    `gpibot.vision.latency.LatencyError` if no step was seen or its fit cannot be
    trusted."""
    if not isinstance(latency_s, str):
        return configured(latency_s, source)
    recorder = _Recorder()
    listen(recorder)
    servo_map = ServoMap(servo)
    wheel = STEP_SPEED * servo_map.max_speed_rad_s
    commands = (servo_map.pulses(wheel, wheel), servo_map.pulses(-wheel, -wheel),
                servo_map.stop_pulses)
    frames: list[Measurement] = []
    try:
        last_found = clock()

        def watch(done: Callable[[], bool]) -> None:
            """Track frames until `done()`; no position for `lost_tracking_s` is a lost
            robot, as in the loop."""
            nonlocal last_found
            while not done():
                m = next_measurement()
                if m is not None and m.found:
                    frames.append(m)
                    last_found = clock()
                elif clock() - last_found > lost_tracking_s:
                    raise SafetyStopError("lost the robot during the latency step: "
                                          + (m.reason if m is not None else "no frames"))

        def until(t: float) -> Callable[[], bool]:
            return lambda: clock() >= t

        # At rest: long enough, and frames enough to tell where (a loaded machine stalls).
        t_rest = clock() + REST_SEEN_S
        watch(lambda: clock() >= t_rest and len(frames) >= REST_FRAMES)
        slow = _slowness([m.t for m in frames])
        watch(until(t_rest + REST_SEEN_S * (slow - 1)))
        sent: list[tuple[Any, float]] = []
        moved = len(frames)
        for i, (left, right) in enumerate(commands):
            sent.append((("latency step", i), clock()))
            link.send(left, right, sent[-1][0])
            if i < len(commands) - 1:
                watch(until(sent[-1][1] + STEP_S * slow))
        stopped = len(frames)
        t_tail = sent[-1][1] + TAIL_S * slow
        watch(lambda: (clock() >= t_tail or _at_rest(frames[stopped:]))
              and len(frames) - moved >= MIN_FRAMES)
        link.stop()
    finally:
        listen(None)
    lead = one_way_latency_s(link.stats.rtt_ms()["p50"], link.loop_period_s) or 0.0

    def at_wheels(frame_id: Any, t_sent: float) -> float:
        ack = recorder.acks.get(frame_id)
        return t_sent if ack is None else ack.t_ack - lead

    trace = StepTrace(tuple(at_wheels(*s) for s in sent), np.array([m.t for m in frames]),
                      np.array([m.xy_m for m in frames], dtype=float).reshape(-1, 2))
    return robot_step_latency(trace, (servo.left_lag_s + servo.right_lag_s) / 2)


def _at_rest(frames: list[Measurement]) -> bool:
    """Whether the robot was seen moving in `frames` and the last `STILL_FRAMES` of them
    show it at rest."""
    xy = np.array([m.xy_m for m in frames], dtype=float).reshape(-1, 2)
    steps = np.hypot(*np.diff(xy, axis=0).T)
    return bool(steps.size > STILL_FRAMES and (steps > STILL_M).any()
                and (steps[-(STILL_FRAMES - 1):] < STILL_M).all())


def _slowness(stamps: list[float]) -> float:
    """How much longer than at 30 fps the steps must last for as many frames to see them:
    the frames' median interval over 1/30 s, 1 to `MAX_SLOWNESS`."""
    if len(stamps) < 3:
        return 1.0
    return float(np.clip(np.median(np.diff(stamps)) * 30.0, 1.0, MAX_SLOWNESS))
