"""The simulated bench: the simulated Boe-Bot, driven by a fake robot behind the real byte
protocol, filmed by the synthetic overhead camera; in real time (`SimBench`) or in simulated
time (`SimTimeBench`), both `gpibot.loop.bench.Bench`.

    Link --bytes--> socket:// or fakebot://NAME (pyserial) --> FakeBot (the firmware)
         --pulses--> BoeBot
    SimSource (sim://) <--pose at the frame's time-- BoeBot

In real time, with two robots or more, the robots (`gpibot.loop.sim_robots.SimRobot`: each
fake robot and the plant it drives) run in one child process (`sim.robot_process`,
`gpibot.loop.remote_robots`), each reached through a loopback socket, and the camera
renders in another
(`sim.render_process`, `gpibot.loop.remote_render`), so that neither the firmware
interpreters nor the renderer hold the loop's interpreter lock.

Everything runs on one clock (the bench's): the fake robot's times, the plant's time and
the frames' timestamps. The plant is advanced lazily to whatever time is asked of it: to
the time of each servo pulse the firmware emits, and to each frame's exposure.

On both, the synthetic camera is a live webcam (`gpibot.vision.sim_webcam.SimWebcam`)
whose faults (`sim.frame_delay_s`, `sim.camera_buffers`, `sim.low_light_fps`) the loop is
not told: its frames are stamped when they reach the host, and the loop measures the delay
(the start sequence's robot step).

In simulated time the host's `LinkCore` talks to the same fake robot without a port
(`gpibot.link.sim.SimLink`), and nothing sleeps: the webcam's wait for the next frame
advances the link and the robot to that frame's exposure, renders it, and advances again to
when it reaches the host. The host's own work takes no simulated time, so a run's figures
do not depend on the machine's load.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from typing import ClassVar

from gpibot.control.trajectory import Trajectory
from gpibot.link.api import RobotLink
from gpibot.link.core import LinkConfig
from gpibot.link.fakebot import FakeBot
from gpibot.link.link import Link
from gpibot.link.sim import SimLink
from gpibot.loop.bench import BenchCamera, Frames
from gpibot.loop.capture import CapturedFrames, Delivered
from gpibot.loop.config import RunConfig
from gpibot.loop.priority import realtime
from gpibot.loop.remote_render import RemoteCamera
from gpibot.loop.remote_robots import RemoteRobots
from gpibot.loop.sim_robots import LocalRobots, SimRobot, robot_specs
from gpibot.plants.boebot import BoeBot
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.camera import FrameSource, SimSource
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.pipeline import load_tracker
from gpibot.vision.render import CAMERA_PRESETS, Pose
from gpibot.vision.sim_webcam import SimWebcam, split_faults
from gpibot.vision.synthetic_calibration import rendered_floor_calibration
from gpibot.vision.tracker import TrackerConfig, fiducial_settings


def scene_url(cfg: RunConfig) -> str:
    """The sim:// source of the bench: its scene (`cfg.sim`) first, then the query keys of
    `cfg.camera.source`, which therefore override it."""
    cx, cy = cfg.sim.camera_xy_m
    scene = (f"field_of_view_m={cfg.sim.field_of_view_m!r}&camera_xy_m=[{cx!r},{cy!r}]"
             f"&marker_supersample={cfg.sim.marker_supersample}"
             f"&marker.size_m={cfg.sim.marker_size_m!r}"
             f"&marker.dictionary={cfg.sim.marker_dictionary}")
    scene += "".join(f"&{k}={v!r}" for k, v in CAMERA_PRESETS[cfg.sim.camera_preset].items())
    _, _, query = cfg.camera.source.partition("?")
    return f"sim://?{scene}" + (f"&{query}" if query else "")


class SimBench:
    """The simulated robots and what they are reached through, in real time (a
    `gpibot.loop.bench.Bench`): each link opens its fake robot's port through pyserial, the
    capture thread paces the synthetic camera. `url` is robot 1's port (`urls` every
    robot's), `camera_url` the sim:// source (the config's, with the bench's scene put first
    so the config's own query keys override it)."""

    label: ClassVar[str] = "simulated bench"
    error_basis: ClassVar[str] = "truth"

    def __init__(self, cfg: RunConfig, trajectory: Trajectory | Sequence[Trajectory],
                 clock: Callable[[], float], *, start: Pose | None = None) -> None:
        """`trajectory`: the robot's reference, or one per robot of `cfg.robots` (each
        robot is put down at its reference's start); `start`: where a single robot is
        meant to be put down (m, m, rad; default the trajectory's start pose);
        `cfg.sim.placement_error` is added to each."""
        self._cfg, self._clock = cfg, clock
        references = [trajectory] if isinstance(trajectory, Trajectory) else list(trajectory)
        starts = ([start or references[0].start_pose()] if len(references) == 1 else
                  [r.start_pose() for r in references])
        self.t0 = clock()
        self._robots = self._place(starts)
        self.marker_ids = tuple(r.marker_id for r in cfg.robots)
        self.wiring = tuple(k - 1 for k in cfg.sim.port_drives) or tuple(range(len(starts)))
        """The robot (0-based) each port drives (`sim.port_drives`: crossed cables)."""
        self.hidden: set[int] = set()
        """Robots (0-based) whose tag is covered: the tracker cannot find them."""
        # The webcam's faults first, so that the camera.source's own keys override them.
        _, _, scene = scene_url(cfg).partition("?")
        self.camera_url = (f"sim://?frame_delay_s={cfg.sim.frame_delay_s!r}"
                           f"&camera_buffers={cfg.sim.camera_buffers}"
                           f"&low_light_fps={cfg.sim.low_light_fps!r}&{scene}")
        self._remote: RemoteCamera | None = None

    def _place(self, starts: list[Pose]) -> RemoteRobots | LocalRobots:
        """The robots, put down at `starts`: in a child process as `sim.robot_process`
        says (started now, while the camera is opened), else in this one."""
        cfg = self._cfg
        specs = robot_specs(cfg, starts)
        where = cfg.sim.robot_process
        if where == "always" or (where == "auto" and len(specs) > 1):
            return RemoteRobots(specs, cfg.realtime_priority, self.t0)
        return LocalRobots(specs, self._clock, self.t0)

    @property
    def url(self) -> str:
        """Robot 1's port."""
        return self._robots.urls[0]

    @property
    def urls(self) -> tuple[str, ...]:
        """Every robot's port, robot 1 first (each its own fake robot's, unless crossed)."""
        return tuple(self._robots.urls[k] for k in self.wiring)

    @property
    def child_pids(self) -> dict[str, int]:
        """The bench's child processes by role ("robots", "render"), those running now."""
        pids = {"robots": getattr(self._robots, "pid", None),
                "render": None if self._remote is None else self._remote.pid}
        return {role: pid for role, pid in pids.items() if pid is not None}

    def now(self) -> float:
        """The bench's clock (s): the session clock it was made with."""
        return self._clock()

    def scheduling(self) -> AbstractContextManager[str]:
        """`realtime_priority`, as on a real bench (`gpibot.loop.priority.realtime`)."""
        return realtime(self._cfg.realtime_priority)

    def open_link(self, robot: int = 0) -> RobotLink:
        """`Link.open` on robot `robot`'s (0-based) fake robot's port, through pyserial and
        the byte protocol (once the robots are served)."""
        if isinstance(self._robots, RemoteRobots):
            self._robots.wait_ready()
        return Link.open(self.urls[robot], self._cfg.link, clock=self._clock)

    def frames(self, camera: BenchCamera) -> Frames:
        """The capture thread reading the simulated webcam (`CapturedFrames`), started."""
        return CapturedFrames(camera.source, self._clock, paced=camera.paced)

    def open_camera(self, cfg: RunConfig) -> SimSource:
        """The synthetic camera filming the robots (each with its tag: `cfg.robots`' marker
        ids), stamped by the session clock; with `sim.render_process`, its frames are
        rendered in a child process. The webcam's faults (`camera`) are left out."""
        plain, _ = split_faults(self.camera_url)
        poses = self.pose if len(self.urls) == 1 else self.poses
        source = SimSource.from_url(plain, width=cfg.camera.width,
                                    height=cfg.camera.height, fps=cfg.camera.fps,
                                    clock=self._clock, poses=poses)
        if cfg.sim.render_process:
            self._remote = RemoteCamera(source.camera)
            source.camera = self._remote
        return source

    def camera(self, say: Callable[[str], None]) -> BenchCamera:
        """The synthetic camera (`open_camera`) with its floor calibration (`floor`, as
        `sim.calibration` says) and the tracker for its marker (`camera.tracker` if set,
        else `sim_tracker`), as a live webcam with the faults `sim.frame_delay_s`,
        `sim.camera_buffers` and `sim.low_light_fps` (or the URL's), which the loop is not
        told (`gpibot.vision.sim_webcam`)."""
        cfg = self._cfg
        source = self.open_camera(cfg)
        if cfg.sim.calibration == "rendered":
            say("calibrating the synthetic camera from rendered board views ...")
        floor = SimBench.floor(source, cfg.sim.calibration)
        tracker = (load_tracker(cfg.camera.tracker) if cfg.camera.tracker
                   else sim_tracker(cfg, source.camera.config.marker, source.size[0]))
        _, faults = split_faults(self.camera_url)
        webcam = SimWebcam(source, faults, clock=self._clock, wait_until=self._webcam_wait())
        return BenchCamera(webcam, floor, source.url, tracker, paced=False)

    def _webcam_wait(self) -> Callable[[float], None] | None:
        """How the webcam waits for bench time t (s): None, it sleeps on the clock."""
        return None

    @staticmethod
    def floor(source: SimSource, how: str) -> FloorCalibration:
        """The floor calibration of the synthetic camera: "rendered" calibrates the camera
        from held-board views and the floor from a board laid on it, all rendered, as a
        user calibrates the bench (so the measurements carry calibration error); "exact" is
        the renderer's own model (a perfect `gpibot calibrate floor`)."""
        if how == "exact":
            return FloorCalibration(source.camera.intrinsics, source.camera.pose)
        return rendered_floor_calibration(source.camera.config)

    def pose(self, t: float) -> Pose:
        """Robot 1's true pose (m, m, rad) at session time `t` (s)."""
        return self._robots.poses(t)[0]

    def poses(self, t: float) -> list[tuple[int, Pose]]:
        """(marker id, true pose) of every robot at session time `t` (s), robot 1 first; a
        robot in `hidden` wears a tag no robot is looked for by (its own is covered), so
        the tracker cannot find it, while its truth is still filmed."""
        spare = max(self.marker_ids) + 1
        return [(spare + k if k in self.hidden else marker, pose)
                for k, (marker, pose) in enumerate(zip(self.marker_ids, self._robots.poses(t),
                                                       strict=True))]

    def close(self) -> None:
        """Stop the robots (their process, or unregister their ports); stop the render
        process."""
        self._robots.close()
        if self._remote is not None:
            self._remote.close()
            self._remote = None


class SimTimeBench(SimBench):
    """The simulated bench in simulated time (module docstring): the clock is the links'
    (`SimLink.now`), and it moves only when a link is advanced, by waiting for acks or the
    next frame; the robots' links move together (`SharedTimeLink`). Renders in this process
    (`sim.render_process` does not apply)."""

    label: ClassVar[str] = "simulated bench, simulated time"

    def __init__(self, cfg: RunConfig, trajectory: Trajectory | Sequence[Trajectory], *,
                 start: Pose | None = None) -> None:
        self.links: list[SimLink] = []
        """The open links, robot by robot in the order opened."""
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, render_process=False))
        super().__init__(cfg, trajectory, self.now, start=start)

    def _place(self, starts: list[Pose]) -> LocalRobots:
        """The robots, in this process: their links are advanced from here."""
        return LocalRobots(robot_specs(self._cfg, starts), self._clock, self.t0)

    @property
    def robots(self) -> list[SimRobot]:
        """Every robot (its plant and fake robot), robot 1 first."""
        assert isinstance(self._robots, LocalRobots)
        return self._robots.robots

    @property
    def plant(self) -> BoeBot:
        """Robot 1's true Boe-Bot."""
        return self.robots[0].plant

    @property
    def bot(self) -> FakeBot:
        """Robot 1's fake robot."""
        return self.robots[0].bot

    def now(self) -> float:
        """Simulated time (s): the links', 0 before the first link is opened."""
        return max((link.now for link in self.links), default=0.0)

    def scheduling(self) -> AbstractContextManager[str]:
        """Normal priority: a real-time thread that never waits would take a core."""
        return nullcontext("normal (simulated time)")

    def open_link(self, robot: int = 0) -> SimLink:
        """A `SimLink` to robot `robot`'s (0-based) fake robot from now on, moving in step
        with the other robots' links (after a closed one: connect again)."""
        bot = self.robots[self.wiring[robot]].bot
        link = SharedTimeLink(bot, self._cfg.link, start=self.now(), peers=self.links)
        self.links[:] = [peer for peer in self.links if peer.bot is not bot] + [link]
        return link

    def _webcam_wait(self) -> Callable[[float], None]:
        """The webcam waits by advancing the links (and so the robots) to simulated time t."""
        def advance(t: float) -> None:
            assert self.links, "open_link() before reading frames"
            self.links[-1].advance(t)
        return advance

    def frames(self, camera: BenchCamera) -> Frames:
        """The simulated webcam's frames in simulated time (`SimTimeFrames`); needs a link
        open."""
        assert self.links, "open_link() before frames()"
        return SimTimeFrames(camera.source, self.now)


class SharedTimeLink(SimLink):
    """A `SimLink` among the links of one simulated bench (`peers`, this one included),
    which share its time: advancing any of them (waiting for its acks, for a frame)
    advances them all, so that every robot's fake robot, plant and link are at the bench's
    one time. A closed link stays where it stopped."""

    def __init__(self, bot: FakeBot, config: LinkConfig, *, start: float,
                 peers: list[SimLink]) -> None:
        super().__init__(bot, config, start=start)
        self.peers = peers

    def advance(self, t_end: float) -> None:
        """Run every open link of the bench up to time `t_end` (s)."""
        for link in self.peers if self in self.peers else [*self.peers, self]:
            SimLink.advance(link, t_end)


class SimTimeFrames:
    """Frames in simulated time (a `gpibot.loop.bench.Frames`): the simulated webcam read
    in turn, its waits advancing the links (`SimTimeBench._webcam_wait`), so each frame is
    stamped on arrival as in real time. The loop's own work takes no time, so none is
    skipped."""

    def __init__(self, source: FrameSource, clock: Callable[[], float]) -> None:
        self.source, self.clock = source, clock
        self.closed = False
        self.error: BaseException | None = None
        self.missed = 0

    def take(self, timeout_s: float) -> Delivered | None:
        """The next frame when it reaches the host (`timeout_s` does not apply: simulated
        time never waits for nothing); None once the source has ended."""
        frame = None if self.closed else self.source.read()
        if frame is None:
            self.closed = True
            return None
        return Delivered(frame, self.clock(), 0)

    def stop(self) -> None:
        """Nothing runs between takes."""


def sim_tracker(cfg: RunConfig, marker: MarkerConfig, width_px: int) -> TrackerConfig:
    """The tracker for the synthetic camera: its own marker, the bench's refinement and
    search window (scaled to an image `width_px` wide)."""
    roi = round(cfg.sim.roi_half_px * width_px / 352)
    return TrackerConfig(marker=marker, roi_half_px=roi,
                         fiducial=fiducial_settings(cfg.sim.corner_refinement),
                         exposure_s=CAMERA_PRESETS[cfg.sim.camera_preset].get("exposure_s", 0.0))
