"""`SimLink`: the host's link and a `FakeBot` coupled in simulated time.

The same `LinkCore` that `Link` drives over a port, driven here against the fake robot with
an explicit clock: the caller moves time forward with `advance(t)`. Nothing sleeps, so a
simulated bench runs faster than real time and every run is reproducible.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.core import Ack, LinkConfig, LinkCore, LinkStats
from gpibot.link.fakebot import FakeBot
from gpibot.link.versions import check_driven, check_trims, trims_unanswered


class SimLink:
    """A link to `bot` with `latency_s` each way; times in seconds of simulated time."""

    def __init__(self, bot: FakeBot, config: LinkConfig | None = None, *,
                 latency_s: float = 0.001, start: float = 0.0, max_step_s: float = 0.001,
                 seq: int = 0) -> None:
        self.bot = bot
        self.core = LinkCore(config, seq=seq)
        self.latency_s = latency_s
        self.max_step_s = max_step_s
        self.now = start
        self.silent = False  # True: the host writes nothing (to exercise the watchdog)
        self._port_up = True
        self._opened = start  # the fault schedule's epoch (`Faults.disconnect_every_s`)
        self._inflight: deque[tuple[float, int]] = deque()  # robot -> host: (arrival, byte)
        self._closed = False

    def advance(self, t_end: float) -> None:
        """Run host and robot up to time `t_end` (s); after `close`, nothing moves."""
        while self.now < t_end and not self._closed:
            candidates = [t_end, self.now + self.max_step_s, self.core.next_deadline()]
            due = self.bot.next_output_time()
            if due is not None:
                candidates.append(due)
            if self._inflight:
                candidates.append(self._inflight[0][0])
            t = max(self.now, min(candidates))
            self.now = t
            self._follow_faults(t)
            for when, b in self.bot.run_until(t):
                if self._port_up:
                    self._inflight.append((when + self.latency_s, b))
            arrived = bytearray()
            while self._inflight and self._inflight[0][0] <= t:
                arrived.append(self._inflight.popleft()[1])
            if arrived:
                self.core.receive(bytes(arrived), t)
            out = self.core.poll(t)
            if out and not self.silent and self._port_up:
                self.bot.receive(out, t + self.latency_s)

    def _follow_faults(self, t: float) -> None:
        """Drop and restore the port on the fake robot's disconnect schedule, if it has one."""
        faults = self.bot.faults
        origin = faults.disconnects_from(self._opened, self.bot.driven_since)
        if origin is None:  # no schedule: the port is the caller's (`disconnect`)
            return
        up = faults.link_up(t, origin)
        if up and not self._port_up:
            self.reconnect()
        elif not up and self._port_up:
            self.disconnect()

    def disconnect(self) -> None:
        """The port drops (as `Link` sees it): bytes in flight are lost both ways."""
        self._port_up = False
        self._inflight.clear()
        self.core.connection_lost(self.now)

    def reconnect(self) -> None:
        """The port is back: the core sends stop first, then handshakes (`Link._reopen`)."""
        self._port_up = True
        self.core.connection_restored(self.now)

    def handshake(self, timeout_s: float | None = None) -> int:
        """Handshake in simulated time (at most `timeout_s`, default
        `config.handshake_timeout_s`); returns the firmware's protocol version."""
        timeout_s = self.core.config.handshake_timeout_s if timeout_s is None else timeout_s
        self.core.handshake(self.now)
        deadline = self.now + timeout_s
        while self.core.version is None and self.now < deadline:
            self.advance(min(deadline, self.now + 0.01))
        if self.core.version is None:
            raise GpibotError(f"simulated robot: no handshake reply within {timeout_s:g} s")
        return check_driven("simulated robot", self.core.version)

    @property
    def constants(self) -> p.Constants | None:
        """The constants the firmware reported after the last handshake (`Link.constants`)."""
        return self.core.constants

    def store_trims(self, left: int | None, right: int | None,
                    timeout_s: float = 2.0) -> p.Trims:
        """`Link.store_trims` in simulated time (at most `timeout_s` of it)."""
        check_trims("simulated robot", self.core.version)
        self.core.request_trims(left, right)
        deadline = self.now + timeout_s
        while self.core.trims_pending and self.now < deadline and not self._closed:
            self.advance(min(deadline, self.now + 0.01))
        if self.core.trims_pending or self.core.trims is None:
            raise trims_unanswered("simulated robot", timeout_s, (left, right),
                                   self.core.trims)
        return self.core.trims

    def send(self, left: int, right: int, frame_id: Any = None) -> None:
        """Make (left, right) pulse widths, PULSOUT units, the latest command, at `now`."""
        self.core.command(left, right, frame_id, self.now)

    def stop(self) -> None:
        self.core.stop(self.now)

    def acks(self) -> list[Ack]:
        out = list(self.core.acks)
        self.core.acks.clear()
        return out

    def wait_acks(self, count: int, timeout_s: float) -> bool:
        """Advance simulated time until `count` frames are acknowledged in total, at most
        `timeout_s`; whether they were."""
        deadline = self.now + timeout_s
        while self.core.stats.frames_acked < count and self.now < deadline and not self._closed:
            self.advance(min(deadline, self.now + 0.01))
        return self.core.stats.frames_acked >= count

    @property
    def stats(self) -> LinkStats:
        """A snapshot of the counters, as `Link.stats` gives."""
        return self.core.stats.copy()

    def reset_stats(self) -> None:
        self.core.reset_stats()

    @property
    def connected(self) -> bool:
        """True while the simulated port is up (see `disconnect`) and until `close`."""
        return self._port_up and not self._closed

    @property
    def error(self) -> str | None:
        return None

    def close(self) -> None:
        """Stop the robot as `Link.close` does: advance until the robot acknowledges a stop,
        at most `config.close_timeout_s` of simulated time; then nothing moves."""
        if self._closed:
            return
        if self.core.mode == "run":
            self.core.stop(self.now)
            acked = self.core.stats.frames_acked
            deadline = self.now + self.core.config.close_timeout_s
            while self.now < deadline and not self.core.stopped_since(acked):
                self.advance(min(deadline, self.now + 0.005))
        self._closed = True

    @property
    def robot(self) -> p.Status | None:
        return self.core.robot

    @property
    def loop_period_s(self) -> float | None:
        """The Stamp's loop period (s), learnt from its replies (`LinkCore.loop_period_s`)."""
        return self.core.loop_period_s

    def next_event(self) -> float:
        """When something is next due, for callers that want to step event by event."""
        due = self.bot.next_output_time()
        arrival = self._inflight[0][0] if self._inflight else math.inf
        return min(self.core.next_deadline(), arrival, math.inf if due is None else due)
