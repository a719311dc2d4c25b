"""`run_session`: the bench loop around the robot, from link check to a closed log.

Threads: the capture thread fills the latest-frame slot (`capture.py`); the link's own
thread owns the port and answers the Stamp (`gpibot.link.link`); the log's thread writes
MCAP (`gpibot.log.writer`); this function's thread runs the start sequence, then, for every
frame, tracker, observer and controller, and hands the command to the link without waiting.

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
"""

from __future__ import annotations

import contextlib
import math
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gpibot import __version__
from gpibot.config import to_dict
from gpibot.control.gain_rule import measure_conditions
from gpibot.control.trajectory import Trajectory, check_feasible
from gpibot.control.unicycle import UnicycleController
from gpibot.errors import GpibotError
from gpibot.link.api import RobotLink
from gpibot.link.core import LinkStats
from gpibot.link.link import Link
from gpibot.log import schemas as topics
from gpibot.log.records import ack_payload, measurement_payload
from gpibot.log.writer import SessionWriter
from gpibot.loop.capture import Capture, FrameSlot
from gpibot.loop.config import RunConfig
from gpibot.loop.metrics import SessionMetrics
from gpibot.loop.publish import LoopFrame, Publish, link_counters
from gpibot.loop.simulated_bench import SimBench
from gpibot.loop.status import StatusLine
from gpibot.loop.step import FrameProcessor, Step, frame_records
from gpibot.vision.calibration import load_floor, save_floor
from gpibot.vision.camera import DeviceSource, FrameSource, open_source
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.pipeline import Measurement, VisionMeasurer, load_tracker
from gpibot.vision.tracker import FiducialSettings, TrackerConfig

Clock = Callable[[], float]


class _StopRequestedError(Exception):
    """Ctrl-C or SIGTERM: the caller set the `stop` event."""


class SafetyStopError(GpibotError):
    """The loop stopped the robot because something went wrong (lost tracking, link...)."""


@dataclass
class RunResult:
    """How a session ended: `reason` in words, `safety_stop` if it was a `SafetyStopError`,
    the summary (the --json object) and where the log is."""

    summary: dict[str, Any]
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


def run_session(cfg: RunConfig, *, clock: Clock = time.monotonic,
                stop: threading.Event | None = None, status: StatusLine | None = None,
                say: Callable[[str], None] = lambda msg: None,
                command_line: str = "", publish: Publish | None = None,
                log_tee: Callable[[str, int, bytes], None] | None = None) -> RunResult:
    """Run the bench loop as `cfg` says until the duration, `stop`, or a safety stop.

    `publish`, if given, is handed each frame's `LoopFrame` (for `gpibot run --view`);
    `log_tee` every log message as written (`SessionWriter.tee`, for --foxglove)."""
    stop = stop or threading.Event()
    status = status or StatusLine(False)
    trajectory = cfg.trajectory.build()
    feasibility = check_feasible(trajectory, cfg.controller.limits(cfg.arena_m))
    duration = cfg.duration_s if cfg.duration_s > 0 else trajectory.horizon
    controller = UnicycleController(cfg.controller, trajectory)
    started = datetime.now(timezone.utc)
    path = log_path_for(cfg.log.path, started)
    with contextlib.ExitStack() as stack:
        log = SessionWriter(path, clock=clock, flush_s=cfg.log.flush_s,
                            tee=log_tee) if path else None
        if log is not None:
            stack.callback(log.close)
            log.attach("config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False).encode(),
                       "application/yaml")
            log.metadata("gpibot", {"version": __version__, "python": sys.version.split()[0],
                                    "command": command_line, "started_utc": started.isoformat(),
                                    "simulated": str(cfg.simulated)})
        loop = _Loop(cfg, controller, trajectory, log, clock, stop, status, say, duration)
        loop.publish = publish
        bench = "simulated bench" if cfg.simulated else "robot"
        loop.event("start", f"gpibot {__version__}: {bench}, {trajectory.name} for {duration:g} s",
                   peak_reference_wheel_speed_rad_s=feasibility.peak_wheel_speed_rad_s)
        reason, safety = loop.run()
        summary = loop.summary()
        summary["gains"] = loop.controller.gain_report()
        summary.update({"ended": reason, "safety_stop": safety, "duration_s": duration,
                        "trajectory": trajectory.name, "simulated": cfg.simulated,
                        "log": str(path) if path else None})
    return RunResult(summary, reason, safety, path)


class _Loop:
    """The state of one session; see `run_session`."""

    publish: Publish | None = None

    def __init__(self, cfg: RunConfig, controller: UnicycleController, trajectory: Trajectory,
                 log: SessionWriter | None, clock: Clock, stop: threading.Event,
                 status: StatusLine, say: Callable[[str], None], duration: float) -> None:
        self.cfg, self.controller, self.trajectory, self.log = cfg, controller, trajectory, log
        self.clock, self.stop, self.status, self.say = clock, stop, status, say
        self.duration = duration
        self.metrics = SessionMetrics(cfg.settle_s, "truth" if cfg.simulated else "measurement")
        self.link: RobotLink | None = None
        self.source: FrameSource | None = None
        self.bench: SimBench | None = None
        self.capture: Capture | None = None
        self.t_go: float | None = None
        self._last_stats = -math.inf
        self._last_ack = -math.inf
        self._link_down_since: float | None = None
        self._final_stats = LinkStats()

    # ---- log helpers -------------------------------------------------------------------

    def event(self, kind: str, message: str, **data: Any) -> None:
        """Log an event (`kind`, `message`, JSON-ready `data`) and tell the user."""
        if self.log is not None:
            now = self.clock()
            self.log.write(topics.EVENT, now, {"t": now, "kind": kind, "message": message,
                                               "data": data})
        self.say(message)

    def _write(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        if self.log is not None:
            self.log.write(topic, t, payload)

    # ---- the session --------------------------------------------------------------------

    def run(self) -> tuple[str, bool]:
        """Start, loop, stop. Returns (reason, safety_stop); re-raises other errors after
        stopping the robot."""
        cfg = self.cfg
        capture: Capture | None = None
        reason, safety = "error", True
        try:
            if cfg.simulated:
                self.bench = SimBench(cfg, self.trajectory, self.clock)
            # The camera first: a calibration may take seconds, and the link check should
            # be fresh when the robot is looked for.
            self.source, measurer = self._open_camera()
            self._start_link()
            slot = FrameSlot()
            capture = Capture(self.source, slot, self.clock,
                              paced=not isinstance(self.source, DeviceSource),
                              delay_s=cfg.sim.frame_delay_s if cfg.simulated else 0.0)
            capture.start()
            self.capture = capture
            assert self.link is not None
            link = self.link
            processor = FrameProcessor(measurer, self.controller,
                                       lambda left, right, k: link.send(left, right, k),
                                       self.clock, quantum=cfg.time_quantum_s,
                                       camera_latency_s=cfg.camera.latency_s,
                                       max_age_s=cfg.camera.max_age_s)
            self._detect_and_clutch(processor, slot)
            reason = self._drive(processor, slot)
            safety = False
        except SafetyStopError as exc:
            reason = str(exc)
        except (_StopRequestedError, KeyboardInterrupt):
            reason, safety = "interrupted (Ctrl-C or SIGTERM)", False
        except BaseException as exc:
            reason = f"{type(exc).__name__}: {exc}"
            self._shutdown(capture, reason)
            raise
        self._shutdown(capture, reason)
        return reason, safety

    def _start_link(self) -> None:
        cfg = self.cfg
        url = self.bench.url if self.bench is not None else cfg.link.url
        self.link = Link.open(url, cfg.link, clock=self.clock)
        version = self.link.handshake()
        self.link.stop()
        n = cfg.safety.link_check_round_trips
        sent_before = self.link.stats.frames_acked
        if not self.link.wait_acks(sent_before + n, timeout_s=cfg.link.handshake_timeout_s):
            stats = self.link.stats
            raise GpibotError(f"{url}: link check failed: {stats.frames_acked - sent_before} of "
                              f"{n} stop commands acknowledged within "
                              f"{cfg.link.handshake_timeout_s:g} s; try `gpibot link check "
                              f"{url}`")
        for ack in self.link.acks():
            self._ack(ack)
        self._last_ack = self.clock()
        rtt = self.link.stats.rtt_ms()
        self.event("link", f"link: {url}, firmware protocol v{version}, round trip "
                   f"{rtt['p50']:.1f} ms (p50 of {self.link.stats.frames_acked})",
                   url=url, version=version, rtt_ms=rtt)

    def _open_camera(self) -> tuple[FrameSource, VisionMeasurer]:
        cfg, cam = self.cfg, self.cfg.camera
        if self.bench is not None:
            source: FrameSource = self.bench.open_camera(cfg)
            if cfg.sim.calibration == "rendered":
                self.say("calibrating the synthetic camera from rendered board views ...")
            floor = SimBench.floor(source, cfg.sim.calibration)  # type: ignore[arg-type]
            marker = source.camera.config.marker  # type: ignore[attr-defined]
            tracker: TrackerConfig | None
            tracker = (load_tracker(cam.tracker) if cam.tracker
                       else sim_tracker(cfg, marker, source.size[0]))
        else:
            source = open_source(cam.source, width=cam.width, height=cam.height, fps=cam.fps,
                                 clock=self.clock)
            floor = load_floor(cam.floor)
            tracker = load_tracker(cam.tracker) if cam.tracker else None
        self.event("camera", f"camera: {source!r}, floor calibration residual "
                   f"{floor.residual_rms_mm:.2f} mm rms", source=source.url,
                   floor_residual_rms_mm=floor.residual_rms_mm)
        if self.log is not None:
            with tempfile.TemporaryDirectory() as tmp:
                save_floor(Path(tmp) / "floor.yaml", floor, source=cam.floor or source.url)
                self.log.attach("floor.yaml", (Path(tmp) / "floor.yaml").read_bytes(),
                                "application/yaml")
        return source, VisionMeasurer(floor, tracker)

    def _detect_and_clutch(self, processor: FrameProcessor, slot: FrameSlot) -> None:
        s = self.cfg.safety
        start = self.clock()
        run, last_reason = 0, "no frame yet"
        while run < s.detect_frames:
            self._check_stop()
            if self.clock() - start > s.detect_timeout_s:
                raise GpibotError(f"robot not found: {run} consecutive detections of "
                                  f"{s.detect_frames} within {s.detect_timeout_s:g} s (last "
                                  f"frame: {last_reason}); is the marker in view and lit?")
            m = self._pre_go_frame(processor, slot)
            if m is None:
                continue
            run = run + 1 if m.found else 0
            last_reason = m.reason or "found"
        assert m is not None and m.xy_m is not None
        first = m.xy_m
        self.event("detect", f"robot found at ({first[0]:.3f}, {first[1]:.3f}) m",
                   x=first[0], y=first[1], theta=m.theta_rad)
        until = self.clock() + s.clutch_s
        moved, missed, last_found = 0.0, 0, self.clock()
        still: list[Measurement] = []
        while self.clock() < until:
            self._check_stop()
            m = self._pre_go_frame(processor, slot)
            if m is None or not m.found or m.xy_m is None:
                missed += m is not None
                # One unreadable frame is not a lost robot; the driving rule applies.
                if self.clock() - last_found > s.lost_tracking_s:
                    raise SafetyStopError(f"lost the robot during the clutch: "
                                          f"{m.reason if m else 'no frames'}")
                continue
            last_found = self.clock()
            still.append(m)
            moved = max(moved, math.dist(first, m.xy_m))
            if moved > s.max_still_motion_m:
                raise SafetyStopError(
                    f"the robot moved {1e3 * moved:.0f} mm while held still (limit "
                    f"{1e3 * s.max_still_motion_m:.0f} mm): is it stopped at 750? check the "
                    f"servo trim")
        self.event("clutch", f"held still {s.clutch_s:g} s (moved {1e3 * moved:.1f} mm"
                   + (f", {missed} frames unreadable)" if missed else ")"),
                   moved_m=moved, missed=missed)
        self._choose_gains(processor, still)

    def _choose_gains(self, processor: FrameProcessor, still: list[Measurement]) -> None:
        """Measure the conditions while the robot is held still and choose the gains from
        them (controller.gains: auto), before go; refuse a reference the loop cannot follow
        at them. The event holds what `gpibot replay` needs to choose the same gains."""
        cfg = self.cfg.controller
        if cfg.gains == "auto":
            assert self.link is not None
            rtt = self.link.stats.rtt_ms()["p50"]
            measured = measure_conditions(
                np.array([m.t for m in still]), np.array([m.xy_m for m in still]),
                None if rtt is None else rtt / 1e3, self.cfg.camera.latency_s, cfg.conditions)
            self.controller = UnicycleController(replace(cfg, conditions=measured),
                                                 self.trajectory)
            processor.controller = self.controller
        self.controller.check_bandwidth()
        report = self.controller.gain_report()
        rule, c = report.get("rule"), report["conditions"]
        self.event("gains", f"gains: {report['mode']}"
                   + (f", scale {rule['scale']:.3g} from {1 / c['frame_interval_s']:.3g} fps, "
                      f"{1e3 * c['latency_s']:.0f} ms, {1e3 * c['noise_m']:.2g} mm noise"
                      if rule else ""), **report)

    def _pre_go_frame(self, processor: FrameProcessor, slot: FrameSlot) -> Measurement | None:
        """Track one frame before go (logged as a measurement); None if none came."""
        d = slot.take(0.1)
        self._check_health(slot)
        if d is None:
            return None
        m = processor.measure(d.frame)
        self._write(topics.MEASUREMENT, d.frame.t, measurement_payload(d.frame.index, m))
        self._publish(processor, d.frame, m, None)
        return m

    def _drive(self, processor: FrameProcessor, slot: FrameSlot) -> str:
        assert self.link is not None
        self.t_go = self.clock()
        processor.go(self.t_go)
        self.event("go", f"go: {self.trajectory.name}, {self.duration:g} s")
        last_found = self.t_go
        while True:
            self._check_stop()
            d = slot.take(0.02)
            now = self.clock()
            if d is not None:
                step = processor.process(d.frame, d.t_available)
                self._record(step, d.skipped)
                self._publish(processor, d.frame, step.measurement, step)
                if step.xy is not None:
                    last_found = now
            self._check_health(slot)
            if slot.closed:
                return "the camera source ended"
            # A stalled camera and a lost marker look the same from here: no position.
            lost = now - last_found
            if lost > self.cfg.safety.lost_tracking_s:
                raise SafetyStopError(f"lost tracking: no position for {lost:.2f} s "
                                      f"(limit {self.cfg.safety.lost_tracking_s:g} s)")
            if now - self.t_go >= self.duration:
                return f"finished: {self.duration:g} s"
            self._status(now)

    # ---- per frame ----------------------------------------------------------------------

    def _record(self, step: Step, skipped: int) -> None:
        f, cmd, m = step.frame, step.command, step.measurement
        k = f.index
        t_rel = f.t - (self.t_go or 0.0)
        ref_now = self.trajectory.derivatives(t_rel, 0)[:, 0]
        error = None
        if f.truth is not None:
            error = math.dist(f.truth[:2], ref_now)
        elif m.xy_m is not None:
            error = math.dist(m.xy_m, ref_now)
        self.metrics.frame(k, f.t, step.t_ctrl, step.host_s, m.found, step.late, skipped,
                           cmd.saturated, error)
        if self.log is None:
            return
        for topic, t, payload in frame_records(step, skipped):
            self.log.write(topic, t, payload)
        if self.cfg.log.video:
            self.log.write_image(f.t, k, f.image)

    def _publish(self, processor: FrameProcessor, frame: Any, m: Measurement,
                 step: Step | None) -> None:
        """Hand the frame to the view, if any: references and counters only, no waiting."""
        if self.publish is not None and self.link is not None:
            latency = self.metrics.latency_s
            self.publish(LoopFrame(frame, m, step, processor.measurer,
                                   link_counters(self.link.stats), self.link.connected,
                                   latency[-1] if latency else None))

    def _ack(self, ack: Any) -> None:
        frame = ack.frame_id if isinstance(ack.frame_id, int) else None
        self.metrics.ack(frame, ack.t_ack)
        self._last_ack = max(self._last_ack, ack.t_ack)
        self._write(topics.LINK_ACK, ack.t_ack, ack_payload(ack))

    # ---- safety -------------------------------------------------------------------------

    def _check_stop(self) -> None:
        if self.stop.is_set():
            raise _StopRequestedError

    def _check_health(self, slot: FrameSlot) -> None:
        """Collect acknowledgements; raise `SafetyStopError` if link, camera or log failed."""
        assert self.link is not None
        for ack in self.link.acks():
            self._ack(ack)
        now = self.clock()
        limit = self.cfg.safety.lost_link_s
        if self.link.connected:
            self._link_down_since = None
        elif self._link_down_since is None:
            self._link_down_since = now
        if self._link_down_since is not None and now - self._link_down_since > limit:
            raise SafetyStopError(f"lost link: the port has been gone for "
                                  f"{now - self._link_down_since:.2f} s (limit {limit:g} s; "
                                  f"{self.link.error or 'no error reported'})")
        if now - self._last_ack > limit:
            raise SafetyStopError(f"lost link: nothing acknowledged for "
                                  f"{now - self._last_ack:.2f} s (limit {limit:g} s)")
        if slot.error is not None:
            raise SafetyStopError(f"camera failed: {slot.error}")
        if self.log is not None and self.log.error:
            raise SafetyStopError(f"cannot keep the log: {self.log.error}")
        if now - self._last_stats >= 1.0:
            self._last_stats = now
            self._log_stats(now)

    def _log_stats(self, now: float) -> None:
        assert self.link is not None
        s = self.link.stats
        self._write(topics.LINK_STATS, now, {
            "t": now, "frames_sent": s.frames_sent, "frames_acked": s.frames_acked,
            "frames_lost": s.frames_lost, "frames_late": s.frames_late,
            "check_failures": s.check_failures, "robot_timeouts": s.robot_timeouts,
            "reconnects": s.reconnects, "connected": self.link.connected})

    # ---- the end ------------------------------------------------------------------------

    def _shutdown(self, capture: Capture | None, reason: str) -> None:
        self.status.clear()
        self.controller.stop()
        if self.link is not None:
            with contextlib.suppress(Exception):
                self.link.stop()
                self._log_stats(self.clock())
            self._final_stats = self.link.stats
            with contextlib.suppress(Exception):
                self.link.close()
            for ack in self.link.acks():
                self._ack(ack)
        if capture is not None:
            capture.stop()
        if self.source is not None:
            self.source.close()
        if self.bench is not None:
            self.bench.close()
        self.event("stop", f"stopped: {reason}", reason=reason)

    def summary(self) -> dict[str, Any]:
        """The session's figures (see `SessionMetrics.summary`)."""
        dropped = self.source.stats.dropped if self.source is not None else 0
        if self.capture is not None:
            dropped += self.capture.missed
        return self.metrics.summary(dropped, self._final_stats)

    def _status(self, now: float) -> None:
        if not self.status.due(now):
            return
        assert self.link is not None and self.t_go is not None and self.source is not None
        m, s = self.metrics, self.link.stats
        dropped = self.source.stats.dropped + m.skipped + (self.capture.missed if self.capture
                                                           else 0)
        recent = m.recent_m
        err = f"{1e3 * float(np.mean(recent)):.1f} mm" if recent else "--"
        rtt = s.rtt_ms()["p50"]
        fps = m.frames / max(now - self.t_go, 1e-9)
        self.status.show(f"t {now - self.t_go:5.1f}/{self.duration:g} s  {fps:4.1f} fps  "
                         f"error {err} ({m.error_source})  rtt "
                         f"{'--' if rtt is None else f'{rtt:.0f} ms'}  lost "
                         f"{s.frames_lost}  dropped {dropped}")


def sim_tracker(cfg: RunConfig, marker: MarkerConfig, width_px: int) -> TrackerConfig:
    """The tracker for the synthetic camera: its own marker, the bench's refinement and
    search window (scaled to an image `width_px` wide)."""
    roi = round(cfg.sim.roi_half_px * width_px / 352)
    return TrackerConfig(marker=marker, roi_half_px=roi,
                         fiducial=FiducialSettings(corner_refinement=cfg.sim.corner_refinement))
