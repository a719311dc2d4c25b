"""`run_doctor`: the first session's checklist (docs/run.md), one verdict per step, each
failure with its fix.

The steps, in order: the port (listed, opened, not held by another program); the eb500's
status pin (the firmware says nothing while it is low); the firmware (its protocol version,
and the constants it was flashed with against the config's wiring and watchdog);
a receive test of several hundred frames back to back (does the Stamp keep up at 9600
baud?); the watchdog seen by the camera (the robot drives slowly, the host goes silent, the
robot must stop within the firmware's watchdog time); no reset during all this; the camera
(its mode and rate, the marker seen); the floor calibration (it exists and was made at the
camera's resolution); the servo calibration (it exists and is for the trims the robot holds).

A step that cannot run because one before it failed is reported as not run (``ok`` None),
so that each fault fails its own step only. The link steps use their own link first (on
the simulated bench: a fake robot with the bench's firmware and faults, in simulated time);
the camera steps and the watchdog use the bench `gpibot calibrate servos` uses.

A group (`robots:`) has its own checklist (`run_group_doctor`): each robot's link steps,
resets and servos, named with the robot; the camera seeing every tag, the floor, and the
roll call of the session's start sequence (`gpibot.loop.roll_call`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

from serial.tools import list_ports

from gpibot.calibrate.servos import Rig, open_rig
from gpibot.config import ConfigError
from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.api import RobotLink
from gpibot.link.check import (
    SERVO_GAP_LIMIT_MS,
    largest_serin_ms,
    one_way_latency_s,
    worst_servo_gap_ms,
)
from gpibot.link.core import LinkConfig
from gpibot.link.fakebot import FakeBot
from gpibot.link.link import Link
from gpibot.link.sim import SimLink
from gpibot.link.transport import PortHeldError, open_port
from gpibot.link.versions import check_constants, describe_constants
from gpibot.loop.bench import Bench
from gpibot.loop.config import RunConfig, robot_controller, robot_trims
from gpibot.loop.roll_call import roll_call, verdicts
from gpibot.loop.safety import SafetyStopError
from gpibot.loop.session import open_bench, references, robot_names
from gpibot.vision.calibration import load_floor
from gpibot.vision.group import GroupMeasurer
from gpibot.vision.pipeline import Measurement

SILENT_LOOP_S = 0.027
"""One loop of the firmware with nothing heard (s): reply, pulses, SerinMs of listening,
pulses; measured on the interpreter (docs/protocol.md, section 5)."""
DRIVE_PULSES = (780, 720)  # slowly forward (PULSOUT units, left and right)
DRIVE_S = 1.0  # seconds of driving before the host goes silent
WATCH_S = 1.5  # seconds the camera watches after that
STILL_M = 0.003  # a robot that moves less than this from a frame on has stopped there (m)
# The window around the expected stop (s): the servos' lag and a frame period come on top.
WATCHDOG_EARLY_S, WATCHDOG_LATE_S = 0.03, 0.15
RESETS_FIX = ("check the batteries: weak ones brown the Stamp out when the servos start "
              "(Robotics with the Boe-Bot); fresh cells, or a separate supply for the servos")
FIRST_SESSION = "docs/run.md, 'A robot: the first session'"
SHARED_PINS = ("the Boe-Bot book's circuits share the eb500's pins: remove whiskers on P5 "
               "and P7 and test LEDs on P1")


@dataclass
class Step:
    """One verdict: `ok` True (passed), False (failed, `fix` says what to do) or None (not
    run, because a step it needs failed). `extra` adds fields to the JSON."""

    name: str
    ok: bool | None
    detail: str
    fix: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    robot: int | None = None
    """In a group's checklist: the robot (1..N) the step is about, None for the group's."""
    who: str = ""
    """... and as messages name it: ``robot 2 (marker 1, /dev/ttyUSB1)``."""
    group: bool = False
    """A step of a group's checklist: its JSON has a `robot` field."""

    @property
    def label(self) -> str:
        """The step as the checklist prints it: its name, after the robot's in a group."""
        return f"{self.who}: {self.name}" if self.who else self.name

    def as_dict(self) -> dict[str, Any]:
        robot = {"robot": self.robot} if self.group else {}
        return {"name": self.name, "ok": self.ok, "detail": self.detail, "fix": self.fix,
                **robot, **self.extra}


def _not_run(name: str, why: str) -> Step:
    return Step(name, None, f"not run: {why}")


# ---- the port ---------------------------------------------------------------------------

def listed_ports() -> list[str]:
    """The serial devices the operating system lists (paths such as /dev/ttyUSB0, COM5)."""
    return [port.device for port in list_ports.comports()]


def port_step(url: str, baud: int = p.BAUD, *,
              listed: Callable[[], list[str]] = listed_ports) -> Step:
    """The port: listed by the system (a device path; a URL is not listed), opened, and
    not held by another program."""
    is_device = "://" not in url
    names = listed() if is_device else []
    if is_device and url not in names and not Path(url).exists():
        return Step("port", False, f"{url} is not among the system's serial ports "
                    f"({', '.join(names) or 'none listed'})",
                    "plug the adapter in or pair and bind the Bluetooth module "
                    "(firmware/README.md), then use one of the listed ports")
    try:
        open_port(url, baud, timeout=0.1).close()  # exclusively, as the link opens it
    except PortHeldError as exc:
        return Step("port", False, str(exc), "close the program that holds it (the BASIC "
                    "Stamp Editor, a terminal, another gpibot)")
    except GpibotError as exc:
        return Step("port", False, str(exc),
                    "check the name and your permissions (Linux: the dialout group)")
    how = "listed and opened" if is_device else "opened (a URL, not a listed device)"
    return Step("port", True, f"{url}: {how}, not held by another program")


# ---- the link -----------------------------------------------------------------------------

def _link(cfg: RunConfig) -> RobotLink:
    if cfg.simulated:
        bot = FakeBot(firmware=cfg.sim.firmware, faults=cfg.sim.faults)
        return SimLink(bot, cfg.link)
    return Link.open(cfg.link.url, cfg.link)


def greet_steps(link: RobotLink, config: LinkConfig) -> tuple[Step, Step, int | None]:
    """The status pin and the firmware steps, from one handshake; the version or None. The
    firmware step also compares the constants the robot was flashed with (its K reply) with
    `config` (`gpibot.link.versions.check_constants`)."""
    try:
        version = link.handshake()
    except GpibotError as exc:
        s = link.stats
        if s.replies == 0 and s.check_failures_host == 0:
            return (Step("status_pin", False, "the robot sent nothing: its firmware stays "
                         "silent while the eb500's status pin (P5) reports no connection",
                         "pair and connect the eb500 (firmware/README.md); check that P5 "
                         f"and P6 reach the module ({SHARED_PINS}); a robot on the "
                         "programming cable needs RxPin = TxPin = 16 and Eb500 = 0"),
                    _not_run("firmware", "nothing arrived"), None)
        return (Step("status_pin", True, "the robot talks: the eb500 reports a connection"),
                Step("firmware", False, str(exc),
                     "flash firmware/gpibot.bs2 (firmware/README.md) and check the baud "
                     "rate"), None)
    talks = Step("status_pin", True, "the robot talks: the eb500 reports a connection")
    try:
        note = check_constants(config.url, link.constants, config, config.url)
    except GpibotError as exc:  # it answers, but was flashed for another config
        return (talks, Step("firmware", False, str(exc),
                            "run gpibot firmware flash PORT with this config (PORT: the "
                            "programming cable's port; docs/flash.md)"), None)
    detail = f"gpibot.bs2 answers: protocol version {version}{describe_constants(link.constants)}"
    serin = None if link.constants is None else link.constants.serin_ms
    if serin is not None and serin > largest_serin_ms():
        return (talks, Step("firmware", False, f"{detail}; but SerinMs = {serin} ms lets a "
                            f"servo go {worst_servo_gap_ms(serin):.0f} ms without a pulse "
                            f"(the servos want one every {SERVO_GAP_LIMIT_MS:g} ms)",
                            f"flash it with SerinMs at most {largest_serin_ms()}: gpibot "
                            f"firmware flash PORT --con SerinMs={largest_serin_ms()} (docs/"
                            "flash.md)", extra={"version": version}), None)
    return (talks, Step("firmware", True, f"{detail}; {note}" if note else detail,
                        extra={"version": version}), version)


def receive_step(link: RobotLink, frames: int) -> Step:
    """Several hundred frames back to back with the robot stopped: does the Stamp take
    them at 9600 baud? Check failures (on either side), losses, timeouts and round trips."""
    link.reset_stats()
    link.stop()
    link.wait_acks(frames, timeout_s=5.0 + 0.1 * frames)
    s = link.stats
    loops = max(s.replies, 1)
    rtt = s.rtt_ms()["p95"]
    if s.reconnects or not link.connected:
        return Step("receive", False, f"the link dropped {max(s.reconnects, 1)} time(s) "
                    f"while {frames} frames were sent ({s.frames_acked} applied)",
                    "keep the PC within the eb500's range and its Bluetooth adapter awake "
                    "(no power saving); on a cable, check the plug; then run the doctor "
                    "again", extra={"reconnects": s.reconnects})
    problems = []
    if s.frames_acked < frames:
        problems.append(f"only {s.frames_acked} of {frames} applied")
    if s.check_failures_robot > 0.01 * loops:
        problems.append(f"{s.check_failures_robot} frames failed their check at the Stamp")
    if s.check_failures_host > 0.01 * loops:
        problems.append(f"{s.check_failures_host} replies failed their check at the host")
    if s.frames_lost > 0.02 * max(s.frames_sent, 1):
        problems.append(f"{s.frames_lost} frames lost")
    if s.robot_timeouts > 0.05 * loops:
        problems.append(f"{s.robot_timeouts} of {loops} loops heard no frame")
    slow = rtt is not None and rtt > 300
    period = link.loop_period_s
    detail = (f"{s.frames_acked} of {frames} frames applied in {s.replies} loops"
              f"{'' if period is None else f' of {1000 * period:.1f} ms'}: "
              f"{s.check_failures_robot} check failures at the Stamp, "
              f"{s.check_failures_host} at the host, {s.robot_timeouts} timeouts, "
              f"{s.frames_lost} lost, p95 round trip "
              f"{'--' if rtt is None else f'{rtt:.0f}'} ms")
    extra = {"check_failures": s.check_failures, "frames_acked": s.frames_acked,
             "robot_timeouts": s.robot_timeouts}
    if not problems and not slow:
        return Step("receive", True, f"the Stamp keeps up at 9600 baud: {detail}", extra=extra)
    verdict = (f"the Stamp does NOT keep up at 9600 baud ({'; '.join(problems)})" if problems
               else "the Stamp keeps up at 9600 baud, but the link is slow (p95 round trip "
                    f"{rtt:.0f} ms, limit 300)")
    return Step("receive", False, f"{verdict}: {detail}",
                "check failures and losses: a noisy or weak link (move the PC closer, fresh "
                "batteries) or another program on the line; timeouts: gaps in the byte "
                "stream (on a USB adapter, set its latency_timer to 1; docs/link.md); slow "
                "round trips: the Bluetooth stack's latency (`gpibot link check` measures "
                "it)", extra=extra)


def link_steps(port: Step, open_link: Callable[[], RobotLink], config: LinkConfig,
               frames: int, say: Callable[[str], None]) -> tuple[list[Step], RobotLink | None]:
    """The `port` step, then the status pin, the firmware and the receive test on the link
    `open_link()` opens (each not run after the step it needs failed), and that link, still
    open, for the caller to close (None if it did not open)."""
    steps, link = [port], None
    if port.ok:
        say("the link ...")
        try:
            link = open_link()
        except GpibotError as exc:
            steps[0] = Step("port", False, str(exc), "check the port name")
        else:
            try:
                pin, firmware, version = greet_steps(link, config)
                steps += [pin, firmware]
                if version is not None:
                    say(f"{frames} frames back to back ...")
                    steps.append(receive_step(link, frames))
            except BaseException:
                link.close()
                raise
    names = [s.name for s in steps]
    answered = any(s.name == "firmware" and s.ok is False for s in steps)
    for name in ("status_pin", "firmware", "receive"):
        if name not in names:
            steps.append(_not_run(name, "the port failed" if name == "status_pin" else
                                  "the firmware step failed" if answered else
                                  "the robot did not answer"))
    return steps, link


# ---- the bench: the watchdog and the camera ------------------------------------------------

def watchdog_expected_s() -> float:
    """The stop the host expects after it goes silent (s): WatchdogLoops silent loops."""
    return p.WATCHDOG_LOOPS * SILENT_LOOP_S


def stop_time(track: list[Measurement], silent_at: float) -> float | None:
    """The capture time (s) from which the robot, as the camera tracks it, moves less than
    `STILL_M` until the end of `track`, at or after `silent_at`; None if it never does."""
    seen = [(m.t, m.xy_m) for m in track if m.xy_m is not None and m.t >= silent_at]
    if len(seen) < 3:
        return None
    last = seen[-1][1]
    still = None
    for t, xy in reversed(seen):
        if math.dist(xy, last) > STILL_M:
            break
        still = t
    return None if still is None or still == seen[-1][0] else still


FRAME_WAIT_S = 0.1
"""How long (s) the watchdog step waits for each frame before driving on."""


def watch_silence(bench: Rig, link: RobotLink) -> tuple[list[Measurement], float, float | None]:
    """Drive slowly for `DRIVE_S`, fall silent, watch for `WATCH_S`: the camera's track, the
    time (s, bench clock) the host fell silent, and when the last acknowledgement came (s;
    None if none did): frames still on their way when the host falls silent reach the robot
    after it, and a jittery link holds them back longest."""
    track: list[Measurement] = []
    end = bench.now() + DRIVE_S
    while bench.now() < end:
        bench.send(*DRIVE_PULSES)
        m = bench.frame(FRAME_WAIT_S)
        if m is not None:
            track.append(m)
    silent_at = bench.now()
    link.silent = True
    try:
        while bench.now() < silent_at + WATCH_S:
            m = bench.frame(FRAME_WAIT_S)
            if m is not None:
                track.append(m)
    finally:
        link.silent = False
        acked = [a.t_ack for a in bench.acks() if a.t_sent <= silent_at]
        bench.send(p.PULSE_STOP, p.PULSE_STOP)
    return track, silent_at, max(acked, default=None)


def watchdog_step(track: list[Measurement], silent_at: float, heard_at: float) -> Step:
    """The robot stopped, as the camera saw, within the firmware's watchdog time after it
    last heard the host (`heard_at`, s, bench clock; the host fell silent at `silent_at`)."""
    expected = watchdog_expected_s()
    stop = stop_time(track, silent_at)
    moved = [m for m in track if m.xy_m is not None and m.t < silent_at]
    if len(moved) < 2 or math.dist(moved[0].xy_m, moved[-1].xy_m) < 5 * STILL_M:  # type: ignore[arg-type]
        return Step("watchdog", False, "the robot did not move under the camera when driven",
                    "check the servos' power (the board's switch in position 2) and that the "
                    "camera sees the marker")
    if stop is None:
        return Step("watchdog", False, f"the robot was still moving {WATCH_S:g} s after the "
                    "host went silent: the watchdog did not stop it",
                    "flash firmware/gpibot.bs2 unchanged (its WatchdogLoops stops the wheels)",
                    extra={"stop_after_s": None})
    after = stop - heard_at
    extra = {"stop_after_s": after, "expected_s": expected}
    if not expected - WATCHDOG_EARLY_S <= after <= expected + WATCHDOG_LATE_S:
        return Step("watchdog", False, f"the robot stopped {after:.2f} s after the host went "
                    f"silent; this host expects ~{expected:.2f} s (WatchdogLoops "
                    f"{p.WATCHDOG_LOOPS} of ~{1000 * SILENT_LOOP_S:.0f} ms)",
                    "the firmware's WatchdogLoops or SerinMs differs from "
                    "gpibot/link/protocol.py: flash firmware/gpibot.bs2 as shipped, or change "
                    "both", extra=extra)
    return Step("watchdog", True, f"the robot stopped {after:.2f} s after the host went silent "
                f"(expected ~{expected:.2f} s)", extra=extra)


def camera_step(cfg: RunConfig, tracks: Mapping[str, list[Measurement]],
                size: tuple[int, int]) -> Step:
    """The camera at the configured mode (size) and rate, and every marker seen: `tracks`
    holds each marker's measurements, one per frame, by how the verdict names it
    (``marker``; a group's ``marker 1 (robot 2)``)."""
    cam = cfg.camera
    problems = []
    if cam.width and cam.height and size != (cam.width, cam.height):
        problems.append(f"frames are {size[0]}x{size[1]}, configured {cam.width}x{cam.height}")
    track = next(iter(tracks.values()))
    if len(track) >= 2:
        fps = (len(track) - 1) / max(track[-1].t - track[0].t, 1e-9)
        if fps < 0.8 * cam.fps:
            problems.append(f"{fps:.1f} frames/s, configured {cam.fps:g}")
    else:
        fps = 0.0
    seen = []
    for name, marker in tracks.items():
        found = sum(m.found for m in marker)
        if found < 0.8 * max(len(marker), 1):
            problems.append(f"the {name} was found in {found} of {len(marker)} frames")
        seen.append(f"{name} found in {found} of {len(marker)} frames")
    detail = f"{size[0]}x{size[1]} at {fps:.1f} frames/s; {', '.join(seen)}"
    if problems:
        return Step("camera", False, f"{'; '.join(problems)} ({detail})",
                    "check camera.width, camera.height and camera.fps against what the camera "
                    "offers, the lighting and the marker (`gpibot view` shows the setup page)")
    return Step("camera", True, detail)


def floor_step(path: str, size: tuple[int, int]) -> Step:
    """The floor calibration file exists, loads, and was made at the camera's size (px)."""
    fix = ("make one at this camera's resolution: gpibot calibrate floor ... --out "
           f"{path or 'calibration/floor.yaml'} (docs/vision.md)")
    if not path:
        return Step("floor", False, "no floor calibration (camera.floor)", fix)
    try:
        floor = load_floor(path)
    except (ConfigError, GpibotError, OSError) as exc:
        return Step("floor", False, f"{path}: {exc}", fix)
    made = (floor.camera.width, floor.camera.height)
    if made != size:
        return Step("floor", False, f"{path} was made at {made[0]}x{made[1]}, the camera gives "
                    f"{size[0]}x{size[1]}", fix)
    return Step("floor", True, f"{path}: {made[0]}x{made[1]}, as the camera; residual rms "
                f"{floor.residual_rms_mm:.1f} mm")


def servos_step(stated: tuple[int, ...], held: tuple[int, int] | None, source: str,
                fix: str = "calibrate again: gpibot calibrate servos --out "
                           "calibration/servos.yaml, then pass --config "
                           "calibration/servos.yaml (docs/calibration.md)",
                port: str = "PORT") -> Step:
    """The servo calibration (the config's `link.trims`, from `source`) exists and is for
    the trims the robot holds (`held`: None if its firmware cannot say). `fix`: how to
    calibrate again; `port`: the robot's, in the hint that stores the trims."""
    if not stated:
        return Step("servos", False, f"no servo calibration ({source} states no link.trims)",
                    fix)
    if held is None:
        return Step("servos", True, f"{source}: trims {stated[0]:+d}/{stated[1]:+d}; the "
                    "firmware cannot report its own")
    if tuple(stated) != held:
        return Step("servos", False, f"{source} is for trims {stated[0]:+d}/{stated[1]:+d}, "
                    f"the robot holds {held[0]:+d}/{held[1]:+d}: the robot was trimmed or "
                    "reflashed after the calibration", fix + "; or store its trims with "
                    f"`gpibot link trim {port} --from "
                    f"{source if source != 'the config' else 'FILE'}`")
    return Step("servos", True, f"{source}: for trims {held[0]:+d}/{held[1]:+d}, which the "
                "robot holds")


# ---- the whole checklist ------------------------------------------------------------------

def run_doctor(cfg: RunConfig, *, frames: int = 300, servos: tuple[tuple[int, ...], str]
               | None = None, say: Callable[[str], None] = lambda _: None) -> list[Step]:
    """Every step of the checklist on the bench of `cfg` (module docstring). `servos`: the
    servo calibration to check, (its link.trims, where they came from); None: the
    config's own `link.trims` (the simulated bench needs none)."""
    if cfg.n_robots > 1:
        return run_group_doctor(cfg, frames=frames, say=say)
    say("the port ...")
    port = (Step("port", True, "simulated bench: the fake robot, in process")
            if cfg.simulated else port_step(cfg.link.url, cfg.link.baud))
    steps, link = link_steps(port, lambda: _link(cfg), cfg.link, frames, say)
    resets = 0
    if link is not None:
        resets += link.stats.robot_resets
        link.close()
    linked = any(s.name == "firmware" and s.ok for s in steps)
    bench_steps: list[Step] = []
    held: tuple[int, int] | None = None
    if linked:
        say("the bench: the watchdog under the camera ...")
        try:
            with ExitStack() as stack:
                bench, _ = open_rig(cfg, stack)
                stack.callback(bench.close)
                link = bench.link
                before = link.stats.robot_resets
                track, silent_at, last_ack = watch_silence(bench, link)
                if link.stats.robot_resets > before:  # a reset mid-test: measure once more
                    track, silent_at, last_ack = watch_silence(bench, link)
                stats = link.stats
                resets += stats.robot_resets
                latency = one_way_latency_s(stats.rtt_ms()["p50"], link.loop_period_s) or 0.0
                # The robot heard the host last when it sent the last acknowledgement, one
                # one-way latency before it came; with none, as the host fell silent.
                heard_at = silent_at + latency if last_ack is None else last_ack - latency
                bench_steps.append(watchdog_step(track, silent_at, heard_at))
                size = bench.source.size
                bench_steps.append(camera_step(cfg, {"marker": track}, size))
                held = bench.trims
        except GpibotError as exc:
            bench_steps = [_not_run("watchdog", f"the bench did not open: {exc}"),
                           Step("camera", False, str(exc),
                                "check camera.source and that the camera is free")]
            size = (0, 0)
    else:
        bench_steps = [_not_run("watchdog", "the link failed"),
                       _not_run("camera", "the link failed")]
        size = (0, 0)
    steps.append(bench_steps[0])
    steps.append(Step("resets", True, "no reset during the test") if resets == 0 else
                 Step("resets", False, f"the robot reset {resets} time(s) during the test",
                      RESETS_FIX))
    steps.append(bench_steps[1])
    if cfg.simulated:
        steps.append(Step("floor", True, "simulated bench: the synthetic camera's calibration "
                          f"(sim.calibration = {cfg.sim.calibration})"))
    elif size == (0, 0):
        steps.append(_not_run("floor", "the camera did not open"))
    else:
        steps.append(floor_step(cfg.camera.floor, size))
    stated, source = servos if servos is not None else (cfg.link.trims, "the config")
    if cfg.simulated and servos is None and not stated:
        steps.append(Step("servos", True, "simulated bench: no servo calibration needed"))
    elif not linked:
        steps.append(_not_run("servos", "the link failed"))
    else:
        steps.append(servos_step(stated, held, source))
    return steps


# ---- a group: every robot's steps, the camera and the roll call --------------------------

CAMERA_WATCH_S = 1.0
"""How long a group's camera step watches the tags (s)."""


def run_group_doctor(cfg: RunConfig, *, frames: int = 300,
                     say: Callable[[str], None] = lambda _: None,
                     bench: Bench | None = None) -> list[Step]:
    """The checklist of a group (`robots:`): for each robot its port, status pin, firmware
    and receive test, each step naming the robot; then with every robot's link up, the
    camera (every tag seen), the floor calibration, and the roll call (which port moves
    which tag: `gpibot.loop.roll_call`, as the session's start sequence); then each robot's
    resets and servo calibration (its `robots[i].servo` fragment's trims, else `link.trims`).
    The watchdog step is the single robot's (`gpibot doctor --port PORT` robot by robot).

    `bench`: the group's bench (default: the one `cfg` describes; the simulated robots are
    put down on their group references, on phase curves for `group.kind: none`, and nothing
    drives them but the roll call); it is closed here."""
    if bench is None:
        placed = cfg if cfg.group.kind != "none" or not cfg.simulated else replace(
            cfg, group=replace(cfg.group, kind="phase"))
        bench = open_bench(placed, references(placed), simulated_time=cfg.simulated)
    names = robot_names(cfg, bench.urls)
    per_robot: list[list[Step]] = []
    links: list[RobotLink | None] = []
    held: list[tuple[int, int] | None] = []
    with ExitStack() as stack:
        stack.callback(bench.close)
        for k, url in enumerate(bench.urls):
            say(f"{names[k]}: the port ...")
            port = (Step("port", True, "simulated bench: its fake robot, in process")
                    if cfg.simulated else port_step(url, cfg.link.baud))
            steps, link = link_steps(port, partial(bench.open_link, k),
                                     replace(cfg.link, url=url), frames, say)
            if link is not None:
                stack.callback(link.close)
            version = next((s.extra.get("version") for s in steps
                            if s.name == "firmware" and s.ok), None)
            links.append(link if version is not None else None)
            held.append(link.store_trims(None, None).trims
                        if link is not None and version is not None
                        and version >= p.TRIMS_SINCE else None)
            per_robot.append(steps)
        shared = _group_bench_steps(cfg, bench, links, names, stack, say)
        resets = [0 if link is None else link.stats.robot_resets for link in links]
    steps = [_of(s, k, names[k]) for k, mine in enumerate(per_robot) for s in mine] + shared
    for k in range(len(cfg.robots)):
        steps.append(_of(Step("resets", True, "no reset during the test") if resets[k] == 0
                         else Step("resets", False, f"the robot reset {resets[k]} time(s) "
                                   "during the test", RESETS_FIX), k, names[k]))
        steps.append(_of(_robot_servos_step(cfg, k, bench.urls[k], links[k] is not None,
                                            held[k]), k, names[k]))
    return steps


def _of(step: Step, k: int, who: str) -> Step:
    """`step` as robot `k`'s (0-based) in a group's checklist."""
    return replace(step, robot=k + 1, who=who, group=True)


def _group_bench_steps(cfg: RunConfig, bench: Bench, links: list[RobotLink | None],
                       names: list[str], stack: ExitStack,
                       say: Callable[[str], None]) -> list[Step]:
    """The group's camera, floor and roll-call steps (not run unless every link is up)."""
    def group(*steps: Step) -> list[Step]:
        return [replace(s, group=True) for s in steps]

    down = [names[k] for k, link in enumerate(links) if link is None]
    if down:
        why = f"{', '.join(down)}: the link failed"
        return group(_not_run("camera", why), _not_run("floor", why),
                     _not_run("roll_call", why))
    up = [link for link in links if link is not None]
    say("the camera: every tag ...")
    try:
        camera = bench.camera(say)
        stack.callback(camera.source.close)
        measurer = GroupMeasurer(camera.floor, camera.tracker,
                                 [r.marker_id for r in cfg.robots])
        delivered = bench.frames(camera)
        stack.callback(delivered.stop)
    except GpibotError as exc:
        return group(Step("camera", False, str(exc), "check camera.source and that the "
                          "camera is free"), _not_run("floor", "the camera did not open"),
                     _not_run("roll_call", "the camera did not open"))

    def next_frame() -> list[Measurement] | None:
        d = delivered.take(FRAME_WAIT_S)
        for link in up:
            link.acks()
        return None if d is None else measurer.measure_all(d.frame, [None] * len(up))

    seen: list[list[Measurement]] = []
    until = bench.now() + CAMERA_WATCH_S
    while bench.now() < until and not delivered.closed:
        ms = next_frame()
        if ms is not None:
            seen.append(ms)
    tracks = {f"marker {r.marker_id} (robot {k + 1})": [ms[k] for ms in seen]
              for k, r in enumerate(cfg.robots)}
    size = camera.source.size
    steps = [camera_step(cfg, tracks, size)]
    steps.append(Step("floor", True, "simulated bench: the synthetic camera's calibration "
                      f"(sim.calibration = {cfg.sim.calibration})") if cfg.simulated else
                 floor_step(cfg.camera.floor, size))
    if not steps[0].ok:
        return group(*steps, _not_run("roll_call", "not every tag is seen"))
    say("the roll call: each port turns its robot ...")
    t0 = bench.now()
    try:
        moves = roll_call(up, [robot_controller(cfg, k).servo for k in range(len(up))],
                          next_frame, bench.now, cfg.safety.lost_tracking_s, names,
                          [ms for ms in seen if all(m.found for m in ms)])
    except SafetyStopError as exc:
        return group(*steps, Step("roll_call", False, str(exc), "keep every tag in view"))
    lines = verdicts(moves, [r.marker_id for r in cfg.robots], bench.urls)
    if lines:
        steps.append(Step("roll_call", False, "; ".join(lines), "correct the config's "
                          "robots[].port or marker_id as each verdict says (or the cables and "
                          "tags), then run the doctor again"))
    else:
        steps.append(Step("roll_call", True, "each port turned its own robot's tag, and no "
                          f"other ({bench.now() - t0:.1f} s)"))
    return group(*steps)


def _robot_servos_step(cfg: RunConfig, k: int, url: str, linked: bool,
                       held: tuple[int, int] | None) -> Step:
    """Robot `k`'s (0-based) servo calibration: its `robots[k].servo` fragment's trims
    (else the config's `link.trims`) against those it holds; `url` is its port."""
    path = cfg.robots[k].servo
    out = path or f"calibration/robot{k + 1}.yaml"
    fix = (f"calibrate robot {k + 1} again, alone under the camera, with the one-robot "
           f"config: gpibot calibrate servos --port {url} --out {out}"
           + ("" if path else f", and give it as robots[{k}].servo") + " (docs/group.md)")
    try:
        stated = robot_trims(cfg, k)
    except GpibotError as exc:
        return Step("servos", False, str(exc), fix)
    source = path or "the config"
    if cfg.simulated and not stated:
        return Step("servos", True, "simulated bench: no servo calibration needed")
    if not linked:
        return _not_run("servos", "the link failed")
    return servos_step(stated, held, source, fix, url)
