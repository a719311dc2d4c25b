"""The simulated bench's robots: each a true Boe-Bot driven by a fake robot running the
firmware (`SimRobot`), here in this process (`LocalRobots`, reached through ``fakebot://``
ports or directly) or in a child process (`gpibot.loop.remote_robots.RemoteRobots`,
reached through loopback sockets). Both have `urls`, `poses` and `close`."""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from gpibot.link.fakebot import FakeBot, Faults, Firmware
from gpibot.link.handlers.protocol_fakebot import attach, detach
from gpibot.plants.boebot import BoeBot, BoeBotParams

if TYPE_CHECKING:  # the robots' child process imports this module, not the session's
    from gpibot.loop.config import RunConfig

Pose = tuple[float, float, float]
"""x, y (m), heading (rad): `gpibot.vision.render.Pose`, which the child need not import."""

_names = itertools.count()
SERVO_HOLD_S = 0.025  # the servos relax after a gap this long between pulses (s)


@dataclass(frozen=True)
class RobotSpec:
    """What one simulated robot is built from: the true Boe-Bot's parameters, where it is
    put down (m, m, rad; the placement error included), the seed of its slip noise, and its
    fake robot's firmware and faults. Small and picklable: the robots' child process is
    built from these without importing the session's configuration."""

    plant: BoeBotParams
    start: Pose
    seed: int
    firmware: Firmware
    faults: Faults


def robot_specs(cfg: RunConfig, starts: Sequence[Pose]) -> list[RobotSpec]:
    """The robots of `cfg.sim` meant to be put down at `starts` (m, m, rad):
    `cfg.sim.placement_error` added to each, robot k's slip seeded `cfg.sim.seed + k`."""
    dx, dy, dth = cfg.sim.placement_error
    return [RobotSpec(cfg.sim.robot, (x + dx, y + dy, th + dth), cfg.sim.seed + k,
                      cfg.sim.firmware, cfg.sim.faults)
            for k, (x, y, th) in enumerate(starts)]


class SimRobot:
    """One simulated robot (`spec`): the true Boe-Bot (`plant`), the fake robot running the
    firmware that drives it (`bot`, with this as its `PulseSink`), and the fakebot:// port
    it is reached through in this process (`url`). The plant is advanced lazily, to each
    servo pulse and to each pose asked of it."""

    def __init__(self, spec: RobotSpec, clock: Callable[[], float], t0: float) -> None:
        """`t0` (s, on `clock`) is the plant's time 0."""
        self._lock = threading.Lock()
        self.plant = BoeBot(spec.plant, spec.seed, spec.start, pulse_hold_s=SERVO_HOLD_S)
        self.t0 = t0
        self.bot = FakeBot(firmware=spec.firmware, faults=spec.faults, plant=self, start=t0,
                           record=1000)
        self.name = f"gpibot-bench-{os.getpid()}-{next(_names)}"
        attach(self.name, self.bot, clock=clock)
        self.url = f"fakebot://{self.name}"

    def _advance_to(self, t: float) -> None:
        dt = t - self.t0 - self.plant.t
        if dt > 0:
            self.plant.advance(dt)

    def apply_pulses(self, left: int, right: int) -> None:
        """The firmware's servo pulses (`PulseSink`), applied at the time it emitted them."""
        with self._lock:
            self._advance_to(self.bot.pulses[-1].t)
            self.plant.apply_pulses(left, right)

    def pose(self, t: float) -> Pose:
        """The true pose (m, m, rad) at session time `t` (s); never moves the plant back."""
        with self._lock:
            self._advance_to(t)
            x, y, th = self.plant.pose
            return (float(x), float(y), float(th))

    def close(self) -> None:
        """Unregister the fake robot's port."""
        detach(self.name)


class LocalRobots:
    """The simulated robots `specs` in this process (`robots`), their times on `clock` from
    `t0` (s), each served as a fakebot:// port (`urls`)."""

    def __init__(self, specs: Sequence[RobotSpec], clock: Callable[[], float],
                 t0: float) -> None:
        self.robots = [SimRobot(spec, clock, t0) for spec in specs]
        self.urls = tuple(r.url for r in self.robots)
        """Every robot's port, robot 1 first."""

    def poses(self, t: float) -> list[Pose]:
        """Every robot's true pose (m, m, rad) at session time `t` (s), robot 1 first."""
        return [robot.pose(t) for robot in self.robots]

    def close(self) -> None:
        """Unregister the fake robots' ports."""
        for robot in self.robots:
            robot.close()
