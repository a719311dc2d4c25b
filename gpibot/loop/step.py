"""One frame through the host: frame -> tracker -> observer and controller -> command -> link.

`FrameProcessor.process` is the whole per-frame path, with a timestamp after each stage, so
the live loop, the benchmark and the tests all measure the same code. It reads the session
clock but keeps controller time separate: the controller sees ``t_ctrl`` (s since go) and
each measurement's age, both rounded to `quantum` (a power of two, so differences of
rounded times are exact and the observer's exact discretisation, cached by step length,
is reused across frames with the same interval). `gpibot replay` feeds the logged
``(t_ctrl, xy, age)`` back into a fresh controller and gets the same commands.

A frame older than `max_age_s` when the controller runs is not applied: the controller is
told the measurement is missing, and predicts.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from gpibot.control.unicycle import Command, UnicycleController
from gpibot.log import schemas as topics
from gpibot.log.records import (
    Record,
    command_payload,
    control_input_payload,
    estimate_payload,
    frame_payload,
    measurement_payload,
    reference_payload,
    truth_payload,
)
from gpibot.vision.camera import Frame
from gpibot.vision.pipeline import Measurement, VisionMeasurer

Send = Callable[[int, int, int], None]
"""Hands (left pulse, right pulse, frame number) to the link; must not block."""


def quantise(t: float, quantum: float) -> float:
    """`t` (s) rounded to a multiple of `quantum` (s); unchanged if `quantum` is 0."""
    return round(t / quantum) * quantum if quantum > 0 else t


@dataclass(frozen=True)
class Step:
    """What happened to one frame. Times are on the session clock (s)."""

    frame: Frame
    t_available: float
    t_start: float
    t_tracked: float
    t_controlled: float
    t_sent: float
    measurement: Measurement
    t_ctrl: float
    xy: tuple[float, float] | None
    age_s: float
    late: bool
    command: Command

    @property
    def host_s(self) -> float:
        """Host time from frame available to command handed to the link (s)."""
        return self.t_sent - self.t_available


Controlled = tuple[float, float, bool, "tuple[float, float] | None", Command]
"""What `FrameProcessor.control` returns: (t_ctrl s, age s, late, the position given or
None, the command)."""


class FrameProcessor:
    """The per-frame path of the loop (see the module docstring), for one robot.

    camera_latency_s: age a frame already had when it was stamped (added to every age).
    `measurer` may be None for a robot of a group, whose frames one tracker pass measures
    for all (`gpibot.loop.group_step.GroupProcessor`, which runs `control` and `send_command`
    of each robot's processor).
    """

    def __init__(self, measurer: VisionMeasurer | None, controller: UnicycleController,
                 send: Send, clock: Callable[[], float], *, quantum: float,
                 camera_latency_s: float, max_age_s: float) -> None:
        self.measurer, self.controller, self.send, self.clock = measurer, controller, send, clock
        self.quantum, self.camera_latency_s, self.max_age_s = quantum, camera_latency_s, max_age_s
        self.t_go: float | None = None
        self.last_position: tuple[float, float] | None = None
        """The controller's last position estimate (m), or before go where the tracker last
        saw the robot; the next frame's search starts there."""
        self.last_speed: float | None = None

    def go(self, t_go: float) -> None:
        """Controller time starts now: `t_go` (s, session clock)."""
        self.t_go = t_go

    def measure(self, frame: Frame) -> Measurement:
        """Track the robot in `frame`, searching first around the controller's last
        position estimate (or, before the first step, where the tracker last saw it)."""
        assert self.measurer is not None, "a group's frames are measured by GroupProcessor"
        return self.measurer.measure(frame, predict_xy=self.last_position,
                                     predict_speed_mps=self.last_speed)

    def process(self, frame: Frame, t_available: float) -> Step:
        """Run one frame through tracker, controller and link; needs `go` first."""
        t_start = self.clock()
        m = self.measure(frame)
        t_tracked = self.clock()
        t_ctrl, age, late, xy, cmd = self.control(frame, m, t_tracked)
        t_controlled = self.clock()
        self.send_command(cmd, frame.index)
        t_sent = self.clock()
        return Step(frame, t_available, t_start, t_tracked, t_controlled, t_sent, m, t_ctrl,
                    xy, age, late, cmd)

    def control(self, frame: Frame, m: Measurement, t_tracked: float,
                heading: bool = False) -> Controlled:
        """The controller's step on measurement `m` of `frame`, tracked at `t_tracked` (s,
        session clock): (t_ctrl s, age s, late, the position given or None, the command).
        `heading`: give the controller the tag's heading with the position (a group's
        robot; `given_heading`). Needs `go` first."""
        assert self.t_go is not None, "FrameProcessor.go() must be called first"
        t_ctrl = quantise(t_tracked - self.t_go, self.quantum)
        age = quantise(t_tracked - frame.t + self.camera_latency_s, self.quantum)
        late = m.found and age > self.max_age_s
        xy = m.xy_m if m.found and not late else None
        cmd = self.controller.step(t_ctrl, xy, age,
                                   heading=given_heading(xy, m) if heading else None)
        self.last_position = (float(cmd.position[0]), float(cmd.position[1]))
        self.last_speed = math.hypot(float(cmd.velocity[0]), float(cmd.velocity[1]))
        return t_ctrl, age, late, xy, cmd

    def send_command(self, cmd: Command, frame_index: int) -> None:
        """Hand `cmd`'s pulses for frame `frame_index` to the link (never waits)."""
        self.send(cmd.pulses[0], cmd.pulses[1], frame_index)


def given_heading(xy: tuple[float, float] | None, m: Measurement) -> float | None:
    """The heading (rad) a group's robot's controller is given with the position `xy` it
    was given (None: none) from measurement `m`: the tag's, with the position."""
    return None if xy is None else m.theta_rad


def frame_records(step: Step, skipped: int, robot: int | None = None) -> list[Record]:
    """The records of one frame through the loop (`skipped`: frames the loop passed over to
    take this one); the /truth record only on a simulated bench, whose frames carry the
    true pose. `robot`: a group's robot (1..N), whose records go under ``/robots/K`` and
    whose truth is the frame's K-th; None: the single robot's topics. Video frames are
    written apart (`SessionWriter.write_image`)."""
    f, cmd, k = step.frame, step.command, step.frame.index
    truth = f.truth if robot is None else f.truths[robot - 1] if f.truths else None
    records: list[Record] = [
        (topics.FRAME, f.t, frame_payload(k, f.t, step.t_available, step.t_start,
                                          step.t_tracked, step.t_controlled, step.t_sent,
                                          skipped)),
        (topics.MEASUREMENT, f.t, measurement_payload(k, step.measurement)),
        (topics.CONTROL_INPUT, step.t_controlled,
         control_input_payload(k, step.t_ctrl, step.xy, step.age_s, step.late,
                               None if robot is None else given_heading(step.xy,
                                                                         step.measurement))),
        (topics.COMMAND, step.t_sent, command_payload(k, cmd)),
        (topics.ESTIMATE, step.t_controlled,
         estimate_payload(k, step.t_ctrl, cmd.position, cmd.velocity)),
        (topics.REFERENCE, step.t_controlled, reference_payload(k, step.t_ctrl, cmd.reference)),
    ]
    if truth is not None:
        t_true = f.t if f.t_exposure is None else f.t_exposure
        records.append((topics.TRUTH, f.t, truth_payload(k, t_true, truth)))
    if robot is None:
        return records
    return [(topics.robot_topic(topic, robot), t, payload) for topic, t, payload in records]
