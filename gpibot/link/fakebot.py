"""A fake Boe-Bot: a BASIC Stamp 2 running the firmware file, behind a faulty serial line.

`FakeBot` loads a PBASIC program (by default the shipped ``firmware/gpibot.bs2``) into the
interpreter (`gpibot.firmware.Stamp`), which runs it statement by statement with the BS2's
timing (`gpibot.firmware.timing`). Around it, the robot's hardware:

* the serial line: bytes from the host are serialised at 9600 baud onto the Stamp's serial
  input (P0 from the eb500, P16 from the programming port) and whatever the program sends
  on P1 or P16 goes back. The Stamp has no receive buffer: a byte that arrives while the
  program is not in ``SERIN`` is lost (`BotCounters.bytes_lost_busy`);
* the eb500's connection-status output, on `Firmware.connected_pin` (P5): high while the
  host's link is open (`set_link`) and the eb500 is connected (`Faults.connect_after_s`);
  until it connects, the host's bytes and the Stamp's are lost (`bytes_lost_unlinked`);
* the servos: every ``PULSOUT`` on P13 (left) and P12 (right) is recorded with its time
  (`pulse_train`); each P12 pulse closes one loop's pair (`pulses`), which drives the
  optional plant (`PulseSink`).

Faults (`Faults`) corrupt, drop, delay (with jitter) and coalesce bytes in either
direction, seeded, can keep the eb500 unconnected for a while, and can brown the Stamp out
(`Faults.brownout_at_s`: a reset, as `FakeBot.reset`). What the robot
did is read from what it says, as the host would: every reply the program sends is decoded
(`gpibot.link.protocol`) before the line damages it, and reports the outcome of the loop
before it. That gives the counters (`BotCounters`); a reply that reports a frame applied is
matched with the command frame of that seq the Stamp received (after line damage), which
gives `Applied`. The fake robot knows nothing of the program's insides or of the order of
its statements.

Time is whatever the caller says it is: ``receive(data, t)`` and ``run_until(t)`` take
times in seconds, so the same robot runs in simulated time (tests, ``gpibot sim``) and in
real time (the ``fakebot://`` port, ``gpibot fake-robot --pty``).
"""

from __future__ import annotations

import functools
import heapq
import math
import random
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from gpibot.config import ConfigError, bounds
from gpibot.firmware import SHIPPED, Program, Stamp, parse, parse_file
from gpibot.firmware.timing import byte_time_s
from gpibot.firmware.tokenizer import Tokenized, tokenized_from
from gpibot.link import protocol as p
from gpibot.link.stamp_loader import Loader, StampLoader

SERVO_LEFT_PIN = 13
SERVO_RIGHT_PIN = 12


class PulseSink(Protocol):
    """Anything that takes the servo pulses a loop emits (e.g. the simulated Boe-Bot)."""

    def apply_pulses(self, left: int, right: int) -> None:
        """`left`/`right`: PULSOUT units (2 us) just sent to P13 / P12, trim included."""


@dataclass(frozen=True)
class Firmware:
    """What the fake robot's Stamp runs, and how it is wired to the host."""

    source: str = field(default="", metadata=bounds(
        doc="PBASIC 2.5 file the fake robot runs; empty: the shipped firmware/gpibot.bs2"))
    overrides: tuple[str, ...] = field(default=(), metadata=bounds(
        doc="CON values replaced by name before the program is loaded, as NAME=VALUE "
            "(e.g. [TrimL=3, SerinMs=80])"))
    echo: bool = field(default=False, metadata=bounds(
        doc="programming port (P16): every byte the host sends comes straight back"))
    connected_pin: int = field(default=5, metadata=bounds(
        ge=-1, le=15, doc="the eb500's connection status, high while the host's link is "
                          "open, on this pin; -1: not wired"))

    @property
    def path(self) -> Path:
        return Path(self.source) if self.source else SHIPPED

    def constants(self) -> dict[str, int]:
        """`overrides` as a mapping; a malformed entry is a `ConfigError` naming it."""
        out: dict[str, int] = {}
        for entry in self.overrides:
            name, sep, value = entry.partition("=")
            try:
                number: int | None = int(value.strip(), 0)
            except ValueError:
                number = None
            if not sep or not name.strip().isidentifier() or number is None or \
                    not -0x8000 <= number <= 0xFFFF:
                raise ConfigError(f"firmware override {entry!r}: expected NAME=VALUE with "
                                  "VALUE -32768..65535")
            out[name.strip()] = number & 0xFFFF  # a negative CON is its 16-bit complement
        return out


@dataclass(frozen=True)
class StampTiming:
    """How fast this Stamp is, relative to the timing table (`gpibot.firmware.timing`)."""

    scale: float = field(default=1.0, metadata=bounds(
        gt=0, doc="multiplies every statement's cost (1.5: a Stamp 1.5 times slower); "
                  "pulses, pauses and serial bytes keep their times"))


@dataclass(frozen=True)
class Faults:
    """Seeded fault injection. Rates are probabilities per byte, in each direction."""

    seed: int = 0
    corrupt: float = field(default=0.0, metadata=bounds(ge=0, le=1, doc="one bit flipped"))
    drop: float = field(default=0.0, metadata=bounds(ge=0, le=1, doc="byte lost"))
    delay_s: float = field(default=0.0, metadata=bounds(
        ge=0, le=10, doc="extra one-way latency (s)"))
    jitter_s: float = field(default=0.0, metadata=bounds(
        ge=0, le=1, doc="std of the extra one-way latency (s), drawn per write and per reply; "
                        "never below zero, and bytes keep their order"))
    burst_s: float = field(default=0.0, metadata=bounds(
        ge=0, le=1, doc="bytes are delivered in bursts on this grid (s), as a Bluetooth stack "
                        "coalesces them (0: as they come)"))
    connect_after_s: float = field(default=0.0, metadata=bounds(
        ge=0, doc="the eb500's connection comes up this long after start (pairing); until "
                  "then its status pin is low and the bytes either way are lost"))
    disconnect_every_s: float = field(default=0.0, metadata=bounds(
        ge=0, doc="transports drop the link this often (0: never)"))
    disconnect_for_s: float = field(default=0.5, metadata=bounds(ge=0))
    disconnect_from: str = field(default="open", metadata=bounds(
        choices=("open", "drive"), doc="the drops count from the first port open, or from "
                                       "the first command other than stop the robot applies"))
    brownout_at_s: float = field(default=0.0, metadata=bounds(
        ge=0, doc="the Stamp resets once, this long after the robot first drives (s), as "
                  "weak batteries do when the servos start: the firmware restarts with its "
                  "RAM cleared (0: never)"))

    def disconnects_from(self, epoch: float | None, driven_since: float | None) -> float | None:
        """When the disconnect schedule starts (s): `epoch` (the first port open) or
        `driven_since`, as `disconnect_from` says; None while it has not, or never."""
        if not self.disconnect_every_s:
            return None
        return epoch if self.disconnect_from == "open" else driven_since

    def link_up(self, t: float, origin: float | None) -> bool:
        """Whether the link is up at `t` (s) on the schedule started at `origin`."""
        if origin is None:
            return True
        return (t - origin) % (self.disconnect_every_s + self.disconnect_for_s) < \
            self.disconnect_every_s

    def link_epoch(self, t: float, origin: float | None) -> int:
        """How many drops the schedule started at `origin` has had by `t` (s)."""
        if origin is None:
            return 0
        return int((t - origin) // (self.disconnect_every_s + self.disconnect_for_s))


@dataclass(frozen=True)
class Applied:
    """A frame the firmware accepted, as its next reply reports: `left`/`right` pulse widths
    (650..850) before trim, as the frame carried them; `t` the time (s) the frame's last
    byte reached the Stamp.

    A HELLO is recorded too, as the stop it applies."""

    t: float
    seq: int
    left: int
    right: int


@dataclass(frozen=True)
class Pulses:
    """One loop's servo pulses: start time of the P13 pulse, PULSOUT units on P13 / P12."""

    t: float
    left: int
    right: int


@dataclass
class BotCounters:
    """What the firmware reported (one outcome per reply, after the first) and what the
    line did, for tests and for ``gpibot fake-robot`` to report."""

    loops: int = 0
    applied: int = 0
    timeouts: int = 0
    bad_checks: int = 0
    bad_flags: int = 0
    stale: int = 0
    hellos: int = 0
    trim_replies: int = 0  # T replies: TRIM frames answered (stored, or only queried)
    resets: int = 0  # `FakeBot.reset` calls: power cycles, the reset button
    restarts: int = 0  # the program started over (a RETURN with no GOSUB), RAM kept
    watchdog_stops: int = 0
    unlinked_loops: int = 0  # servo pulse pairs while the eb500 reported no connection
    bytes_lost_busy: int = 0
    bytes_lost_unlinked: int = 0
    bytes_dropped: int = 0
    bytes_corrupted: int = 0


class LineCounters(Protocol):
    """Where a `FaultyLine` counts what it did to the bytes."""

    bytes_dropped: int
    bytes_corrupted: int


class FaultyLine:
    """The serial line between the host and the Stamp with `Faults`, in caller-supplied time
    (s): latency (delay, jitter, the burst grid), bytes dropped or with a bit flipped
    (counted in `counters`), and the robot's bytes queued for the host in their order. One
    seeded random stream serves both directions, drawn in the order the bytes come."""

    def __init__(self, faults: Faults, counters: LineCounters, start: float) -> None:
        self.faults = faults
        self.counters = counters
        self._rng = random.Random(faults.seed)
        self._tx: list[tuple[float, int, int]] = []  # heap of (time complete, order, byte)
        self._tx_order = 0
        self._tx_free = start  # robot -> host bytes keep their order through the delay

    def latency(self, t: float) -> float:
        """When something sent at `t` (s) arrives: delay, jitter, then the burst grid."""
        f = self.faults
        arrival = t + f.delay_s
        if f.jitter_s:
            arrival = max(t, arrival + self._rng.gauss(0.0, f.jitter_s))
        if f.burst_s:
            arrival = math.ceil(arrival / f.burst_s) * f.burst_s
        return arrival

    def damage(self, b: int) -> int | None:
        """What the faulty line makes of byte `b`: None if dropped, maybe one bit flipped."""
        f = self.faults
        if f.drop and self._rng.random() < f.drop:
            self.counters.bytes_dropped += 1
            return None
        if f.corrupt and self._rng.random() < f.corrupt:
            b ^= 1 << self._rng.randrange(8)
            self.counters.bytes_corrupted += 1
        return b

    def emit(self, when: float, b: int, *, faulty: bool = True, arrival: float = 0.0) -> None:
        """Queue byte `b` for the host, complete at `when` (s). Faulty: through `damage`, and
        no earlier than `arrival` (s) or the byte before it. Not faulty: an echo, as sent."""
        if faulty:
            damaged = self.damage(b)
            if damaged is None:
                return
            b = damaged
            when = max(when, arrival, self._tx_free)
            self._tx_free = when
        heapq.heappush(self._tx, (when, self._tx_order, b))
        self._tx_order += 1

    def delivered(self, t: float) -> list[tuple[float, int]]:
        """The bytes complete at the host by `t` (s), (time, byte), taken off the line."""
        out = []
        while self._tx and self._tx[0][0] <= t:
            when, _, b = heapq.heappop(self._tx)
            out.append((when, b))
        return out

    def next_time(self) -> float | None:
        """When the next byte queued for the host will be complete (s), if one is queued."""
        return self._tx[0][0] if self._tx else None


_COUNTER = {p.OUT_APPLIED: "applied", p.OUT_TIMEOUT: "timeouts", p.OUT_BAD_CHECK: "bad_checks",
            p.OUT_BAD_FLAGS: "bad_flags", p.OUT_STALE: "stale"}


@functools.lru_cache(maxsize=16)
def _parsed(path: str, mtime_ns: int) -> Program:
    del mtime_ns  # part of the cache key only: an edited file is parsed again
    return parse_file(path)


def load_program(path: Path) -> Program:
    """The parsed program at `path`, cached while the file is unchanged."""
    try:
        mtime = path.stat().st_mtime_ns
    except OSError:
        mtime = 0  # parse_file reports the missing file
    return _parsed(str(path), mtime)


class FakeBot:
    """The firmware on a simulated Stamp, in caller-supplied time (s); see the module doc."""

    def __init__(self, *, firmware: Firmware | None = None, timing: StampTiming | None = None,
                 faults: Faults | None = None, plant: PulseSink | None = None,
                 start: float = 0.0, record: int = 100_000, loader: Loader | None = None) -> None:
        self.firmware = firmware or Firmware()
        self.timing = timing or StampTiming()
        self.faults = faults or Faults()
        self.loader_config = loader or Loader()
        self.loader: StampLoader | None = None
        """The download session while the Stamp is in download mode (programming port)."""
        self.flashed: Tokenized | None = None
        """What the last download brought, as tokenized in this process (None: not known)."""
        self.received = b""  # the last download's packets, as the Stamp accepted them
        self.downloads = 0  # downloads completed (the final 0 received)
        self._dtr = False
        self._break = False
        self.plant = plant
        self.counters = BotCounters()
        self.applied: deque[Applied] = deque(maxlen=record)
        self.driven_since: float | None = None
        """When the robot first applied a command other than stop (s), or None."""
        self.pulses: deque[Pulses] = deque(maxlen=record)
        self.pulse_train: deque[tuple[float, int, int]] = deque(maxlen=2 * record)
        self.stamp = self._new_stamp(load_program(self.firmware.path),
                                     self.firmware.constants(), start)
        self._linked_at = start + self.faults.connect_after_s
        self.set_link(True)
        self._byte_s = byte_time_s(self.stamp.line_baud)
        self.line = FaultyLine(self.faults, self.counters, start)
        self._rx_free = start
        self._horizon = start
        self._events: deque[tuple[float, Applied | Pulses]] = deque()
        self._left: tuple[float, int] | None = None
        self._decoder = p.Decoder()  # what the program says
        self._heard = p.Decoder()  # what the Stamp's serial input got
        self._frames: dict[int, tuple[float, p.Command]] = {}  # seq -> newest frame received
        self._replies = 0
        self.status = p.OUT_TIMEOUT | p.ST_STOPPED | p.ST_BOOT  # as the last reply said
        self.last_seq = 0
        self.browned_out_at: float | None = None  # when `Faults.brownout_at_s` reset it (s)

    # ---- the byte stream ---------------------------------------------------------------

    def _new_stamp(self, program: Program, overrides: dict[str, int], start: float) -> Stamp:
        return Stamp(program, overrides=overrides, start=start, scale=self.timing.scale,
                     on_pulse=self._pulse, on_output=self._said)

    # ---- the programming port --------------------------------------------------------

    def set_programming_lines(self, t: float, *, dtr: bool | None = None,
                              brk: bool | None = None) -> None:
        """The programming port's DTR (the Stamp's reset) or break changed at `t` (s). The
        Stamp starts when DTR falls: in download mode if the line is held in a break then,
        else running its program from the start."""
        if brk is not None:
            self._break = brk
        if dtr is None or dtr == self._dtr:
            return
        self._dtr = dtr
        if dtr:
            return
        self.run_until(t)
        if self._break:
            self.loader = StampLoader(self.loader_config, self._byte_s)
        else:
            self.loader = None
            self.reset(t)

    def _download_byte(self, b: int, t: float) -> None:
        loader = self.loader
        assert loader is not None
        for when, out in loader.feed(b, t):
            self.line.emit(when, out, faulty=False)
        if loader.done:
            self._run_download(loader, t)

    def _run_download(self, loader: StampLoader, t: float) -> None:
        """The download ended: run the program the image was tokenized from, with its
        constants; an image this process did not tokenize runs as a program that ENDs."""
        self.loader = None
        self.downloads += 1
        self.received = loader.image
        self.flashed = tokenized_from(loader.image)
        if self.flashed is not None:
            program = parse(self.flashed.source, self.flashed.name)
        else:
            program = parse("' {$STAMP BS2}\n' {$PBASIC 2.5}\nEND\n", "<unknown image>")
        self.stamp = self._new_stamp(program, {}, t)
        self._decoder.reset()
        self._replies = 0
        self._left = None
        self.status = p.OUT_TIMEOUT | p.ST_STOPPED | p.ST_BOOT
        self.set_link(True, t)

    # ---- the byte stream ---------------------------------------------------------------

    def receive(self, data: bytes, t: float) -> None:
        """Bytes the host sent at time `t` (s). They reach the Stamp one per byte time."""
        arrival = self.line.latency(t)
        for b in data:
            start = max(arrival, self._rx_free, self._horizon)
            self._rx_free = start + self._byte_s
            if self.loader is not None:
                self._download_byte(b, start + self._byte_s)
                continue
            if self.firmware.echo:
                self.line.emit(start + self._byte_s, b, faulty=False)
            if start < self._linked_at:
                self.counters.bytes_lost_unlinked += 1
                continue
            damaged = self.line.damage(b)
            if damaged is not None:
                self.stamp.receive(start, damaged)
                for frame in self._heard.feed(bytes([damaged])):
                    if isinstance(frame, p.Command):
                        self._frames[frame.seq] = (start + self._byte_s, frame)

    def run_until(self, t: float) -> list[tuple[float, int]]:
        """Run the firmware up to time `t` (s); return the bytes sent by then, (time, byte)."""
        brownout = self.faults.brownout_at_s
        if brownout and self.browned_out_at is None and self.driven_since is not None and \
                self.driven_since + brownout <= t:
            self.browned_out_at = max(self.driven_since + brownout, self.stamp.t)
            self.reset(self.browned_out_at)
        stamp = self.stamp
        if self.loader is None:  # in download mode the program does not run
            stamp.run_until(t)
        self._horizon = max(self._horizon, t)
        self.counters.bytes_lost_busy = stamp.bytes_lost
        self.counters.restarts = stamp.restarts
        if stamp.output:
            self._send(stamp.pop_output(float("inf")))
        while self._events and self._events[0][0] <= t:
            _, event = self._events.popleft()
            if isinstance(event, Pulses):
                self.pulses.append(event)
                if self.plant is not None:
                    self.plant.apply_pulses(event.left, event.right)
            else:
                self.applied.append(event)
                if self.driven_since is None and (event.left, event.right) != (
                        p.PULSE_STOP, p.PULSE_STOP):
                    self.driven_since = event.t
        return self.line.delivered(t)

    def next_output_time(self) -> float | None:
        """When the next byte the robot sends will be complete (s), if one is scheduled."""
        return self.line.next_time()

    def set_link(self, up: bool, t: float | None = None) -> None:
        """The host's link opened (True) or closed at time `t` (s; None: the Stamp's now):
        the eb500's status pin follows it, once the eb500 has connected
        (`Faults.connect_after_s`)."""
        pin = self.firmware.connected_pin
        if pin < 0:
            return
        when = self.stamp.t if t is None else t
        self.stamp.set_input(pin, up, at=max(when, self._linked_at) if up else when)

    def reset(self, t: float) -> None:
        """Reset the Stamp at time `t` (s): a power cycle or the reset button. The program
        starts again with its RAM cleared and the EEPROM as WRITE left it (the stored
        trims); bytes on their way are lost. Reflashing is a new `FakeBot`."""
        self.run_until(t)
        self.stamp.reset(max(t, self.stamp.t))
        self._decoder.reset()
        self._replies = 0
        self._left = None
        self.status = p.OUT_TIMEOUT | p.ST_STOPPED | p.ST_BOOT
        self.counters.resets += 1

    @property
    def stopped(self) -> bool:
        """The last reply said the wheels are stopped (watchdog, or nothing accepted yet)."""
        return bool(self.status & p.ST_STOPPED)

    # ---- the line and what the robot says ------------------------------------------------

    def _send(self, out: list[tuple[float, int]]) -> None:
        """Put the Stamp's bytes on the line. Bytes back to back are one write (a reply):
        one latency draw for all, taken at its last byte; a burst hands them over at once."""
        gap = 1.5 * self._byte_s
        k = 0
        while k < len(out):
            j = k + 1
            while j < len(out) and out[j][0] - out[j - 1][0] <= gap:
                j += 1
            write = out[k:j]
            arrival = self.line.latency(write[-1][0])
            spread = 0.0 if self.faults.burst_s else self._byte_s
            for i, (when, b) in enumerate(write):
                if when < self._linked_at:
                    self.counters.bytes_lost_unlinked += 1
                    continue
                self.line.emit(when, b, arrival=arrival - (len(write) - 1 - i) * spread)
            k = j

    def _pulse(self, t: float, pin: int, units: int) -> None:
        self.pulse_train.append((t, pin, units))
        if pin == SERVO_LEFT_PIN:
            self._left = (t, units)
        elif pin == SERVO_RIGHT_PIN and self._left is not None:
            self._events.append((self._left[0], Pulses(self._left[0], self._left[1], units)))
            self._left = None
            link = self.firmware.connected_pin
            if link >= 0 and not self.stamp.input_level(link):
                self.counters.unlinked_loops += 1

    def _said(self, t: float, b: int) -> None:
        """A byte the program sent (undamaged): decode its replies into the counters."""
        for frame in self._decoder.feed(bytes([b])):
            if isinstance(frame, p.Constants):
                continue  # the K reply follows a V reply in the same loop
            c = self.counters
            c.loops += 1
            self._replies += 1
            heard = self._frames.get(frame.seq) if isinstance(frame, (p.Version, p.Status)) \
                else None
            when = heard[0] if heard else t
            if isinstance(frame, p.Trims):
                c.trim_replies += 1
                continue
            if isinstance(frame, p.Version):
                c.hellos += 1
                self.last_seq = frame.seq
                self.status = p.OUT_HELLO
                self._events.append((t, Applied(when, frame.seq, p.PULSE_STOP, p.PULSE_STOP)))
                continue
            if not isinstance(frame, p.Status):
                continue
            was_stopped = self.stopped
            self.status, self.last_seq = frame.status, frame.seq
            if self._replies == 1:
                continue  # the first reply follows no SERIN: it reports the reset
            outcome = frame.status & 0x0F
            if outcome in _COUNTER:
                name = _COUNTER[outcome]
                setattr(c, name, getattr(c, name) + 1)
            if self.stopped and not was_stopped:
                c.watchdog_stops += 1
            if outcome == p.OUT_APPLIED and heard is not None:
                self._events.append((t, Applied(when, frame.seq, heard[1].left,
                                                heard[1].right)))
