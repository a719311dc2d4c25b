"""The configuration of `gpibot run`: one YAML file, every section a validated dataclass.

The defaults are the simulated bench (configs/bench_sim.yaml lists them all), so
``gpibot run`` with no options needs no file. A real robot is the same file with a camera
source, a floor calibration and a port (configs/boebot_serial.yaml,
configs/boebot_bluetooth.yaml). Every mistake names the file, the key and what was expected
(`gpibot.config`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gpibot.config import ConfigError, bounds, build, load_yaml, replace_path, to_dict
from gpibot.control.barrier import check_config as check_barrier
from gpibot.control.group import GroupConfig
from gpibot.control.servo_map import ServoMap, ServoMapConfig, WheelMap
from gpibot.control.trajectory_config import TrajectoryConfig
from gpibot.control.unicycle import UnicycleConfig
from gpibot.errors import DesignError, GpibotError
from gpibot.link.core import LinkConfig
from gpibot.link.fakebot import Faults, Firmware
from gpibot.plants.boebot import BoeBotParams
from gpibot.vision.backends import BACKENDS, CameraOptions, check_fourcc
from gpibot.vision.latency import CONFIGURED
from gpibot.vision.latency import SOURCES as LATENCY_SOURCES
from gpibot.vision.marker import aruco_dictionary
from gpibot.vision.tracker import CORNER_REFINEMENTS

SIM_PREFIX = "sim://"

LEGACY_SIM = {"marker_dictionary": "4x4_50"}
"""What a log's `sim` section ran with before these keys existed (replay fills them in)."""


LATENCY_AUTO = "auto"
"""camera.latency_s: measured in the start sequence (`gpibot.vision.latency`)."""


@dataclass(frozen=True)
class CameraSettings:
    """Where frames come from and how old they may be."""

    source: str = field(default=SIM_PREFIX, metadata=bounds(
        doc="camera: device (0, /dev/video2), video file, image folder, or sim:// (the "
            "synthetic camera filming the simulated robot)"))
    width: int = field(default=352, metadata=bounds(gt=0, doc="requested width, px"))
    height: int = field(default=288, metadata=bounds(gt=0, doc="requested height, px"))
    fps: float = field(default=30.0, metadata=bounds(gt=0, le=240, doc="frame rate, Hz"))
    floor: str = field(default="", metadata=bounds(
        doc="floor calibration file (gpibot calibrate floor); empty only for sim://, which "
            "uses the synthetic camera's true calibration"))
    tracker: str = field(default="", metadata=bounds(
        doc="tracker config file (configs/tracker_*.yaml); empty: the default ArUco "
            "marker, or for sim:// the marker the synthetic camera draws"))
    latency_s: float | str = field(default=LATENCY_AUTO, metadata=bounds(
        ge=0, le=1, choices=(LATENCY_AUTO,),
        doc="age a frame already has when the host receives it (exposure, transfer), added "
            "to each measurement's age (s); auto: measured by a short step of the robot in "
            "the start sequence"))
    latency_source: str = field(default=CONFIGURED, metadata=bounds(
        choices=LATENCY_SOURCES,
        doc="how a number in latency_s was found, as the run reports it: config (typed in), "
            "screen flash (gpibot camera latency writes it), robot step (a run's measurement "
            "copied); with latency_s auto, config"))
    max_age_s: float = field(default=0.25, metadata=bounds(
        gt=0, doc="a measurement older than this when the controller runs is not used (s)"))
    backend: str = field(default="auto", metadata=bounds(
        choices=BACKENDS, doc="a live camera's OpenCV backend; auto: v4l2 on Linux, dshow on "
                              "Windows (msmf can take tens of seconds to open), avfoundation "
                              "on macOS"))
    fourcc: str = field(default="", metadata=bounds(
        doc="a live camera's pixel format, e.g. MJPG (many webcams give 30 fps at 1280x720 "
            "only in MJPG); empty: the driver's choice"))
    exposure: float | None = field(default=None, metadata=bounds(
        gt=0, le=1, doc="a live camera's exposure (s), mapped to the backend's units and "
                        "read back; null: leave it"))
    auto_exposure: bool | None = field(default=None, metadata=bounds(
        doc="a live camera's auto-exposure, read back; false keeps the rate in dim light; "
            "null: leave it"))

    @property
    def options(self) -> CameraOptions:
        """What a live camera is asked beyond its mode."""
        return CameraOptions(self.backend, self.fourcc, self.exposure, self.auto_exposure)

    @property
    def told_latency_s(self) -> float:
        """`latency_s` as a number (s): 0 for auto, whose value only a session measures (its
        log's camera event holds it)."""
        return 0.0 if isinstance(self.latency_s, str) else self.latency_s


@dataclass(frozen=True)
class SafetyConfig:
    """When the loop stops the robot, and how it starts."""

    lost_tracking_s: float = field(default=1.0, metadata=bounds(
        gt=0, doc="stop if no frame has given a position for this long (s)"))
    lost_link_s: float = field(default=0.5, metadata=bounds(
        gt=0, doc="stop if the port is gone or nothing was acknowledged for this long (s)"))
    link_check_round_trips: int = field(default=5, metadata=bounds(
        ge=1, doc="stop-command round trips the link must complete before the start"))
    detect_frames: int = field(default=5, metadata=bounds(
        ge=1, doc="consecutive frames that must find the robot before the start"))
    detect_timeout_s: float = field(default=5.0, metadata=bounds(
        gt=0, doc="give up if the robot is not found within this long (s)"))
    clutch_s: float = field(default=0.5, metadata=bounds(
        ge=0, doc="hold still, tracked, this long before go (s)"))
    max_still_motion_m: float = field(default=0.02, metadata=bounds(
        gt=0, doc="largest movement of the robot allowed while held still (m)"))


@dataclass(frozen=True)
class LogSettings:
    """The session log (MCAP)."""

    path: str = field(default="sessions/{start}.mcap", metadata=bounds(
        doc="where to write; {start} becomes the UTC start time; empty: no log"))
    video: bool = field(default=False, metadata=bounds(doc="also store every camera frame "
                                                           "(JPEG)"))
    flush_s: float = field(default=0.5, metadata=bounds(
        gt=0, le=1, doc="close a chunk this often: a crash loses at most this much (s)"))


@dataclass(frozen=True)
class SimBenchConfig:
    """The simulated bench behind sim:// and fakebot://: the true robot, where it is put
    down, the scene the synthetic camera films, and the fake robot's firmware and faults."""

    robot: BoeBotParams = field(default_factory=BoeBotParams)
    placement_error: tuple[float, float, float] = field(default=(0.005, -0.004, 0.03),
                                                        metadata=bounds(
        doc="robot's start pose minus the trajectory's start pose (m, m, rad)"))
    seed: int = field(default=0, metadata=bounds(ge=0, doc="seeds the robot's slip noise"))
    frame_delay_s: float = field(default=0.03, metadata=bounds(
        ge=0, le=1, doc="a rendered frame reaches the host this long after its exposure "
                        "(camera latency, s); the loop is not told it, and measures it"))
    camera_buffers: int = field(default=1, metadata=bounds(
        ge=1, le=32, doc="frames the simulated camera's driver queues, handed out oldest "
                         "first (V4L2's default is 4); the loop finds the stale ones"))
    low_light_fps: float = field(default=0.0, metadata=bounds(
        ge=0, doc="the rate the simulated camera's auto-exposure has fallen to (Hz) while it "
                  "still reports camera.fps; 0: camera.fps"))
    field_of_view_m: float = field(default=2.05, metadata=bounds(
        gt=0, doc="floor width the image spans (m): the 1.5 m arena plus a margin "
                  "(docs/run.md, tools/scene_margins.py)"))
    camera_xy_m: tuple[float, float] = field(default=(0.75, 0.75), metadata=bounds(
        doc="floor point under the lens (m)"))
    marker_size_m: float = field(default=0.1, metadata=bounds(
        gt=0, doc="side of the marker on the robot (m) (docs/run.md, tools/scene_margins.py)"))
    marker_dictionary: str = field(default="apriltag_36h11", metadata=bounds(
        doc="fiducial family of the marker on the robot; an AprilTag, which AprilTag 3 reads "
            "in the hard preset where OpenCV loses a 4x4_50 in 1 frame of 10 (docs/vision.md)"))
    marker_supersample: int = field(default=2, metadata=bounds(
        ge=1, le=32, doc="antialiasing inside the robot's footprint; 8 renders a frame about "
                         "3x slower than 2 (docs/run.md, tools/render_cost.py)"))
    render_process: bool = field(default=True, metadata=bounds(
        doc="render the synthetic camera in a child process, off the loop's interpreter "
            "lock (same frames; false: in the capture thread)"))
    robot_process: str = field(default="auto", metadata=bounds(
        choices=("auto", "always", "never"),
        doc="where the fake robots (firmware interpreters and plants) run in real time: "
            "always: in one child process, off the loop's interpreter lock, each reached "
            "through a loopback socket; never: in this process, through fakebot:// ports; "
            "auto: the child process for two robots or more (one robot starts faster in "
            "this process, and does not need it)"))
    calibration: str = field(default="rendered", metadata=bounds(
        choices=("rendered", "exact"),
        doc="rendered: calibrate camera and floor from rendered board views, as a user "
            "would (seconds at start, real calibration error); exact: the renderer's model"))
    corner_refinement: str = field(default="auto", metadata=bounds(
        choices=CORNER_REFINEMENTS,
        doc="tracker corner refinement on the synthetic frames (when camera.tracker is "
            "empty): auto is AprilTag 3 with the template refinement for an AprilTag; "
            "contour, subpix and edge read with OpenCV's decoder (docs/vision.md)"))
    roi_half_px: int = field(default=24, metadata=bounds(
        ge=0, doc="tracker search window half-size around the prediction, px at 352 px "
                  "wide (scaled with the image width: the marker grows with it)"))
    camera_preset: str = field(default="default", metadata=bounds(
        choices=("default", "hard"),
        doc="the synthetic camera's conditions: hard is an ordinary indoor webcam (noise, "
            "blur, uneven and changing light, a full 1/30 s exposure; docs/vision.md)"))
    port_drives: tuple[int, ...] = field(default=(), metadata=bounds(
        doc="a group's crossed cables: port K (robots[K-1].port) drives the simulated robot "
            "the K-th entry names (1..N; it wears that robot's tag), e.g. [3, 2, 1]; empty: "
            "each port its own robot"))
    firmware: Firmware = field(default_factory=Firmware)
    faults: Faults = field(default_factory=Faults)


@dataclass(frozen=True)
class RobotSettings:
    """One robot of a group (`robots:`): its tag, its port, its servo calibration and its
    reference."""

    marker_id: int = field(default=0, metadata=bounds(
        ge=0, doc="id of the tag on this robot (each robot its own)"))
    port: str = field(default="fakebot://", metadata=bounds(
        doc="this robot's link.url (each robot its own cable or eb500); fakebot:// on the "
            "simulated bench, which names each robot's fake robot"))
    servo: str = field(default="", metadata=bounds(
        doc="this robot's servo calibration fragment (gpibot calibrate servos --out); "
            "empty: controller.servo"))
    trajectory: TrajectoryConfig | None = field(default=None, metadata=bounds(
        doc="this robot's own reference; null: the group's (group.kind)"))


@dataclass(frozen=True)
class RunConfig:
    """Everything `gpibot run` needs (configs/bench_sim.yaml documents every key)."""

    controller: UnicycleConfig = field(default_factory=UnicycleConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    arena_m: tuple[float, float, float, float] = field(default=(0.0, 1.5, 0.0, 1.5),
                                                       metadata=bounds(
        doc="x_min, x_max, y_min, y_max the reference must stay in (m)"))
    camera: CameraSettings = field(default_factory=CameraSettings)
    link: LinkConfig = field(default_factory=LinkConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    log: LogSettings = field(default_factory=LogSettings)
    sim: SimBenchConfig = field(default_factory=SimBenchConfig)
    group: GroupConfig = field(default_factory=GroupConfig)
    robots: tuple[RobotSettings, ...] = field(default=(), metadata=bounds(
        doc="several robots under the one camera, robot 1 first (docs/group.md); empty: "
            "one robot, link.url and the tag the tracker is set for"))
    duration_s: float = field(default=30.0, metadata=bounds(
        ge=0, doc="run this long after go (s); 0: the trajectory's horizon"))
    settle_s: float = field(default=5.0, metadata=bounds(
        ge=0, doc="tracking errors in the summary count from this time after go (s)"))
    time_quantum_s: float = field(default=2.0**-10, metadata=bounds(
        ge=0, doc="controller times and ages are rounded to this; a power of two (s), 0: off"))
    realtime_priority: int = field(default=10, metadata=bounds(
        ge=0, le=49, doc="SCHED_FIFO priority of the control, link and capture threads from "
                         "the link check on, where permitted (root, CAP_SYS_NICE or an rtprio "
                         "limit; else normal, with a message); below the IRQ threads' 50; 0: "
                         "normal scheduling"))

    @property
    def simulated(self) -> bool:
        """True for the simulated bench (the sim:// camera)."""
        return self.camera.source.startswith(SIM_PREFIX)

    @property
    def n_robots(self) -> int:
        """How many robots the session drives: one without a `robots:` list."""
        return max(1, len(self.robots))


def check(cfg: RunConfig, where: str, *, bench: bool = True) -> RunConfig:
    """Checks that span sections; returns `cfg`. Raises `ConfigError` naming the keys.
    `bench` False: not that the config makes a bench to drive on (a real camera with its
    floor calibration, the sim:// camera with its fake robots' ports), for a command that
    uses one section and drives nothing under the camera: flashing the firmware, printing
    the tags, the camera's probe and latency, which come before the floor is calibrated."""
    q = cfg.time_quantum_s
    if q > 0 and math.frexp(q)[0] != 0.5:
        raise ConfigError(f"{where}: time_quantum_s: expected a power of two such as "
                          f"0.0009765625 (2^-10) so that differences of quantised times are "
                          f"exact, got {q!r}")
    if bench and cfg.simulated and cfg.link.url != "fakebot://":
        hint = (" (the simulated bench names its own fake robot; set its faults with "
                "sim.faults.*, e.g. --set sim.faults.drop=0.01)"
                if cfg.link.url.startswith("fakebot://") else " (or use a real camera)")
        raise ConfigError(f"{where}: link.url: the sim:// camera films the simulated robot, "
                          f"which only the in-process fake robot drives: expected "
                          f"fakebot://, got {cfg.link.url!r}{hint}")
    if bench and not cfg.simulated and not cfg.camera.floor:
        raise ConfigError(f"{where}: camera.floor: a real camera needs a floor calibration "
                          f"file (make one with `gpibot calibrate floor`)")
    if cfg.simulated and cfg.camera.floor:
        raise ConfigError(f"{where}: camera.floor: the sim:// camera brings its own floor "
                          f"calibration (sim.calibration); leave camera.floor empty")
    for key, path in (("camera.floor", cfg.camera.floor if bench else ""),
                      ("camera.tracker", cfg.camera.tracker)):
        if path and not Path(path).is_file():
            raise ConfigError(f"{where}: {key}: no such file {path!r}")
    if cfg.camera.latency_s == LATENCY_AUTO and cfg.camera.latency_source != CONFIGURED:
        raise ConfigError(f"{where}: camera.latency_source: {cfg.camera.latency_source!r} says "
                          f"how a number in camera.latency_s was found, but camera.latency_s "
                          f"is auto (the run measures it); give the number too, or leave "
                          f"camera.latency_source out")
    if (why := check_fourcc(cfg.camera.fourcc)) is not None:
        raise ConfigError(f"{where}: camera.fourcc: {why}")
    try:
        aruco_dictionary(cfg.sim.marker_dictionary)
    except GpibotError as exc:
        raise ConfigError(f"{where}: sim.marker_dictionary: {exc}") from None
    check_servo_tables(cfg.controller.servo, where)
    check_robots(cfg, where, bench)
    check_barrier(cfg.group.safety, cfg.arena_m, where)
    return cfg


def check_robots(cfg: RunConfig, where: str, bench: bool = True) -> None:
    """Refuse two robots with one tag or one port, and a servo fragment that does not load,
    naming both robots and the key (``robots[2].port: ... the same as robots[0].port``);
    with `bench`, also a port the sim:// camera's fake robots cannot be (`check`)."""
    for key in ("marker_id", "port"):
        first: dict[Any, int] = {}
        for i, robot in enumerate(cfg.robots):
            value = getattr(robot, key)
            if key == "port" and value == "fakebot://":
                continue  # the simulated bench names each robot's own fake robot
            same = _device(value) if key == "port" else value
            if same in first:
                j = first[same]
                also = "" if value == getattr(cfg.robots[j], key) else f" ({same})"
                raise ConfigError(f"{where}: robots[{i}].{key}: {value!r} is the same as "
                                  f"robots[{j}].{key}{also} (robots {j + 1} and {i + 1}); "
                                  "each robot needs its own")
            first[same] = i
    drives = cfg.sim.port_drives
    if drives and (sorted(drives) != list(range(1, len(drives) + 1))
                   or (cfg.robots and len(drives) != len(cfg.robots))):
        raise ConfigError(f"{where}: sim.port_drives: expected each robot's number 1.."
                          f"{len(cfg.robots) or len(drives)} once, in the order of the ports "
                          f"that drive them, got {list(drives)}")
    for i, robot in enumerate(cfg.robots):
        if bench and cfg.simulated and robot.port != "fakebot://":
            raise ConfigError(f"{where}: robots[{i}].port: the sim:// camera films simulated "
                              f"robots, which only the in-process fake robots drive: expected "
                              f"fakebot://, got {robot.port!r}")
        if robot.servo:
            robot_controller(cfg, i, where)


def _device(port: str) -> str:
    """The device a port names, for telling two robots' ports apart: a path through its
    links (``/dev/serial/by-id/usb-FTDI...`` is ``/dev/ttyUSB0``), a Windows COM port
    whatever its case; any other URL as written."""
    if re.fullmatch(r"com\d+", port, re.IGNORECASE):
        return port.upper()
    path = Path(port)
    return str(path.resolve()) if path.is_absolute() and path.exists() else port


def with_robots(cfg: RunConfig, n: int, where: str = "--robots") -> RunConfig:
    """`cfg` with `n` robots (`gpibot run --robots N`): on the simulated bench, N robots
    wearing tags 0..N-1 (the first keeps the tracker's), each its own fake robot; a config
    that lists its robots must list `n`."""
    if cfg.robots:
        if len(cfg.robots) != n:
            raise ConfigError(f"{where}: {n} robots, but the config lists {len(cfg.robots)} "
                              f"(robots:); give --robots {len(cfg.robots)} or leave it out")
        return cfg
    if n == 1:
        return cfg
    if not cfg.simulated:
        raise ConfigError(f"{where}: {n} robots on a real bench need a robots: list in the "
                          "config, each robot with its marker_id and port")
    return dataclasses.replace(cfg, robots=tuple(RobotSettings(marker_id=k)
                                                 for k in range(n)))


def robot_controller(cfg: RunConfig, index: int, where: str = "config") -> UnicycleConfig:
    """Robot `index`'s (0-based) controller settings: `controller`, with the controller keys
    of its servo calibration fragment (`robots[index].servo`) in place of the shared ones;
    a fragment that does not load is one line naming the robot and the file."""
    fragment = _fragment(cfg, index, where)
    if fragment is None:
        return cfg.controller
    path = cfg.robots[index].servo
    try:
        controller = build(UnicycleConfig, _merged(to_dict(cfg.controller),
                                                   fragment.get("controller") or {}), path)
        check_servo_tables(controller.servo, path)
    except GpibotError as exc:
        raise _fragment_error(where, index, exc) from None
    return controller


def robot_trims(cfg: RunConfig, index: int, where: str = "config") -> tuple[int, ...]:
    """The trims robot `index`'s (0-based) servo tables assume, which its start stores in
    its EEPROM: its servo calibration fragment's `link.trims` (`robots[index].servo`, as
    `gpibot calibrate servos --out` wrote them), else the config's `link.trims`."""
    fragment = _fragment(cfg, index, where)
    if fragment is None:
        return cfg.link.trims
    path = cfg.robots[index].servo
    return build(RunConfig, fragment, path).link.trims


def _fragment(cfg: RunConfig, index: int, where: str) -> dict[str, Any] | None:
    """Robot `index`'s servo calibration fragment as loaded (checked as a run
    configuration), or None where it has none."""
    if not cfg.robots or not cfg.robots[index].servo:
        return None
    path = cfg.robots[index].servo
    try:
        data = load_yaml(path)
        build(RunConfig, data, path)
    except GpibotError as exc:
        raise _fragment_error(where, index, exc) from None
    return data


def _fragment_error(where: str, index: int, exc: GpibotError) -> ConfigError:
    return ConfigError(f"{where}: robots[{index}].servo: robot {index + 1}'s servo fragment: "
                       f"{exc}")


def check_servo_tables(servo: ServoMapConfig, where: str) -> None:
    """Refuse tables the servo map cannot invert (not monotonic, no sign change, wrong
    mounting), naming the key: a calibration fragment is checked when it is loaded."""
    for side in ("left", "right"):
        pulses = getattr(servo, f"{side}_pulses")
        bad_pulses = any(b <= a for a, b in itertools.pairwise(pulses))
        key = f"{side}_pulses" if bad_pulses else f"{side}_speeds_rad_s"
        try:
            WheelMap(pulses, getattr(servo, f"{side}_speeds_rad_s"), side)
        except DesignError as exc:
            raise ConfigError(f"{where}: controller.servo.{key}: {exc}") from None
    try:
        ServoMap(servo)
    except DesignError as exc:
        raise ConfigError(f"{where}: controller.servo.left_speeds_rad_s: {exc}") from None


def load_run_config(path: str | Path | Sequence[str | Path] | None,
                    overrides: tuple[str, ...] = (), *, bench: bool = True) -> RunConfig:
    """The run configuration from `path` (None: the defaults), then ``key=value`` overrides.

    A list of files is merged in order, each key of a later file replacing the earlier one
    (e.g. a robot's config, then the fragment `gpibot calibrate servos --out` wrote); each
    file is first validated on its own, so an error names the file it is in. `bench`: as
    for `check`."""
    paths = [] if path is None else [path] if isinstance(path, (str, Path)) else list(path)
    if not paths:
        cfg, where = RunConfig(), "command line"
    else:
        data: dict[str, Any] = {}
        for p in paths:
            one = load_yaml(p)
            build(RunConfig, one, str(p))
            data = _merged(data, one)
        where = " + ".join(str(p) for p in paths)
        cfg = build(RunConfig, data, where)
    return check(apply_overrides(cfg, overrides), where, bench=bench)


def _merged(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        both = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _merged(out[key], value) if both else value
    return out


def apply_overrides(cfg: RunConfig, overrides: tuple[str, ...]) -> RunConfig:
    """Apply ``--set key=value`` items (dotted keys, YAML values)."""
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set: expected KEY=VALUE, got {item!r}")
        cfg = replace_path(cfg, key.strip(), value.strip())
    return cfg


def documented_yaml(cfg: RunConfig, header: str = "") -> str:
    """`cfg` as YAML with every key's description as a comment (`gpibot run --print-config`).

    Loads back to `cfg` exactly: values are written in YAML flow style from `to_dict`.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    _emit(cfg, 0, lines)
    return "\n".join(lines) + "\n"


def _emit(obj: Any, indent: int, lines: list[str]) -> None:
    pad = "  " * indent
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        doc = f.metadata.get("doc", "") if f.metadata else ""
        if dataclasses.is_dataclass(value):
            para = " ".join((type(value).__doc__ or "").strip().split("\n\n")[0].split())
            title = re.split(r"\.\s+(?=[A-Z])", para)[0].rstrip(".")
            lines.append(_comment(f"{pad}{f.name}:", doc or title))
            _emit(value, indent + 1, lines)
            continue
        text = yaml.safe_dump(to_dict(value), default_flow_style=True, width=1000).strip()
        text = text.removesuffix("\n...").removesuffix("...").strip()
        lines.append(_comment(f"{pad}{f.name}: {text}", doc))


def _comment(line: str, doc: str) -> str:
    return f"{line:<44} # {doc}" if doc else line
