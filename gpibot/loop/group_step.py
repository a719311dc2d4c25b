"""One frame through the host for a group of robots: one tracker pass for all, a controller
per robot, the safety layer between the controllers and the links, a link per robot.

`GroupProcessor.process` is the group's per-frame path, built from each robot's
`gpibot.loop.step.FrameProcessor` (its `control` and `send_command`: the same quantised
controller time, ages and late-frame rule as a single robot's loop), with one `GroupMeasurer`
pass in place of each robot's own tracking (each controller is given its tag's heading with
its position: `FrameProcessor.control`'s `heading`). Between the controllers and the links
the safety layer (`gpibot.control.barrier.SafetyLayer`) may change some robots' unicycle
inputs; the controller of each such robot is told (`UnicycleController.override`), so that
its state is as if it had given them, and `gpibot replay` re-runs it from the logged values.

A robot that is stopped (a fault; or its controller not driving: waiting, resting) is not
stepped or steered: it is an obstacle the others keep clear of, held at zero input where it
was last estimated.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gpibot.clock import now
from gpibot.control.barrier import SafetyLayer, SafetyResult
from gpibot.loop.step import Controlled, FrameProcessor, Step
from gpibot.vision.camera import Frame
from gpibot.vision.group import GroupMeasurer, Prediction
from gpibot.vision.pipeline import Measurement


@dataclass(frozen=True)
class GroupStep:
    """What happened to one frame, for every robot (robot 1 first). Times are on the session
    clock (s); the stage times are the group's (one tracker pass, then every controller,
    the safety layer, then every link).

    steps: each robot's `Step`, None for a robot that is stopped; wanted: (N, 2) the
    unicycle inputs [u1 m/s, u2 rad/s] each controller gave (0 for a stopped robot); safety:
    what the safety layer did (None: no safety layer); solve_s: the safety layer's host time
    on a frame where it solved a QP (s), 0 on the others."""

    frame: Frame
    t_available: float
    t_start: float
    t_tracked: float
    t_controlled: float
    t_sent: float
    measurements: list[Measurement]
    steps: list[Step | None]
    wanted: np.ndarray
    safety: SafetyResult | None
    solve_s: float = 0.0

    @property
    def host_s(self) -> float:
        """Host time from frame available to the last command handed to a link (s)."""
        return self.t_sent - self.t_available

    def intervened(self, k: int) -> bool:
        """Whether the safety layer changed robot k's (0-based) input on this frame."""
        return self.safety is not None and bool(self.safety.intervened[k])


class GroupProcessor:
    """The per-frame path of a group (see the module docstring): `measurer` finds every
    robot, `robots` are the robots' processors (robot 1 first; their own measurers are not
    used), `safety` the safety layer (None: off), `clock` the bench's (the stage times);
    `host_clock` times the safety layer's work (`GroupStep.solve_s`): the session clock,
    which runs on in simulated time too, where the bench's clock stands still while the
    host works."""

    def __init__(self, measurer: GroupMeasurer, robots: Sequence[FrameProcessor],
                 safety: SafetyLayer | None, clock: Callable[[], float], *,
                 host_clock: Callable[[], float] = now) -> None:
        self.measurer, self.robots, self.safety, self.clock = measurer, list(robots), safety, clock
        self.host_clock = host_clock
        self._turn_rad_s = np.zeros(len(self.robots))
        """Each robot's turn rate (u2, rad/s) of the command last given, which is in force
        from the frame's exposure until this frame's command reaches the wheels."""

    @property
    def camera_latency_s(self) -> float:
        """The age a frame had when it was stamped (s), the same for every robot."""
        return self.robots[0].camera_latency_s

    @camera_latency_s.setter
    def camera_latency_s(self, value: float) -> None:
        for robot in self.robots:
            robot.camera_latency_s = value

    def go(self, t_go: float) -> None:
        """Controller time starts now for every robot: `t_go` (s, session clock)."""
        for robot in self.robots:
            robot.go(t_go)

    def measure(self, frame: Frame) -> list[Measurement]:
        """Every robot in `frame` (one tracker pass), each searched first around its
        controller's last position estimate, or where the tracker last saw it."""
        predictions = [None if r.last_position is None else
                       Prediction(r.last_position, r.last_speed) for r in self.robots]
        ms = self.measurer.measure_all(frame, predictions)
        for robot, m in zip(self.robots, ms, strict=True):
            if robot.t_go is None:
                _seen_at(robot, m)
        return ms

    def process(self, frame: Frame, t_available: float, running: Sequence[bool]) -> GroupStep:
        """Run one frame through the tracker, the controllers of the robots `running`
        (robot 1 first), the safety layer and the links; needs `go` first."""
        t_start = self.clock()
        ms = self.measure(frame)
        t_tracked = self.clock()
        n = len(self.robots)
        controlled = [robot.control(frame, m, t_tracked, heading=True) if run else None
                      for robot, m, run in zip(self.robots, ms, running, strict=True)]
        for robot, m, c in zip(self.robots, ms, controlled, strict=True):
            if c is None:  # a stopped robot is an obstacle where the camera sees it
                _seen_at(robot, m)
        wanted = np.zeros((n, 2))
        moving = np.zeros(n, bool)
        poses = np.zeros((n, 3))
        for k, (robot, c) in enumerate(zip(self.robots, controlled, strict=True)):
            if c is not None and c[4].mode == "run":
                wanted[k] = (c[4].u1, c[4].u2)
                moving[k] = True
            assert robot.last_position is not None, "every robot is found before go"
            poses[k] = (*robot.last_position, self._heading(k, ms[k], c))
        result = None
        solve_s = 0.0
        if self.safety is not None:
            t0 = self.host_clock()
            result = self.safety.filter(poses, wanted, moving)
            solve_s = self.host_clock() - t0 if result.solved else 0.0
            for k in map(int, np.flatnonzero(result.intervened & moving)):
                c = controlled[k]
                assert c is not None
                u1, u2 = result.inputs[k]
                cmd = self.robots[k].controller.override(c[4], float(u1), float(u2))
                controlled[k] = (*c[:4], cmd)
        t_controlled = self.clock()
        for k, (robot, c) in enumerate(zip(self.robots, controlled, strict=True)):
            if c is not None:
                robot.send_command(c[4], frame.index)
            self._turn_rad_s[k] = 0.0 if c is None else c[4].u2
        t_sent = self.clock()
        steps = [None if c is None else
                 Step(frame, t_available, t_start, t_tracked, t_controlled, t_sent, m, c[0],
                      c[3], c[1], c[2], c[4])
                 for m, c in zip(ms, controlled, strict=True)]
        return GroupStep(frame, t_available, t_start, t_tracked, t_controlled, t_sent, ms,
                         steps, wanted, result, solve_s)

    def _heading(self, k: int, m: Measurement,
                 controlled: Controlled | None) -> float:
        """Robot k's (0-based) heading (rad) when this frame's command reaches its wheels,
        for the safety layer: the tag's measured heading advanced over the measurement's age
        and the command delay at the turn rate last given; without a fresh measurement the
        controller's own heading.

        The controller's heading is dead-reckoned from its commanded turn rates at low speed
        (module doc of `gpibot.control.unicycle`), which a robot the layer slows or turns on
        the spot does not follow exactly (the servos' deadband, pulse steps and lag): drifts
        of 0.3 rad were seen on an 8-robot swap, moving each barrier point by 15 mm, enough
        for a pair's centres to come inside the safety distance while the layer held the
        points it believed apart. The tag's heading is good to a few mrad."""
        robot = self.robots[k]
        if controlled is None or m.theta_rad is None or controlled[3] is None:
            return robot.controller.heading_rad
        ahead = controlled[1] + robot.controller.command_delay_s
        return float(m.theta_rad + self._turn_rad_s[k] * ahead)


def _seen_at(robot: FrameProcessor, m: Measurement) -> None:
    """Where a robot whose controller is not stepped (before go, or stopped) was last seen:
    its search window's centre and, for the safety layer, its place (m)."""
    if m.found and m.xy_m is not None:
        robot.last_position = (float(m.xy_m[0]), float(m.xy_m[1]))
