"""The simulated bench's robots: each a true Boe-Bot driven by a fake robot running the
firmware (`SimRobot`), here in this process (`LocalRobots`, reached through ``fakebot://``
ports or directly) or in a child process (`gpibot.loop.remote_robots.RemoteRobots`,
reached through loopback sockets). Both have `urls`, `poses` and `close`."""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Callable, Sequence

from gpibot.link.fakebot import FakeBot
from gpibot.link.handlers.protocol_fakebot import attach, detach
from gpibot.loop.config import RunConfig
from gpibot.plants.boebot import BoeBot
from gpibot.vision.render import Pose

_names = itertools.count()
SERVO_HOLD_S = 0.025  # the servos relax after a gap this long between pulses (s)


class SimRobot:
    """One simulated robot: the true Boe-Bot (`plant`), the fake robot running the firmware
    that drives it (`bot`, with this as its `PulseSink`), and the fakebot:// port it is
    reached through in this process (`url`). The plant is advanced lazily, to each servo
    pulse and to each pose asked of it."""

    def __init__(self, cfg: RunConfig, start: Pose, seed: int, clock: Callable[[], float],
                 t0: float) -> None:
        """`start`: where the robot is meant to be put down (m, m, rad);
        `cfg.sim.placement_error` is added to it; `seed` seeds its slip noise; `t0` (s, on
        `clock`) is the plant's time 0."""
        self._lock = threading.Lock()
        x0, y0, th0 = start
        dx, dy, dth = cfg.sim.placement_error
        self.plant = BoeBot(cfg.sim.robot, seed, (x0 + dx, y0 + dy, th0 + dth),
                            pulse_hold_s=SERVO_HOLD_S)
        self.t0 = t0
        self.bot = FakeBot(firmware=cfg.sim.firmware, faults=cfg.sim.faults, plant=self,
                           start=t0, record=1000)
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
    """The simulated robots in this process (`robots`), put down at `starts` (m, m, rad;
    `cfg.sim.placement_error` is added, robot k's slip seeded `cfg.sim.seed + k`), their
    times on `clock` from `t0` (s), each served as a fakebot:// port (`urls`)."""

    def __init__(self, cfg: RunConfig, starts: Sequence[Pose], clock: Callable[[], float],
                 t0: float) -> None:
        self.robots = [SimRobot(cfg, pose, cfg.sim.seed + k, clock, t0)
                       for k, pose in enumerate(starts)]
        self.urls = tuple(r.url for r in self.robots)
        """Every robot's port, robot 1 first."""

    def poses(self, t: float) -> list[Pose]:
        """Every robot's true pose (m, m, rad) at session time `t` (s), robot 1 first."""
        return [robot.pose(t) for robot in self.robots]

    def close(self) -> None:
        """Unregister the fake robots' ports."""
        for robot in self.robots:
            robot.close()
