"""The bench the loop runs on, behind one interface, `Bench`, so that nothing in the session
knows which it drives:

- `RealBench`: the robot on its port (or each robot of a group on its own) and a camera
  over the floor, in real time;
- `gpibot.loop.simulated_bench.SimBench`: the simulated Boe-Bot behind the fake robot's
  byte protocol, filmed by the synthetic camera, in real time (`gpibot run`'s default);
- `gpibot.loop.simulated_bench.SimTimeBench`: the same simulated robot in *simulated* time,
  where waiting for the next frame moves the clock on instead of sleeping.

A bench owns the clock (`now`), the robots' links (`open_link`) and the next frame
(`frames`); it opens the camera with its floor calibration and tracker (`camera`), says
how the loop's tracking error is measured (`error_basis`) and under which scheduling its
threads run (`scheduling`), and releases what it holds (`close`).
`gpibot.loop.session.open_bench` is the one place that chooses, from the config.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import ClassVar, Protocol

from gpibot.clock import now
from gpibot.link.api import RobotLink
from gpibot.link.link import Link
from gpibot.loop.capture import CapturedFrames, Delivered
from gpibot.loop.config import RunConfig
from gpibot.loop.priority import realtime
from gpibot.vision.calibration import FloorCalibration, load_floor
from gpibot.vision.camera import FrameSource, open_source
from gpibot.vision.pipeline import load_tracker
from gpibot.vision.tracker import TrackerConfig


@dataclass(frozen=True)
class BenchCamera:
    """The camera as the loop uses it: the source; its floor calibration and where that came
    from (a file, or the source's URL); the tracker settings (None: the tracker's defaults);
    whether the capture thread paces the source at its frame rate (a source that does not
    wait for time itself)."""

    source: FrameSource
    floor: FloorCalibration
    floor_origin: str
    tracker: TrackerConfig | None
    paced: bool


class Frames(Protocol):
    """The frames of a bench's camera as the loop takes them, newest first."""

    @property
    def closed(self) -> bool:
        """True once the source has ended (or failed: `error`)."""
        ...

    @property
    def error(self) -> BaseException | None:
        """Why the camera failed, if it did."""
        ...

    @property
    def missed(self) -> int:
        """Frames the bench never delivered because it fell behind (paced slots missed)."""
        ...

    def take(self, timeout_s: float) -> Delivered | None:
        """The next frame, waiting up to `timeout_s` (s) of bench time; None if none came."""
        ...

    def stop(self) -> None:
        """No more frames wanted (the source itself is closed by the loop)."""
        ...


class Bench(Protocol):
    """What the loop needs of a bench (see the module docstring)."""

    label: ClassVar[str]
    """How the start event names it: "robot", "simulated bench", ..."""
    error_basis: ClassVar[str]
    """What the tracking error is measured from: "truth" where the bench knows the true pose,
    else "measurement" (`SessionMetrics.error_source`)."""

    @property
    def url(self) -> str:
        """The robot's port as the user names it (messages and the log); robot 1's."""
        ...

    @property
    def urls(self) -> tuple[str, ...]:
        """Every robot's port, robot 1 first (one for a single robot)."""
        ...

    def now(self) -> float:
        """The bench's clock (s): the session clock in real time, else simulated time."""
        ...

    def scheduling(self) -> AbstractContextManager[str]:
        """Enter the scheduling the session's threads run under; yields it in words."""
        ...

    def camera(self, say: Callable[[str], None]) -> BenchCamera:
        """Open the camera (`say` tells the user about a slow step)."""
        ...

    def open_link(self, robot: int = 0) -> RobotLink:
        """Open the link of robot `robot` (0-based; not yet handshaken)."""
        ...

    def frames(self, camera: BenchCamera) -> Frames:
        """Start delivering `camera`'s frames."""
        ...

    def close(self) -> None:
        """Release what the bench holds (after the link and the camera are closed)."""
        ...


def open_camera(cfg: RunConfig, clock: Callable[[], float]) -> BenchCamera:
    """The configured camera (`camera.source`, its floor calibration file `camera.floor`,
    the tracker file `camera.tracker`); a live one paces itself, a file or folder is
    paced."""
    cam = cfg.camera
    source = open_source(cam.source, width=cam.width, height=cam.height, fps=cam.fps,
                         clock=clock, options=cam.options)
    try:
        tracker = load_tracker(cam.tracker) if cam.tracker else None
        floor = load_floor(cam.floor)
    except BaseException:
        source.close()
        raise
    return BenchCamera(source, floor, cam.floor, tracker, paced=not source.live)


class RealBench:
    """The robot on its port (`link.url`) and a camera over the floor (`open_camera`), in
    real time, at `realtime_priority` where the system permits it."""

    label: ClassVar[str] = "robot"
    error_basis: ClassVar[str] = "measurement"

    def __init__(self, cfg: RunConfig) -> None:
        self._cfg = cfg

    @property
    def url(self) -> str:
        """`link.url`, or robot 1's port."""
        return self.urls[0]

    @property
    def urls(self) -> tuple[str, ...]:
        """Each robot's port (`robots[i].port`); `link.url` for a single robot."""
        return tuple(r.port for r in self._cfg.robots) or (self._cfg.link.url,)

    def now(self) -> float:
        """The session clock (`gpibot.clock.now`)."""
        return now()

    def scheduling(self) -> AbstractContextManager[str]:
        """`realtime_priority` (`gpibot.loop.priority.realtime`)."""
        return realtime(self._cfg.realtime_priority)

    def camera(self, say: Callable[[str], None]) -> BenchCamera:
        """The configured camera (`open_camera`)."""
        return open_camera(self._cfg, self.now)

    def open_link(self, robot: int = 0) -> RobotLink:
        """`Link.open` on robot `robot`'s port (0-based; each link its own thread)."""
        return Link.open(self.urls[robot], self._cfg.link, clock=self.now)

    def frames(self, camera: BenchCamera) -> Frames:
        """The capture thread (`gpibot.loop.capture.CapturedFrames`), started."""
        return CapturedFrames(camera.source, self.now, paced=camera.paced)

    def close(self) -> None:
        """Nothing to release: the link and the camera are closed by the loop."""
