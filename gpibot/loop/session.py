"""`run_session`: the bench loop around the robot, from link check to a closed log.

The session runs on a `gpibot.loop.bench.Bench`, which owns the clock, the robot link and
the next frame; nothing here knows whether time is real or simulated. In real time: the
capture thread fills the latest-frame slot (`capture.py`); the link's own thread owns the
port and answers the Stamp (`gpibot.link.link`); the log's thread writes MCAP
(`gpibot.log.writer`); this function's thread runs the start sequence, then, for every
frame, tracker, observer and controller, and hands the command to the link without waiting.
In simulated time (`gpibot.loop.simulated_bench.SimTimeBench`) waiting for a frame or an
acknowledgement advances the bench's clock instead.

Start sequence, each step an event in the log:

1. link: open the port, handshake (the firmware's protocol version), then a few stop
   commands must be acknowledged (round-trip times are logged);
2. detect: the camera must find the robot in `detect_frames` consecutive frames;
3. clutch: the robot is held still for `clutch_s`, still tracked and not moving by more
   than `max_still_motion_m`. The controller's start-offset blend (`start_blend_s`) and the
   observer's reset on the first measurement then do what the paper's clutch (eq. 12) does
   for the generator: no jump, no peaking reaches the wheels;
3b. gains: the frame interval, latency and position noise measured over the clutch choose
   `controller.gains: auto` (docs/math/gains.md); a reference the loop cannot follow at
   them is refused here, before the robot moves;
4. go: controller time starts.

Safety: Ctrl-C, SIGTERM (the caller sets `stop`), an exception, no position for
`lost_tracking_s`, or the link gone or silent for `lost_link_s`: the robot is sent stop,
the link closes (stop repeated until acknowledged), the log is closed, and the reason is
the session's last event.

A group (`robots:`, docs/group.md) is the same session over a list of robots: one camera
and one tracker pass per frame (`gpibot.loop.group_step.GroupProcessor`), a controller and
a link (each on its own thread) per robot, and the safety layer between the controllers and
the links. The start sequence finds every robot, checks every link and holds every robot
still; the roll call (`gpibot.loop.roll_call`, `group.roll_call`) has each port turn its
robot and back, and refuses a port that turned any tag but its robot's; robot 1's
latency step measures the camera's latency for all (it is the camera's); each robot's gains
are chosen from its own clutch and link; then all go together. Lost
tracking or a lost link stops that robot only (`group.on_fault: hold`: the others keep clear
of where it stopped) or every robot (`stop-all`); camera, log, Ctrl-C and errors stop all.
"""

from __future__ import annotations

import contextlib
import math
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gpibot import __version__
from gpibot.clock import Clock, now
from gpibot.config import to_dict
from gpibot.control.barrier import SafetyLayer
from gpibot.control.gain_rule import measure_conditions
from gpibot.control.group import check_references, check_separation, group_trajectories
from gpibot.control.trajectory import Feasibility, Trajectory, TrajectoryError, check_feasible
from gpibot.control.unicycle import UnicycleConfig, UnicycleController
from gpibot.errors import GpibotError
from gpibot.link.api import RobotLink
from gpibot.link.check import command_delay_s
from gpibot.link.core import Ack, LinkStats
from gpibot.link.versions import check_constants, describe_constants, ensure_trims
from gpibot.log import schemas as topics
from gpibot.log.records import (
    ack_payload,
    event_payload,
    group_safety_payload,
    link_stats_payload,
    measurement_payload,
    safety_payload,
)
from gpibot.log.writer import SessionWriter
from gpibot.loop.bench import Bench, BenchCamera, Frames, RealBench
from gpibot.loop.config import RunConfig, robot_controller, robot_trims
from gpibot.loop.group_step import GroupProcessor, GroupStep
from gpibot.loop.latency_step import camera_latency
from gpibot.loop.metrics import CameraFigures, GroupFigures, RunSummary, SessionMetrics
from gpibot.loop.publish import LoopFrame, Publish, link_counters
from gpibot.loop.roll_call import check_roll_call, roll_call
from gpibot.loop.safety import SafetyStopError, SafetyWatch, check_sources
from gpibot.loop.simulated_bench import SimBench, SimTimeBench
from gpibot.loop.status import StatusLine
from gpibot.loop.step import FrameProcessor, Step, frame_records, quantise
from gpibot.stop import stop_reason
from gpibot.vision.calibration import save_floor
from gpibot.vision.camera import Frame, FrameSource
from gpibot.vision.group import GroupMeasurer
from gpibot.vision.latency import LatencyEstimate
from gpibot.vision.pipeline import Measurement, VisionMeasurer
from gpibot.vision.render import Pose


class _StopRequestedError(Exception):
    """Ctrl-C or SIGTERM: the caller set the `stop` event."""


@dataclass
class RunResult:
    """How a session ended: `reason` in words, `safety_stop` if it was a `SafetyStopError`,
    the summary (`RunSummary.to_json` is the --json object) and where the log is."""

    summary: RunSummary
    reason: str
    safety_stop: bool
    log_path: Path | None


def log_path_for(pattern: str, started: datetime) -> Path | None:
    """The log path from the config's pattern ({start} -> UTC time); None for no log.

    A timestamped name never overwrites an earlier session (two runs in one second get
    ``-1``, ``-2``, ...); an explicit path is the user's to overwrite.
    """
    if not pattern:
        return None
    path = Path(pattern.replace("{start}", started.strftime("%Y%m%dT%H%M%SZ")))
    if "{start}" in pattern:
        stem, n = path.stem, 0
        while path.exists():
            n += 1
            path = path.with_name(f"{stem}-{n}{path.suffix}")
    return path


def references(cfg: RunConfig) -> list[Trajectory]:
    """Each robot's reference, robot 1 first: the `trajectory` section's for one robot; for
    a group, `group_trajectories` (group.kind, each robot's own `robots[i].trajectory`)."""
    if cfg.n_robots == 1:
        return [cfg.trajectory.build()]
    return group_trajectories(cfg.group, cfg.trajectory, cfg.n_robots, cfg.arena_m,
                              [r.trajectory for r in cfg.robots])


def robot_names(cfg: RunConfig, urls: Sequence[str]) -> list[str]:
    """The robots as messages name them: ``robot 2 (marker 7, fakebot://...)``; one
    robot: ``robot``."""
    if cfg.n_robots == 1:
        return ["robot"]
    return [f"robot {k + 1} (marker {r.marker_id}, {url})"
            for k, (r, url) in enumerate(zip(cfg.robots, urls, strict=True))]


def run_session(cfg: RunConfig, *, bench: Bench | None = None,
                stop: threading.Event | None = None, status: StatusLine | None = None,
                say: Callable[[str], None] = lambda msg: None,
                command_line: str = "", publish: Publish | None = None,
                log_tee: Callable[[str, int, bytes], None] | None = None) -> RunResult:
    """Run the bench loop as `cfg` says until the duration, `stop`, or a safety stop.

    `bench`: what to run on (default: the one `cfg` describes, in real time, opened by the
    session: `open_bench`); the session closes it. `publish`, if given, is handed each
    frame's `LoopFrame` (for `gpibot run --view`; one per robot per frame for a group);
    `log_tee` every log message as written (`SessionWriter.tee`, for --foxglove)."""
    stop = stop or threading.Event()
    status = status or StatusLine(False)
    trajectories = references(cfg)
    names = robot_names(cfg, bench.urls if bench is not None else
                        [r.port for r in cfg.robots])
    controllers = [robot_controller(cfg, k) for k in range(cfg.n_robots)]
    if cfg.n_robots == 1:
        feasibility = [check_feasible(trajectories[0], cfg.controller.limits(cfg.arena_m))]
    else:
        feasibility = check_references(cfg.group, trajectories,
                                       [c.limits(cfg.arena_m) for c in controllers], names)
        check_separation([(t.start_pose()[0], t.start_pose()[1]) for t in trajectories],
                         cfg.group.safety.safety_distance_m, names)
    duration = cfg.duration_s if cfg.duration_s > 0 else max(t.horizon for t in trajectories)
    started = datetime.now(timezone.utc)
    path = log_path_for(cfg.log.path, started)
    clock: Clock = bench.now if bench is not None else now
    with contextlib.ExitStack() as stack:
        log = SessionWriter(path, clock=clock, flush_s=cfg.log.flush_s, tee=log_tee,
                            robots=cfg.n_robots) if path else None
        if log is not None:
            stack.callback(log.close)
            log.attach("config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False).encode(),
                       "application/yaml")
            log.metadata("gpibot", {"version": __version__, "python": sys.version.split()[0],
                                    "command": command_line, "started_utc": started.isoformat(),
                                    "simulated": str(cfg.simulated)})
        kind = type(bench) if bench is not None else bench_for(cfg)
        robots = [_Robot(k + 1, None if cfg.n_robots == 1 else cfg.robots[k].marker_id,
                         names[k], trajectory, c, UnicycleController(c, trajectory),
                         SessionMetrics(cfg.settle_s, kind.error_basis),
                         SafetyWatch(cfg.safety.lost_link_s), feasibility=f)
                  for k, (trajectory, c, f) in enumerate(zip(trajectories, controllers,
                                                             feasibility, strict=True))]
        loop = _Loop(cfg, kind, robots, log, clock, stop, status, say, duration)
        loop.bench = bench
        loop.publish = publish
        what = (trajectories[0].name if len(robots) == 1 else
                f"{len(robots)} robots, group {cfg.group.kind}")
        loop.event("start", f"gpibot {__version__}: {kind.label}, {what} for {duration:g} s",
                   peak_reference_wheel_speed_rad_s=max(f.peak_wheel_speed_rad_s
                                                        for f in feasibility))
        reason, safety = loop.run()
        log_error = log.close() if log is not None else None
        summary = loop.summary(reason, safety, str(path) if path else None, log_error)
    return RunResult(summary, reason, safety, path)


def bench_for(cfg: RunConfig) -> type[Bench]:
    """The kind of real-time bench `cfg` describes: the simulated bench for the sim://
    camera, else the robot and camera the config names."""
    return SimBench if cfg.simulated else RealBench


def open_bench(cfg: RunConfig, trajectory: Trajectory | Sequence[Trajectory], *,
               simulated_time: bool = False, start: Pose | None = None) -> Bench:
    """The bench `cfg` describes (`bench_for`), or with `simulated_time` the simulated bench
    in simulated time (`SimTimeBench`; the config must describe the simulated bench).
    `trajectory`: the robot's reference, or each robot's (`references`), where the
    simulated robots are put down; `start`: where a single simulated robot is put down
    (m, m, rad; default the trajectory's start pose)."""
    if cfg.simulated and len(cfg.sim.port_drives) not in (0, cfg.n_robots):
        raise GpibotError(f"sim.port_drives: {list(cfg.sim.port_drives)} names "
                          f"{len(cfg.sim.port_drives)} robots, the bench has {cfg.n_robots}")
    if simulated_time:
        if not cfg.simulated:
            raise GpibotError(f"camera.source {cfg.camera.source!r}: simulated time needs the "
                              "simulated bench (a sim:// camera and a fakebot:// port)")
        return SimTimeBench(cfg, trajectory, start=start)
    if cfg.simulated:
        return SimBench(cfg, trajectory, now, start=start)
    return RealBench(cfg)


@dataclass
class _Robot:
    """What belongs to one robot on the bench: its number (1..N), tag and name in messages,
    its reference and controller, the session's figures of it, the watch on its link, and,
    once the link is up, the link itself and its per-frame processor."""

    number: int
    marker_id: int | None
    """Its tag (None: a single robot, whose tag the tracker config names)."""
    name: str
    trajectory: Trajectory
    settings: UnicycleConfig
    """Its controller's settings (`robot_controller`: its servo fragment's, if any)."""
    controller: UnicycleController
    metrics: SessionMetrics
    watch: SafetyWatch
    feasibility: Feasibility
    link: RobotLink | None = None
    processor: FrameProcessor | None = None
    final_stats: LinkStats = field(default_factory=LinkStats)
    """The link's counters when it closed."""
    last_found: float = -math.inf
    fault: str | None = None
    """Why this robot of a group was stopped while the others went on (None: it was not)."""
    resets_seen: int = 0
    goal_reached_s: float | None = None
    """Since when it has been within `GOAL_TOLERANCE_M` of its reference's end (s since go;
    None: it is not there)."""


GOAL_TOLERANCE_M = 0.02
"""A robot of a group is at its goal within this distance of its reference's end (m)."""


class _Loop:
    """The state of one session; see `run_session`. Nothing here knows whether the bench is
    simulated: what differs is behind `Bench`."""

    publish: Publish | None = None
    on_ack: Callable[[Ack], None] | None = None
    """Also handed each of robot 1's acknowledgements (the latency step listens)."""
    latency: LatencyEstimate | None = None

    def __init__(self, cfg: RunConfig, kind: type[Bench], robots: list[_Robot],
                 log: SessionWriter | None, clock: Clock, stop: threading.Event,
                 status: StatusLine, say: Callable[[str], None], duration: float) -> None:
        self.cfg, self.kind, self.robots = cfg, kind, robots
        self.log, self.clock, self.stop, self.status, self.say = log, clock, stop, status, say
        self.duration = duration
        self.group = len(robots) > 1
        self.group_figures = GroupFigures(cfg.group, len(robots))
        self.bench: Bench | None = None
        self.measurer: VisionMeasurer | GroupMeasurer | None = None
        self.source: FrameSource | None = None
        self.frames: Frames | None = None
        self.t_go: float | None = None
        self._last_stats = -math.inf
        self.scheduling = "normal (the loop did not start)"
        self.step = "link"
        """The start sequence's step under way (until go)."""

    @property
    def robot(self) -> _Robot:
        """Robot 1 (the only one, unless a group)."""
        return self.robots[0]

    # ---- log helpers -------------------------------------------------------------------

    def event(self, kind: str, message: str, **data: Any) -> None:
        """Log an event (`kind`, `message`, JSON-ready `data`) and tell the user."""
        if self.log is not None:
            now = self.clock()
            self.log.write(topics.EVENT, now, event_payload(now, kind, message, data))
        self.say(message)

    def robot_event(self, robot: _Robot, kind: str, message: str, **data: Any) -> None:
        """An event about one robot: a group's names the robot and carries its number."""
        if self.group:
            self.event(kind, f"{robot.name}: {message}", robot=robot.number, **data)
        else:
            self.event(kind, message, **data)

    def _write(self, topic: str, t: float, payload: Mapping[str, Any]) -> None:
        if self.log is not None:
            self.log.write(topic, t, payload)

    def _topic(self, base: str, robot: _Robot) -> str:
        return topics.robot_topic(base, robot.number if self.group else None)

    # ---- the session --------------------------------------------------------------------

    def run(self) -> tuple[str, bool]:
        """Start, loop, stop. Returns (reason, safety_stop); re-raises other errors after
        stopping the robots."""
        reason, safety = "error", True
        try:
            if self.bench is None:
                self.bench = open_bench(self.cfg, [r.trajectory for r in self.robots])
            for robot, name in zip(self.robots, robot_names(self.cfg, self.bench.urls),
                                   strict=True):
                robot.name = name
            # The camera first: a calibration may take seconds, and the link check should
            # be fresh when the robot is looked for.
            camera, measurer = self._open_camera(self.bench)
            self.measurer = measurer
            # The threads started in here inherit the priority (Linux): the link's and the
            # capture's, which the control thread waits on. At normal priority a browser
            # preempts them while they hold the interpreter lock that it needs
            # (docs/view.md).
            with self.bench.scheduling() as scheduling:
                self.scheduling = scheduling
                self.event("scheduling", f"control, link and capture threads: {scheduling}")
                for k, robot in enumerate(self.robots):
                    link = self._start_link(self.bench, k, robot)
                    robot.processor = FrameProcessor(
                        measurer if isinstance(measurer, VisionMeasurer) else None,
                        robot.controller, link.send, self.clock,
                        quantum=self.cfg.time_quantum_s,
                        camera_latency_s=self.cfg.camera.told_latency_s,
                        max_age_s=self.cfg.camera.max_age_s)
                self.frames = frames = self.bench.frames(camera)
                processor = self._processor(measurer)
                self.step = "detect"
                first = self._detect(processor, frames)
                self.step = "clutch"
                still = self._clutch(processor, frames, first)
                if self.group and self.cfg.group.roll_call:
                    self.step = "roll call"
                    self._roll_call(processor, frames, still)
                self.step = "camera latency"
                self._measure_latency(processor, frames)
                self.step = "gains"
                for k, robot in enumerate(self.robots):
                    self._choose_gains(robot, processor, [m[k] for m in still])
                reason = self._drive(processor, frames)
            safety = False
        except SafetyStopError as exc:
            reason = str(exc)
        except (_StopRequestedError, KeyboardInterrupt):
            reason, safety = stop_reason(self.stop), False
        except BaseException as exc:
            reason = f"{type(exc).__name__}: {exc}"
            self._shutdown(reason)
            raise
        self._shutdown(reason)
        return reason, safety

    def _processor(self, measurer: VisionMeasurer | GroupMeasurer
                   ) -> FrameProcessor | GroupProcessor:
        """Robot 1's processor, or the group's around every robot's and the safety layer
        (none when `group.safety.method` is off)."""
        if isinstance(measurer, VisionMeasurer):
            assert self.robot.processor is not None
            return self.robot.processor
        c = self.robot.settings
        settings = self.cfg.group.safety
        layer = None if settings.method == "off" else SafetyLayer(
            settings, self.cfg.arena_m, c.wheel_radius_m, c.wheelbase_m,
            min(r.controller.wheel_limit for r in self.robots))
        processors = [r.processor for r in self.robots]
        assert all(p is not None for p in processors)
        return GroupProcessor(measurer, processors, layer, self.clock)  # type: ignore[arg-type]

    # ---- the start sequence -------------------------------------------------------------

    def _open_camera(self, bench: Bench) -> tuple[BenchCamera, VisionMeasurer | GroupMeasurer]:
        camera = bench.camera(self.say)
        self.source = source = camera.source
        floor = camera.floor
        self.event("camera", f"camera: {source!r}, floor calibration residual "
                   f"{floor.residual_rms_mm:.2f} mm rms", source=source.url,
                   floor_residual_rms_mm=floor.residual_rms_mm)
        if self.log is not None:
            with tempfile.TemporaryDirectory() as tmp:
                save_floor(Path(tmp) / "floor.yaml", floor, source=camera.floor_origin)
                self.log.attach("floor.yaml", (Path(tmp) / "floor.yaml").read_bytes(),
                                "application/yaml")
        if self.group:
            return camera, GroupMeasurer(floor, camera.tracker,
                                         [r.marker_id or 0 for r in self.robots])
        return camera, VisionMeasurer(floor, camera.tracker)

    def _start_link(self, bench: Bench, index: int, robot: _Robot) -> RobotLink:
        """Open robot `index`'s (0-based) port, handshake, and have a few stop commands
        acknowledged."""
        cfg, url = self.cfg, bench.urls[index]
        with self._naming(robot):
            robot.link = link = bench.open_link(index)
            version = link.handshake()
            note = check_constants(url, link.constants, cfg.link, url)
            if note:
                self.robot_event(robot, "link", note, url=url)
            ensure_trims(link, url, version, robot_trims(cfg, index))
            link.stop()
            n = cfg.safety.link_check_round_trips
            sent_before = link.stats.frames_acked
            if not link.wait_acks(sent_before + n, timeout_s=cfg.link.handshake_timeout_s):
                stats = link.stats
                raise GpibotError(f"{url}: link check failed: "
                                  f"{stats.frames_acked - sent_before} of {n} stop commands "
                                  f"acknowledged within {cfg.link.handshake_timeout_s:g} s; "
                                  f"try `gpibot link check {url}`")
        for ack in link.acks():
            self._ack(robot, ack)
        robot.watch.heard(self.clock())
        rtt = link.stats.rtt_ms()
        self.robot_event(robot, "link", f"link: {url}, firmware protocol v{version}"
                         f"{describe_constants(link.constants)}, round trip "
                         f"{rtt['p50']:.1f} ms (p50 of {link.stats.frames_acked})",
                         url=url, version=version, rtt_ms=rtt,
                         constants=None if link.constants is None else vars(link.constants))
        return link

    @contextlib.contextmanager
    def _naming(self, robot: _Robot) -> Iterator[None]:
        """In a group, an error about `robot` (its port, its firmware, its latency step)
        names it first, as every message of a group does."""
        try:
            yield
        except GpibotError as exc:
            if not self.group or str(exc).startswith(robot.name):
                raise
            kind = SafetyStopError if isinstance(exc, SafetyStopError) else GpibotError
            raise kind(f"{robot.name}: {exc}") from None

    def _detect(self, processor: FrameProcessor | GroupProcessor,
                frames: Frames) -> list[Measurement]:
        """Wait for `detect_frames` consecutive frames that find every robot; the last
        one's measurements, robot 1 first."""
        s = self.cfg.safety
        start = self.clock()
        runs = [0] * len(self.robots)
        last_reason = ["no frame yet"] * len(self.robots)
        ms: list[Measurement] | None = None
        while min(runs) < s.detect_frames:
            self._check_stop()
            if self.clock() - start > s.detect_timeout_s:
                raise GpibotError(self._not_found(runs, last_reason))
            got = self._pre_go_frame(processor, frames)
            if got is None:
                continue
            ms = got
            for k, m in enumerate(ms):
                runs[k] = runs[k] + 1 if m.found else 0
                last_reason[k] = m.reason or "found"
        assert ms is not None
        for robot, m in zip(self.robots, ms, strict=True):
            assert m.xy_m is not None
            x, y = m.xy_m
            self.robot_event(robot, "detect", f"{'robot ' if not self.group else ''}found at "
                             f"({x:.3f}, {y:.3f}) m", x=x, y=y, theta=m.theta_rad)
        return ms

    def _not_found(self, runs: list[int], last_reason: list[str]) -> str:
        s = self.cfg.safety
        if not self.group:
            return (f"robot not found: {runs[0]} consecutive detections of "
                    f"{s.detect_frames} within {s.detect_timeout_s:g} s (last "
                    f"frame: {last_reason[0]}); is the marker in view and lit?")
        missing = [(r, n, why) for r, n, why in zip(self.robots, runs, last_reason, strict=True)
                   if n < s.detect_frames]
        return "; ".join(f"{r.name} not found: its tag (marker {r.marker_id}) was seen in "
                         f"{n} consecutive frames of {s.detect_frames} within "
                         f"{s.detect_timeout_s:g} s (last frame: {why}); is it in view and "
                         f"lit?" for r, n, why in missing)

    def _clutch(self, processor: FrameProcessor | GroupProcessor, frames: Frames,
                first: list[Measurement]) -> list[list[Measurement]]:
        """Hold every robot still for `clutch_s`, tracked and not moving; the frames'
        measurements (each robot 1 first) in which every robot was found."""
        s = self.cfg.safety
        until = self.clock() + s.clutch_s
        n = len(self.robots)
        moved, missed = [0.0] * n, [0] * n
        last_found = [self.clock()] * n
        still: list[list[Measurement]] = []
        while self.clock() < until:
            self._check_stop()
            ms = self._pre_go_frame(processor, frames)
            for k, robot in enumerate(self.robots):
                m = None if ms is None else ms[k]
                who = "the robot" if not self.group else robot.name
                if m is None or not m.found or m.xy_m is None:
                    missed[k] += m is not None
                    # One unreadable frame is not a lost robot; the driving rule applies.
                    if self.clock() - last_found[k] > s.lost_tracking_s:
                        raise SafetyStopError(f"lost {who} during the clutch: "
                                              f"{m.reason if m else 'no frames'}")
                    continue
                last_found[k] = self.clock()
                x0 = first[k].xy_m
                assert x0 is not None
                moved[k] = max(moved[k], math.dist(x0, m.xy_m))
                if moved[k] > s.max_still_motion_m:
                    raise SafetyStopError(
                        f"{who} moved {1e3 * moved[k]:.0f} mm while held "
                        f"still (limit {1e3 * s.max_still_motion_m:.0f} mm): is it stopped at "
                        f"750? check the servo trim")
            if ms is not None and all(m.found and m.xy_m is not None for m in ms):
                still.append(ms)
        for k, robot in enumerate(self.robots):
            self.robot_event(robot, "clutch", f"held still {s.clutch_s:g} s (moved "
                             f"{1e3 * moved[k]:.1f} mm"
                             + (f", {missed[k]} frames unreadable)" if missed[k] else ")"),
                             moved_m=moved[k], missed=missed[k])
        return still

    def _roll_call(self, processor: FrameProcessor | GroupProcessor, frames: Frames,
                   still: list[list[Measurement]]) -> None:
        """Each port turns its robot a few degrees and back, the others held still: port K
        must turn robot K's tag and no other (`gpibot.loop.roll_call`); else one line per
        fault, before anything drives. `still`: the clutch's frames, whose noise sets each
        tag's thresholds."""
        assert self.bench is not None
        t0 = self.clock()
        moves = roll_call([r.link for r in self.robots if r.link is not None],
                          [r.settings.servo for r in self.robots],
                          lambda: self._pre_go_frame(processor, frames), self.clock,
                          self.cfg.safety.lost_tracking_s, [r.name for r in self.robots],
                          still)
        check_roll_call(moves, [r.marker_id or 0 for r in self.robots], self.bench.urls)
        took = self.clock() - t0
        self.event("roll call", f"roll call: each port turned its own robot's tag, and no "
                   f"other ({took:.1f} s)", duration_s=took)

    def _measure_latency(self, processor: FrameProcessor | GroupProcessor,
                         frames: Frames) -> None:
        """The camera's latency, configured or measured by a robot step (`latency_step`),
        for the measurements' ages, the gains and the prediction. In a group robot 1 steps
        (the latency is the camera's, the same for every robot) while the others are held
        still."""
        assert self.robot.link is not None

        def robot_1() -> Measurement | None:
            ms = self._pre_go_frame(processor, frames)
            return None if ms is None else ms[0]

        with self._naming(self.robot):
            self.latency = latency = camera_latency(
                self.cfg.camera.latency_s, self.robot.link, self.robot.settings.servo,
                robot_1, self.clock, self.cfg.safety.lost_tracking_s,
                lambda f: setattr(self, "on_ack", f), self.cfg.camera.latency_source)
        max_age = self.cfg.camera.max_age_s
        if latency.latency_s >= max_age:
            # Every measurement would be older than the controller may use: the robot
            # would drive blind and stop for lost tracking a second after go.
            raise GpibotError(
                f"camera latency {latency.describe()} is not below camera.max_age_s "
                f"{max_age * 1e3:.0f} ms, so no measurement could be used; a webcam's is "
                f"30 to 150 ms. If the figure is right, raise camera.max_age_s; if it came "
                f"from the robot step, measure it with gpibot camera latency or set "
                f"camera.latency_s (an untrimmed robot's creep can spoil the step: gpibot "
                f"calibrate servos)")
        processor.camera_latency_s = latency.latency_s
        assert self.source is not None
        self.event("camera latency", f"camera latency {latency.describe()}"
                   + (" (robot 1's step, for every robot)" if self.group else "")
                   + f"; {self.source.rate_report()}",
                   **asdict(CameraFigures.of(latency, self.source)),
                   samples_s=list(latency.samples))

    def _choose_gains(self, robot: _Robot, processor: FrameProcessor | GroupProcessor,
                      still: list[Measurement]) -> None:
        """Measure the conditions while the robot is held still and choose its gains from
        them (controller.gains: auto), before go; refuse a reference the loop cannot follow
        at them. The event holds what `gpibot replay` needs to choose the same gains."""
        cfg = robot.settings
        assert robot.link is not None and robot.processor is not None
        if cfg.gains == "auto" or cfg.predict_latency:
            rtt = robot.link.stats.rtt_ms()["p50"]
            delay = command_delay_s(rtt, robot.link.loop_period_s)
            measured = measure_conditions(
                np.array([m.t for m in still]), np.array([m.xy_m for m in still]),
                None if rtt is None else rtt / 1e3, processor.camera_latency_s, cfg.conditions,
                None if delay is None else quantise(delay, self.cfg.time_quantum_s))
            robot.controller = UnicycleController(replace(cfg, conditions=measured),
                                                  robot.trajectory)
            robot.processor.controller = robot.controller
        try:
            robot.controller.check_bandwidth()
        except TrajectoryError as exc:
            if not self.group:
                raise
            raise TrajectoryError(f"{robot.name}: {exc}") from None
        report = robot.controller.gain_report()
        rule, c = report.get("rule"), report["conditions"]
        self.robot_event(robot, "gains", f"gains: {report['mode']}"
                         + (f", scale {rule['scale']:.3g} from "
                            f"{1 / c['frame_interval_s']:.3g} fps, "
                            f"{1e3 * c['latency_s']:.0f} ms, {1e3 * c['noise_m']:.2g} mm noise"
                            if rule else "")
                         + f"; command delay {1e3 * robot.controller.command_delay_s:.0f} ms "
                           "predicted",
                         **report)

    def _pre_go_frame(self, processor: FrameProcessor | GroupProcessor,
                      frames: Frames) -> list[Measurement] | None:
        """Track one frame before go (logged as measurements), every robot in it, robot 1
        first; None if none came."""
        d = frames.take(0.1)
        self._check_health(frames)
        if d is None:
            return None
        ms = processor.measure(d.frame)
        found = ms if isinstance(ms, list) else [ms]
        for robot, m in zip(self.robots, found, strict=True):
            self._write(self._topic(topics.MEASUREMENT, robot), d.frame.t,
                        measurement_payload(d.frame.index, m))
            self._publish(robot, d.frame, m, None, False)
        return found

    # ---- driving ------------------------------------------------------------------------

    def _drive(self, processor: FrameProcessor | GroupProcessor, frames: Frames) -> str:
        self.t_go = self.clock()
        processor.go(self.t_go)
        what = self.robot.trajectory.name if not self.group else f"{len(self.robots)} robots"
        self.event("go", f"go: {what}, {self.duration:g} s")
        for robot in self.robots:
            robot.last_found = self.t_go
        while True:
            self._check_stop()
            d = frames.take(0.02)
            now = self.clock()
            if d is not None:
                steps: list[Step | None]
                if isinstance(processor, GroupProcessor):
                    running = [r.fault is None for r in self.robots]
                    group_step = processor.process(d.frame, d.t_available, running)
                    self._record_group(group_step, d.skipped)
                    steps = group_step.steps
                else:
                    step = processor.process(d.frame, d.t_available)
                    self._record(self.robot, step, d.skipped, step.host_s, False)
                    steps = [step]
                for robot, taken in zip(self.robots, steps, strict=True):
                    if taken is not None and taken.xy is not None:
                        robot.last_found = now
            self._check_health(frames)
            if frames.closed:
                return "the camera source ended"
            for robot in self.robots:
                # A stalled camera and a lost marker look the same from here: no position.
                lost = now - robot.last_found
                if robot.fault is None and lost > self.cfg.safety.lost_tracking_s:
                    self._fault(robot, f"lost tracking: no position for {lost:.2f} s (limit "
                                       f"{self.cfg.safety.lost_tracking_s:g} s)")
            if now - self.t_go >= self.duration:
                return f"finished: {self.duration:g} s"
            self._status(now)

    def _fault(self, robot: _Robot, reason: str) -> None:
        """Robot `robot` must stop for `reason`: a single robot's session ends
        (`SafetyStopError`); in a group that robot stops and the others keep clear of it,
        or with `group.on_fault: stop-all` the session ends."""
        if not self.group:
            raise SafetyStopError(reason)
        if self.t_go is None:
            # Before go nothing has driven: the lab fixes the robot and starts again in
            # seconds, where a group gone without it would run short of a robot (a swap's
            # robot parked on another's goal), whatever group.on_fault says.
            assert self.bench is not None
            raise SafetyStopError(
                f"{robot.name}: {reason}, during the start ({self.step}), before go: no "
                f"robot goes: check robot {robot.number}'s batteries and its port (gpibot link "
                f"check {self.bench.urls[robot.number - 1]}; the cable, or the eb500's "
                f"pairing) and start again, or take robot {robot.number} out of the robots: "
                "list to run without it")
        if self.cfg.group.on_fault == "stop-all":
            raise SafetyStopError(f"{robot.name}: {reason}; every robot stops "
                                  "(group.on_fault stop-all)")
        robot.fault = reason
        robot.controller.stop()
        assert robot.link is not None
        with contextlib.suppress(Exception):
            robot.link.stop()
        self.robot_event(robot, "fault", f"{reason}; it stops, the others keep clear of it",
                         reason=reason)
        if all(r.fault is not None for r in self.robots):
            raise SafetyStopError(f"every robot has stopped (the last, {robot.name}: {reason})")

    # ---- per frame ----------------------------------------------------------------------

    def _record(self, robot: _Robot, step: Step, skipped: int, host_s: float,
                intervened: bool) -> None:
        f, cmd, m = step.frame, step.command, step.measurement
        k = f.index
        # A simulated frame is scored at its true exposure (the loop sees its arrival).
        t_rel = (f.t if f.t_exposure is None else f.t_exposure) - (self.t_go or 0.0)
        ref_now = robot.trajectory.derivatives(t_rel, 0)[:, 0]
        truth = f.truth if not self.group else f.truths[robot.number - 1] if f.truths else None
        error = None
        if truth is not None:
            error = math.dist(truth[:2], ref_now)
        elif m.xy_m is not None:
            error = math.dist(m.xy_m, ref_now)
        robot.metrics.frame(k, f.t, step.t_ctrl, host_s, m.found, step.late, skipped,
                            cmd.saturated, error)
        if self.group and self.cfg.group.kind == "swap":
            end = robot.trajectory.derivatives(robot.trajectory.horizon, 0)[:, 0]
            where = truth[:2] if truth is not None else m.xy_m
            if where is None or math.dist(where, end) > GOAL_TOLERANCE_M:
                robot.goal_reached_s = None
            elif robot.goal_reached_s is None:
                robot.goal_reached_s = t_rel
        self._publish(robot, f, m, step, intervened)
        if self.log is None:
            return
        for topic, t, payload in frame_records(step, skipped,
                                               robot.number if self.group else None):
            self.log.write(topic, t, payload)
        if self.cfg.log.video and not self.group:
            self.log.write_image(f.t, k, f.image)

    def _record_group(self, g: GroupStep, skipped: int) -> None:
        """A group's frame: every running robot's records, what the safety layer did, the
        smallest distance between the robots."""
        f = g.frame
        for k, (robot, step) in enumerate(zip(self.robots, g.steps, strict=True)):
            if step is None:  # stopped: still tracked and shown, not driven
                self._write(self._topic(topics.MEASUREMENT, robot), f.t,
                            measurement_payload(f.index, g.measurements[k]))
                self._publish(robot, f, g.measurements[k], None, False)
                continue
            self._record(robot, step, skipped, g.host_s, g.intervened(k))
            if g.intervened(k):
                self._write(self._topic(topics.ROBOT_SAFETY, robot), step.t_controlled,
                            safety_payload(f.index, step.t_ctrl, g.wanted[k],
                                           (step.command.u1, step.command.u2)))
        if self.log is not None and self.cfg.log.video:
            self.log.write_image(f.t, f.index, f.image)
        truths = np.array([t[:2] for t in f.truths]) if f.truths else None
        self.group_figures.frame(g.safety, g.solve_s, truths)
        if g.safety is not None:
            self._write(topics.GROUP_SAFETY, g.t_controlled, group_safety_payload(
                f.index, g.t_controlled, int(g.safety.intervened.sum()), g.solve_s,
                g.safety.min_distance_m))

    def _publish(self, robot: _Robot, frame: Frame, m: Measurement, step: Step | None,
                 intervened: bool) -> None:
        """Hand the frame to the view, if any: references and counters only, no waiting."""
        if self.publish is not None and robot.link is not None:
            latency = robot.metrics.latency_s
            assert self.measurer is not None
            self.publish(LoopFrame(frame, m, step, self.measurer, link_counters(robot.link.stats),
                                   robot.link.connected, latency[-1] if latency else None,
                                   robot=robot.number, intervened=intervened))

    def _ack(self, robot: _Robot, ack: Ack) -> None:
        if self.on_ack is not None and robot.number == 1:
            self.on_ack(ack)
        frame = ack.frame_id if isinstance(ack.frame_id, int) else None
        robot.metrics.ack(frame, ack.t_ack)
        robot.watch.heard(ack.t_ack)
        self._write(self._topic(topics.LINK_ACK, robot), ack.t_ack, ack_payload(ack))

    # ---- safety -------------------------------------------------------------------------

    def _check_stop(self) -> None:
        if self.stop.is_set():
            raise _StopRequestedError

    def _check_health(self, frames: Frames) -> None:
        """Collect acknowledgements; a link gone or silent stops its robot (`_fault`), a
        failed camera or log every robot (`SafetyStopError`); log the link's counters once
        a second."""
        now = self.clock()
        check_sources(frames.error, self.log.error if self.log is not None else None)
        for robot in self.robots:
            assert robot.link is not None
            for ack in robot.link.acks():
                self._ack(robot, ack)
            if robot.fault is None:
                try:
                    robot.watch.check(now, robot.link)
                except SafetyStopError as exc:
                    self._fault(robot, str(exc))
            status = robot.link.robot
            if (status is not None and status.boot) or now - self._last_stats >= 1.0:
                self._check_resets(robot, now)  # a cheap look each frame, the counters 1/s
        if now - self._last_stats >= 1.0:
            self._last_stats = now
            self._log_stats(now)

    def _check_resets(self, robot: _Robot, now: float) -> None:
        """Warn at once when the robot has reset: the link makes the handshake again and the
        robot drives on, but a reset while driving is nearly always the batteries."""
        assert robot.link is not None
        resets = robot.link.stats.robot_resets
        if resets == robot.resets_seen:
            return
        robot.resets_seen = resets
        t = now - (self.t_go or now)
        self.robot_event(robot, "robot_reset", f"warning: the robot reset at t {t:.1f} s (the "
                         "Stamp restarted, so it stopped until the link's new handshake); "
                         "check the batteries: weak ones brown the Stamp out when the servos "
                         "start", t_s=t, robot_resets=resets)

    def _log_stats(self, now: float) -> None:
        for robot in self.robots:
            if robot.link is not None:
                self._write(self._topic(topics.LINK_STATS, robot), now,
                            link_stats_payload(now, robot.link.stats, robot.link.connected))

    # ---- the end ------------------------------------------------------------------------

    def _shutdown(self, reason: str) -> None:
        self.status.clear()
        for robot in self.robots:
            robot.controller.stop()
            if robot.link is not None:
                with contextlib.suppress(Exception):
                    robot.link.stop()
        with contextlib.suppress(Exception):
            self._log_stats(self.clock())
        for robot in self.robots:
            if robot.link is None:
                continue
            robot.final_stats = robot.link.stats
            with contextlib.suppress(Exception):
                robot.link.close()
            for ack in robot.link.acks():
                self._ack(robot, ack)
        if self.frames is not None:
            self.frames.stop()
        if self.source is not None:
            self.source.close()
        if self.bench is not None:
            self.bench.close()
        self.event("stop", f"stopped: {reason}", reason=reason)

    def _dropped(self) -> int:
        """Frames lost before the loop saw them: by the camera, or paced slots missed."""
        dropped = self.source.stats.dropped if self.source is not None else 0
        return dropped + (self.frames.missed if self.frames is not None else 0)

    def summary(self, reason: str, safety_stop: bool, log: str | None,
                log_error: str | None) -> RunSummary:
        """The session's report, once it has ended for `reason` (`log_error`: why the log
        could not be completed, if it could not): `SessionMetrics.summary` of each robot;
        at the top level the robot with the largest mean tracking error (the only one,
        unless a group), with the `robots` list and the `group` object."""
        each = [r.metrics.summary(
            self._dropped(), r.final_stats, gains=r.controller.gain_report(),
            scheduling=self.scheduling, ended=reason, safety_stop=safety_stop,
            duration_s=self.duration, trajectory=r.trajectory.name,
            simulated=self.cfg.simulated, log=log, log_error=log_error,
            camera=CameraFigures.of(self.latency, self.source)) for r in self.robots]
        entries = [{"robot": r.number, "marker_id": r.marker_id,
                    "port": port,
                    "fault": r.fault, "goal_reached_s": r.goal_reached_s,
                    **{k: v for k, v in s.to_json().items() if k not in ("robots", "group")}}
                   for r, s, port in zip(self.robots, each, self._ports(), strict=True)]
        worst = max(range(len(each)), key=lambda k: (
            each[k].tracking_error_mm["mean"] is not None,
            each[k].tracking_error_mm["mean"] or 0.0))
        reached = [r.goal_reached_s for r in self.robots if r.goal_reached_s is not None]
        group = self.group_figures.to_json(
            reached=len(reached),
            time_to_goal_s=max(reached) if len(reached) == len(self.robots) else None,
            faults=[{"robot": r.number, "reason": r.fault} for r in self.robots if r.fault])
        return replace(each[worst], robots=entries, group=group)

    def _ports(self) -> list[str]:
        """Each robot's port as configured (the simulated bench's fakebot://)."""
        return [r.port for r in self.cfg.robots] or [self.cfg.link.url]

    def _status(self, now: float) -> None:
        if not self.status.due(now):
            return
        assert self.robot.link is not None and self.t_go is not None
        recent = [e for r in self.robots for e in r.metrics.recent_m]
        m, s = self.robot.metrics, self.robot.link.stats
        err = f"{1e3 * float(np.mean(recent)):.1f} mm" if recent else "--"
        rtt = s.rtt_ms()["p50"]
        fps = m.frames / max(now - self.t_go, 1e-9)
        who = f"{len(self.robots)} robots  " if self.group else ""
        self.status.show(f"{who}t {now - self.t_go:5.1f}/{self.duration:g} s  {fps:4.1f} fps  "
                         f"error {err} ({m.error_source})  rtt "
                         f"{'--' if rtt is None else f'{rtt:.0f} ms'}  lost "
                         f"{s.frames_lost}  dropped {self._dropped() + m.skipped}")
