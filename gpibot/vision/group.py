"""Several robots under one camera: one tracker pass per frame for all of them.

Each robot carries its own fiducial id. Per frame, each robot is searched in its own window
around its prediction (the window `VisionMeasurer` would search for it alone); the robots
not found there, and those with nowhere to look, are then looked for together in one
whole-frame pass. A marker is only ever given to the robot whose id it carries: a
neighbour's tag inside a robot's window, or two tags side by side, are told apart by id,
never by position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from gpibot.config import ConfigError
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.camera import Frame
from gpibot.vision.pipeline import Measurement, VisionMeasurer
from gpibot.vision.tracker import Detection, Missing, Motion, Tracker, TrackerConfig


@dataclass(frozen=True)
class Prediction:
    """Where a robot is expected in the next frame: its axle midpoint `xy_m` on the floor
    (m), its speed (m/s; with the tracker's `exposure_s` it gives the marker's smear) and
    heading (rad, from floor +X, anticlockwise; None: the last measured one)."""

    xy_m: tuple[float, float]
    speed_mps: float | None = None
    theta_rad: float | None = None


class GroupMeasurer:
    """One tracker pass per frame for N robots, each with its own marker id.

    `tracker` configures the marker every robot carries (its kind, dictionary, size, height
    and offset; its `marker_id` is not used): `marker_ids` gives each robot's id, robot 1
    first. One `Tracker` (its detectors built once) serves them all.
    """

    def __init__(self, floor: FloorCalibration, tracker: TrackerConfig | None,
                 marker_ids: Sequence[int]) -> None:
        config = tracker or TrackerConfig()
        if config.marker.kind != "aruco":
            raise ConfigError("marker.kind: several robots need fiducials (aruco), each with "
                              f"its own id; a {config.marker.kind} carries no id")
        ids = [int(i) for i in marker_ids]
        if not ids:
            raise ConfigError("marker_ids: no robot given")
        for k, marker_id in enumerate(ids):
            if marker_id < 0:
                raise ConfigError(f"marker_ids: robot {k + 1} has marker id {marker_id}; each "
                                  f"robot needs its own id (0 or more)")
            if marker_id in ids[:k]:
                raise ConfigError(f"marker_ids: robots {ids.index(marker_id) + 1} and {k + 1} "
                                  f"both have marker id {marker_id}; each robot needs its own")
        self.marker_ids = tuple(ids)
        self.floor = floor
        self.tracker = Tracker(config, camera=floor.camera)
        self._robots = [VisionMeasurer(floor, self.tracker, marker_id=i) for i in ids]

    def reset(self) -> None:
        """Forget every robot's last position: the next frame is searched whole."""
        for robot in self._robots:
            robot.reset()

    def measure_all(self, frame: Frame,
                    predictions: Sequence[Prediction | None]) -> list[Measurement]:
        """One Measurement per robot, in `marker_ids` order. Each robot is searched in its
        own window around its prediction (None: around where it was last found, as
        `VisionMeasurer.measure`); robots with neither, or not found in their window, are
        looked for in one whole-frame pass. A marker is given only to the robot whose id it
        carries (ids are checked), never to a neighbour; a robot not in view gets a
        Measurement without a position, whose `reason` says why.

        Raises `FrameError` for a frame that is not the calibrated size.
        """
        if len(predictions) != len(self._robots):
            raise ValueError(f"measure_all: {len(predictions)} predictions for "
                             f"{len(self._robots)} robots")
        self._robots[0].check_size(frame)
        found: list[Detection | Missing | None] = []
        motions: list[Motion | None] = []
        for robot, p in zip(self._robots, predictions, strict=True):
            hint, half, motion = (robot.window() if p is None
                                  else robot.window(p.xy_m, p.theta_rad, p.speed_mps))
            result = self.tracker.track_window(frame.image, hint, half, motion,
                                               marker_id=robot.marker_id)
            # As `Tracker.track`: an ambiguous window is not retried in the whole frame.
            retry = isinstance(result, Missing) and not result.ambiguous
            found.append(None if retry else result)
            motions.append(motion)
        lost = [k for k, f in enumerate(found) if f is None]
        if lost:
            whole = self.tracker.track_frame(frame.image, [self.marker_ids[k] for k in lost],
                                             [motions[k] for k in lost])
            for k, in_frame in zip(lost, whole, strict=True):
                found[k] = in_frame
        out = []
        for robot, f in zip(self._robots, found, strict=True):
            assert f is not None
            out.append(robot.accept(frame, f))
        return out
