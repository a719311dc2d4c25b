"""What the loop hands a viewer, once per frame on the control thread: `LoopFrame`, built
from references to objects the loop has finished with (no copy, no conversion), so that
publishing costs the loop a few microseconds. `gpibot.view.snapshot` turns it into what
the browser is sent."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from gpibot.link.core import LinkStats
from gpibot.loop.step import Step
from gpibot.vision.camera import Frame
from gpibot.vision.group import GroupMeasurer
from gpibot.vision.pipeline import Measurement, VisionMeasurer


@dataclass(frozen=True)
class LoopFrame:
    """One frame as the loop saw it, for one robot (see the module docstring). `step` is
    None before go (and for a group's robot that is stopped); `link` holds (sent, acked,
    lost, late, check failures, reconnects, robot resets) of this robot's link; `latency_s`
    is the newest capture-to-applied latency known (s), or None. A group's loop publishes
    one per robot per frame, robot 1 first, all with the same `frame` and `measurer` (the
    group's, which found them all): `robot` is its number (1..N; 1 for a single robot),
    `intervened` whether the safety layer changed its input on this frame."""

    frame: Frame
    measurement: Measurement
    step: Step | None
    measurer: VisionMeasurer | GroupMeasurer
    link: tuple[int, int, int, int, int, int, int]
    connected: bool
    latency_s: float | None
    robot: int = 1
    intervened: bool = False


Publish = Callable[[LoopFrame], None]
"""Takes a `LoopFrame` on the control thread; must return at once."""


def link_counters(stats: LinkStats) -> tuple[int, int, int, int, int, int, int]:
    """The counters a `LoopFrame` carries, read from the link's live statistics."""
    return (stats.frames_sent, stats.frames_acked, stats.frames_lost, stats.frames_late,
            stats.check_failures, stats.reconnects, stats.robot_resets)


LINK_KEYS = ("frames_sent", "frames_acked", "frames_lost", "frames_late", "check_failures",
             "reconnects", "robot_resets")
