"""The calibration session: drive the programme under the camera, record, fit.

Safety, checked on every frame: the robot must stay inside the arena and inside the 1 m
square centred where it was found; a camera that gives no position for
`safety.lost_tracking_s` and a link that acknowledges nothing for `safety.lost_link_s` end
the session; so do Ctrl-C (the `stop` event) and the 90 s limit of robot time. However it
ends, the robot is sent stop (`Rig.close`).

It runs on the loop's benches (`gpibot.loop.bench.Bench`): the simulated bench in
simulated time, or the robot and camera the config names, in real time at the loop's
real-time priority. The bench owns the clock, the link and the frames, as for `gpibot run`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field

from gpibot.calibrate.fit import Observations, PlantFit, fit_plant
from gpibot.calibrate.programme import (
    STOP,
    TRIM_LIMIT_UNITS,
    Homing,
    Step,
    duration,
    programme,
)
from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.core import Ack
from gpibot.loop.bench import Bench
from gpibot.loop.config import RunConfig
from gpibot.loop.safety import SafetyStopError, SafetyWatch
from gpibot.loop.session import open_bench
from gpibot.vision.pipeline import Measurement, VisionMeasurer
from gpibot.vision.sim_webcam import SimWebcam

MAX_ROBOT_S = 90.0
"""A calibration drives the robot at most this long (s)."""
SQUARE_HALF_M = 0.5
"""... and within this far of where it was found, along x and y (a 1 m square)."""
HOME_AFTER_M = 0.15
"""After a step that left the robot farther than this from home (m), it drives back."""
HOMING_MAX_S = 8.0
MOVE_CHECK_STEPS = 3
"""After the first steps (rest and the two fastest spins) the robot must have moved ..."""
MIN_TURN_RAD = 0.3
MIN_MOVE_M = 0.01


class CameraLostError(GpibotError):
    """The camera lost the robot during the calibration."""


class CalibrationInterruptedError(GpibotError):
    """Ctrl-C or SIGTERM during the calibration; nothing was fitted or written."""


class Rig:
    """A bench opened for the calibration: its camera tracking the robot, its link
    handshaken, and the trims the robot holds (`trims`: None for a firmware without the
    TRIM frame, version 2, whose trims are its TrimL/TrimR constants). Times are the
    bench's clock (s)."""

    def __init__(self, bench: Bench, say: Callable[[str], None] = lambda msg: None) -> None:
        self.bench = bench
        camera = bench.camera(say)
        self.source = camera.source
        try:
            self.measurer = VisionMeasurer(camera.floor, camera.tracker)
            self.link = bench.open_link()
        except BaseException:
            self.source.close()
            bench.close()
            raise
        try:
            self.version = self.link.handshake()
            self.trims = (self.link.store_trims(None, None).trims
                          if self.version >= p.TRIMS_SINCE else None)
            self.frames = bench.frames(camera)
        except BaseException:
            self.link.close()
            self.source.close()
            bench.close()
            raise

    def now(self) -> float:
        """The bench's clock (s)."""
        return self.bench.now()

    def camera_latency_s(self, configured: float | str) -> float:
        """The camera latency to take off the frames' stamps (s): `configured`
        (`camera.latency_s`) if a number; with auto, the simulated webcam's own frame delay
        (the simulated bench knows it), else 0 (only `gpibot run`'s start sequence measures
        it, with the robot step)."""
        if not isinstance(configured, str):
            return configured
        return self.source.faults.frame_delay_s if isinstance(self.source, SimWebcam) else 0.0

    def send(self, left: int, right: int) -> None:
        """Make (left, right) PULSOUT widths the latest command."""
        self.link.send(left, right)

    def frame(self, timeout_s: float) -> Measurement | None:
        """The next frame, tracked; None if none came within `timeout_s` (s) or the camera
        has ended (`ended`)."""
        d = self.frames.take(timeout_s)
        return None if d is None else self.measurer.measure(d.frame)

    @property
    def ended(self) -> bool:
        """The camera source has ended or failed."""
        return self.frames.closed

    def acks(self) -> list[Ack]:
        """Commands acknowledged since the last call."""
        return self.link.acks()

    def close(self) -> None:
        """Stop the robot (until acknowledged, within the link's close timeout), close
        all."""
        try:
            self.link.close()
        finally:
            self.frames.stop()
            self.source.close()
            self.bench.close()

    def store_trims(self, left: int, right: int) -> p.Trims:
        """After `close`: connect again, store the trims in the robot's EEPROM, disconnect."""
        link = self.bench.open_link()
        try:
            link.handshake()
            return link.store_trims(left, right)
        finally:
            link.close()


def open_rig(cfg: RunConfig, stack: ExitStack,
             say: Callable[[str], None] = lambda msg: None) -> tuple[Rig, str]:
    """The bench of `cfg`, opened (`Rig`), and the scheduling its session runs under.

    The simulated bench runs flat out in simulated time, at normal priority. A device bench
    runs in real time, and like `gpibot run` at `cfg.realtime_priority` where the system
    permits it (`gpibot.loop.priority`): entered on `stack` before the link and capture
    threads start, so that they inherit it, and left when `stack` closes. The robot on the
    simulated bench is put down in the middle of the arena."""
    a = cfg.arena_m
    bench = open_bench(cfg, cfg.trajectory.build(), simulated_time=cfg.simulated,
                       start=((a[0] + a[1]) / 2, (a[2] + a[3]) / 2, 0.0))
    scheduling = stack.enter_context(bench.scheduling())
    return Rig(bench, say), scheduling


@dataclass
class Recording:
    """What the session observed: acks (t_sent, t_ack, left, right), poses (t, x, y, theta
    or None), the robot time driven (s), the firmware's protocol version, and the log of
    what happened (messages), and the camera latency the fit takes off the poses' stamps.
    `steps`: (label, start, end) of each programme step as held (s, the bench's clock); the
    robot time outside them is the robot's detection and the homing."""

    acks: list[tuple[float, float, int, int]] = field(default_factory=list)
    poses: list[tuple[float, float, float, float | None]] = field(default_factory=list)
    robot_s: float = 0.0
    version: int = 0
    events: list[str] = field(default_factory=list)
    camera_latency_s: float = 0.0
    steps: list[tuple[str, float, float]] = field(default_factory=list)


class _Session:
    def __init__(self, cfg: RunConfig, rig: Rig, stop: threading.Event,
                 progress: Callable[[float], None]) -> None:
        self.cfg, self.rig, self.stop, self.progress = cfg, rig, stop, progress
        self.rec = Recording(version=rig.version,
                             camera_latency_s=rig.camera_latency_s(cfg.camera.latency_s))
        self.t_go = rig.now()
        self.last_found = rig.now()
        self.watch = SafetyWatch(cfg.safety.lost_link_s)
        self.watch.heard(rig.now())
        self.pose: tuple[float, float, float] | None = None
        self.pose_t = 0.0  # the pose's frame time (s)
        self.home: tuple[float, float] | None = None  # where the robot was found
        self.homing: Homing | None = None
        self.turned = 0.0
        self.moved = 0.0

    def frame(self) -> Measurement:
        """Take one frame, collect acks, apply every safety rule."""
        if self.stop.is_set():
            raise CalibrationInterruptedError("calibration interrupted (Ctrl-C or SIGTERM): "
                                              "the robot was stopped, nothing was fitted or "
                                              "written")
        s = self.cfg.safety
        m = self.rig.frame(s.lost_tracking_s)
        now = self.rig.now()
        for a in self.rig.acks():
            self.rec.acks.append((a.t_sent, a.t_ack, a.left, a.right))
            self.watch.heard(a.t_ack)
        self.watch.check(now, self.rig.link, self.rig.frames.error, None)
        if m is None:
            raise CameraLostError("the camera source ended during the calibration"
                                  if self.rig.ended else
                                  f"the camera gave no frame for {s.lost_tracking_s:g} s")
        if m.xy_m is None:
            if now - self.last_found > s.lost_tracking_s:
                raise CameraLostError(
                    f"the camera lost the robot: no position for {now - self.last_found:.2f} "
                    f"s at {now - self.t_go:.1f} s into the calibration (limit "
                    f"{s.lost_tracking_s:g} s; last frame: {m.reason or 'not found'}); is the "
                    f"marker in view and lit?")
            return m
        if m.theta_rad is None:
            raise GpibotError("calibrate servos needs the marker's heading: the tracker found "
                              "a disc, which has none; use a fiducial (ArUco or AprilTag) "
                              "tracker")
        self.last_found = now
        self.rec.poses.append((m.t, m.xy_m[0], m.xy_m[1], m.theta_rad))
        x, y = m.xy_m
        if self.home is None:
            return m
        if self.pose is not None:
            dth = m.theta_rad - self.pose[2]
            self.turned += abs(math.atan2(math.sin(dth), math.cos(dth)))
            self.moved = max(self.moved, math.dist((x, y), self.home))
        self.pose, self.pose_t = (x, y, m.theta_rad), m.t
        arena = self.cfg.arena_m
        if not (arena[0] <= x <= arena[1] and arena[2] <= y <= arena[3]):
            raise SafetyStopError(f"safety stop: the robot left the arena at ({x:.3f}, "
                                  f"{y:.3f}) m (arena_m {list(arena)})")
        if max(abs(x - self.home[0]), abs(y - self.home[1])) > SQUARE_HALF_M:
            raise SafetyStopError(f"safety stop: the robot left its 1 m square around "
                                  f"({self.home[0]:.3f}, {self.home[1]:.3f}) m at ({x:.3f}, "
                                  f"{y:.3f}) m")
        return m

    def detect(self) -> None:
        s = self.cfg.safety
        start, run = self.rig.now(), 0
        while run < s.detect_frames:
            self.rig.send(STOP, STOP)
            if self.rig.now() - start > s.detect_timeout_s:
                raise CameraLostError(f"robot not found: {run} consecutive detections of "
                                      f"{s.detect_frames} within {s.detect_timeout_s:g} s; is "
                                      f"the marker in view and lit?")
            self.last_found = self.rig.now()
            m = self.frame()
            run = run + 1 if m.xy_m is not None else 0
        assert m.xy_m is not None and m.theta_rad is not None
        self.home = m.xy_m
        self.pose, self.pose_t = (*m.xy_m, m.theta_rad), m.t
        c = self.cfg.controller
        self.homing = Homing(self.home, c.wheel_radius_m, c.wheelbase_m)
        self.rec.events.append(f"robot found at ({self.home[0]:.3f}, {self.home[1]:.3f}) m")
        self.t_go = self.rig.now()

    def hold(self, step: Step) -> None:
        start = self.rig.now()
        try:
            while self.rig.now() < start + step.seconds:
                self.rig.send(step.left, step.right)
                self.frame()
                self.tick()
        finally:
            self.rec.steps.append((step.label, start, self.rig.now()))

    def tick(self) -> None:
        self.rec.robot_s = self.rig.now() - self.t_go
        self.progress(min(self.rec.robot_s / self.planned, 1.0))
        if self.rec.robot_s > MAX_ROBOT_S:
            raise _OutOfTimeError

    def go_home(self) -> None:
        assert self.pose is not None and self.homing is not None
        homing = self.homing
        if homing.distance(*self.pose[:2]) < HOME_AFTER_M:
            return
        self.rec.events.append(f"homing from {1e3 * homing.distance(*self.pose[:2]):.0f} mm")
        until = self.rig.now() + HOMING_MAX_S
        while self.rig.now() < until:
            cmd = homing.pulses(self.pose_t, *self.pose)
            if cmd is None:
                return
            self.rig.send(*cmd)
            self.frame()
            self.tick()
        raise SafetyStopError(
            f"safety stop: homing did not bring the robot back within {HOMING_MAX_S:g} s "
            f"({1e3 * homing.distance(*self.pose[:2]):.0f} mm away, with the stops taken "
            f"{homing.forward_units:+.0f} units forward and {homing.turn_units:+.0f} units "
            f"turning, of the {TRIM_LIMIT_UNITS:g} allowed); check that both wheels turn "
            f"freely and grip the floor, and that each servo stops within 10 units of 750 "
            f"(centre it, or store trims with gpibot link trim)")

    def run(self, steps: list[Step]) -> None:
        self.planned = duration(steps)
        self.detect()
        for k, step in enumerate(steps):
            self.hold(step)
            if k + 1 == MOVE_CHECK_STEPS and self.turned < MIN_TURN_RAD and \
                    self.moved < MIN_MOVE_M:
                raise SafetyStopError(
                    f"safety stop: the robot does not move: after {self.rec.robot_s:.1f} s of "
                    f"spins at 650 and 850 it turned {math.degrees(self.turned):.0f} deg and "
                    f"moved {1e3 * self.moved:.0f} mm; are the servos powered (Boe-Bot "
                    f"switch at 2) and the wheels on the floor?")
            if step.home_after:
                self.go_home()


class _OutOfTimeError(Exception):
    """The 90 s limit: end the programme and fit what was recorded."""


def record(cfg: RunConfig, rig: Rig, *, step_s: float = 0.8,
           stop: threading.Event | None = None,
           progress: Callable[[float], None] = lambda f: None,
           steps: list[Step] | None = None) -> Recording:
    """Drive the programme on `rig` and record it; the robot is stopped however it ends.
    `steps` replaces the programme (`programme(step_s)`), homing between them as usual."""
    session = _Session(cfg, rig, stop or threading.Event(), progress)
    try:
        session.run(programme(step_s) if steps is None else steps)
        session.rec.events.append("programme complete")
    except _OutOfTimeError:
        session.rec.events.append(f"stopped at the {MAX_ROBOT_S:g} s limit")
    finally:
        rig.close()
    return session.rec


def fit_recording(cfg: RunConfig, rec: Recording) -> PlantFit:
    """Fit the plant to a recording (raises NotIdentifiableError with the reason)."""
    obs = Observations.build(rec.acks, rec.poses, rec.camera_latency_s)
    return fit_plant(obs, cfg.controller.wheel_radius_m, cfg.controller.wheelbase_m)
