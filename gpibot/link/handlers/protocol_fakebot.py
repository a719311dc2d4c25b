"""``fakebot://[NAME][?option=value&...]``: the fake robot as a pyserial port, in real time.

The port runs a `gpibot.link.fakebot.FakeBot` against the session clock (`gpibot.clock.now`),
lazily: every read, write or ``in_waiting`` first advances the robot to now. Bytes the
robot sends are handed over when their last bit would have left the Stamp at 9600 baud.

Without a NAME every open gets a new robot. With a NAME the robot outlives the port:
reopening ``fakebot://bench`` after a (simulated) disconnect finds the same robot, whose
watchdog has meanwhile stopped it. `attach` registers a robot built elsewhere (for example
one driving a simulated plant) under a name.

Options (all optional): ``firmware`` (the PBASIC file the robot runs; default the shipped
``firmware/gpibot.bs2``), ``con.NAME`` (replace the program's constant NAME, e.g.
``con.TrimL=3``), ``echo`` (0/1: behave like the programming port), ``seed``, ``corrupt``,
``drop`` (probabilities per byte), ``delay_ms``, ``jitter_ms`` (std of the delay),
``burst_ms`` (bytes delivered in bursts on that grid), ``connect_after`` (s: pairing),
``disconnect_every`` and ``disconnect_for`` (s), ``brownout_at`` (s after the robot first
drives: the Stamp resets once). The eb500's connection-status pin is high
while a port is open.

The programming port: ``port=programming`` opens the robot's programming port (the other
options are the robot's; ``port`` is the port's own, so ``fakebot://bench?port=programming``
and ``fakebot://bench`` reach one robot). Its DTR resets the Stamp and its break, held through
the reset, puts it in download mode (`gpibot.link.stamp_loader`), which `gpibot firmware
flash` uses. Robot options for it: ``module`` (what answers: BS2, BS2e, BS2sx, BS2p, BS2pe,
BS1, none), ``write_ms`` (EEPROM write per packet), ``refuse_packet`` and ``lose_at_packet``
(N, from 1: refuse that packet, or go dead when it starts).
"""

from __future__ import annotations

import threading
import time
import urllib.parse
from collections.abc import Callable
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from gpibot.clock import now
from gpibot.config import build
from gpibot.errors import GpibotError
from gpibot.link.fakebot import FakeBot, Faults, Firmware
from gpibot.link.stamp_loader import Loader

_FIRMWARE_KEYS = {"echo"}
_LOADER_KEYS = {"write_ms", "refuse_packet", "lose_at_packet"}
_TEXT_KEYS = {"firmware", "module", "port"}
_FAULT_KEYS = {"seed", "corrupt", "drop", "delay_ms", "jitter_ms", "burst_ms", "connect_after",
               "disconnect_every", "disconnect_for", "brownout_at"}


class LinkSchedule:
    """The disconnect schedule of `bot`'s link (`Faults.disconnect_every_s`), in the times
    of `clock` (s), shared by every connection made to the robot."""

    def __init__(self, bot: FakeBot, clock: Callable[[], float]) -> None:
        self.bot = bot
        self.clock = clock
        # The disconnect schedule runs from the first time a port opens the robot, so that
        # "drop every N s" counts from the connection (a robot attached early, while the
        # bench calibrates its camera, does not lose its link before the first use).
        self.epoch: float | None = None

    def _origin(self) -> float | None:
        """When the disconnect schedule starts (s), or None while it has not."""
        return self.bot.faults.disconnects_from(self.epoch, self.bot.driven_since)

    def link_up(self, t: float) -> bool:
        """Whether the link is up at `t` (s)."""
        return self.bot.faults.link_up(t, self._origin())

    def link_epoch(self, t: float) -> int:
        """How many drops the link has had by `t` (s): a connection made in an earlier
        epoch is gone."""
        return self.bot.faults.link_epoch(t, self._origin())


class _Robot(LinkSchedule):
    """A robot and its link schedule, shared by every port opened on its name."""

    def __init__(self, bot: FakeBot, options: dict[str, Any], clock: Callable[[], float]):
        super().__init__(bot, clock)
        self.options = options
        self.lock = threading.Lock()


_robots: dict[str, _Robot] = {}
_robots_lock = threading.Lock()


def attach(name: str, bot: FakeBot, *, clock: Callable[[], float] = now) -> None:
    """Serve `bot` as ``fakebot://name``; its times must come from `clock`."""
    with _robots_lock:
        _robots[name] = _Robot(bot, {}, clock)


def detach(name: str) -> None:
    """Forget the robot registered as ``fakebot://name``."""
    with _robots_lock:
        _robots.pop(name, None)


def _parse(url: str) -> tuple[str, dict[str, Any]]:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "fakebot":
        raise SerialException(f"expected fakebot://[NAME][?options], got {url!r}")
    name = parts.netloc + parts.path.strip("/")
    options: dict[str, Any] = {}
    for key, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items():
        if key in _TEXT_KEYS or key.startswith("con."):
            options[key] = values[-1]
            continue
        numeric = _FIRMWARE_KEYS | _FAULT_KEYS | _LOADER_KEYS
        if key not in numeric:
            raise SerialException(f"{url}: unknown option {key!r}; known: con.NAME, "
                                  f"{', '.join(sorted(numeric | _TEXT_KEYS))}")
        try:
            value = float(values[-1])
        except ValueError:
            raise SerialException(f"{url}: option {key}: expected a number, "
                                  f"got {values[-1]!r}") from None
        options[key] = int(value) if value.is_integer() else value
    return name, options


def _make_robot(url: str, options: dict[str, Any]) -> _Robot:
    fw: dict[str, Any] = {"echo": bool(options["echo"])} if "echo" in options else {}
    if "firmware" in options:
        fw["source"] = options["firmware"]
    fw["overrides"] = [f"{k[4:]}={v}" for k, v in options.items() if k.startswith("con.")]
    faults = {k: options[k] for k in _FAULT_KEYS if k in options}
    renames = {"delay_ms": "delay_s", "jitter_ms": "jitter_s", "burst_ms": "burst_s",
               "connect_after": "connect_after_s", "disconnect_every": "disconnect_every_s",
               "disconnect_for": "disconnect_for_s", "brownout_at": "brownout_at_s"}
    faults = {renames.get(k, k): v for k, v in faults.items()}
    for key in ("delay_s", "jitter_s", "burst_s"):
        if key in faults:
            faults[key] = faults[key] / 1000
    loader = {k: options[k] for k in _LOADER_KEYS | {"module"} if k in options}
    if "write_ms" in loader:
        loader["write_s"] = loader.pop("write_ms") / 1000
    clock = now
    try:
        firmware = build(Firmware, fw, url)
        fault_cfg = build(Faults, faults, url)
        bot = FakeBot(firmware=firmware, faults=fault_cfg, start=clock(),
                      loader=build(Loader, loader, url))
    except GpibotError as exc:  # a bad option, or a firmware file that does not load
        message = str(exc)
        for key, name in renames.items():  # name the URL's option, not the config field
            message = message.replace(f" {name}: ", f" {key} (as {name}): ")
        raise SerialException(message) from None
    return _Robot(bot, options, clock)


class Serial(SerialBase):
    """A pyserial port whose far end is a fake robot (see the module docstring)."""

    is_open: bool

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._robot: _Robot | None = None
        self._programming = False
        self._inbox = bytearray()
        self._epoch = 0
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("port is already open")
        if self._port is None:
            raise SerialException("port must be configured before it can be used")
        name, options = _parse(self._port)
        port_kind = options.pop("port", "link")
        if port_kind not in ("link", "programming"):
            raise SerialException(f"{self._port}: option port: expected link or programming, "
                                  f"got {port_kind!r}")
        self._programming = port_kind == "programming"
        with _robots_lock:
            robot = _robots.get(name) if name else None
            if robot is None:
                robot = _make_robot(self._port, options)
                if name:
                    _robots[name] = robot
            elif options and options != robot.options:
                raise SerialException(f"{self._port}: fakebot://{name} is already running with "
                                      "other options; open it without options")
        now = robot.clock()
        if robot.epoch is None:
            robot.epoch = now
        if not robot.link_up(now):
            raise SerialException(f"{self._port}: could not connect (simulated link is down)")
        self._robot = robot
        self._epoch = robot.link_epoch(now)
        self._inbox.clear()
        with robot.lock:
            robot.bot.set_link(True, now)
            if self._programming:
                robot.bot.set_programming_lines(now, dtr=self._dtr_state,
                                                brk=self._break_state)
        self.is_open = True

    def close(self) -> None:
        robot = self._robot
        if robot is not None:
            with robot.lock:
                robot.bot.set_link(False, robot.clock())
        self.is_open = False
        self._robot = None
        super().close()

    def _reconfigure_port(self) -> None:
        """Nothing to configure: the fake robot always runs at 9600 baud, 8N1."""

    def _pump(self) -> _Robot:
        robot = self._robot
        if not self.is_open or robot is None:
            raise PortNotOpenError()
        now = robot.clock()
        if not robot.link_up(now) or robot.link_epoch(now) != self._epoch:
            with robot.lock:
                robot.bot.set_link(False, now)  # the eb500 reports the drop
            raise SerialException(f"{self._port}: connection lost (simulated disconnect)")
        with robot.lock:
            for _, b in robot.bot.run_until(now):
                self._inbox.append(b)
        return robot

    @property
    def in_waiting(self) -> int:
        self._pump()
        return len(self._inbox)

    def read(self, size: int = 1) -> bytes:
        robot = self._pump()
        deadline = None if self._timeout is None else robot.clock() + self._timeout
        while len(self._inbox) < size:
            now = robot.clock()
            if deadline is not None and now >= deadline:
                break
            with robot.lock:
                due = robot.bot.next_output_time()
            wake = min(x for x in (due, deadline, now + 0.01) if x is not None)
            time.sleep(max(0.0, wake - now))
            robot = self._pump()
        out = bytes(self._inbox[:size])
        del self._inbox[:size]
        return out

    def write(self, data: bytes) -> int:
        robot = self._pump()
        with robot.lock:
            robot.bot.receive(bytes(data), robot.clock())
        return len(data)

    def reset_input_buffer(self) -> None:
        self._pump()
        self._inbox.clear()

    def reset_output_buffer(self) -> None:
        """Bytes are on the (simulated) wire as soon as they are written."""

    @property
    def out_waiting(self) -> int:
        return 0

    def _update_dtr_state(self) -> None:
        """On the programming port DTR is the Stamp's reset; elsewhere it is not wired."""
        if self._programming:
            robot = self._pump()
            with robot.lock:
                robot.bot.set_programming_lines(robot.clock(), dtr=self._dtr_state)

    def _update_rts_state(self) -> None:
        """No flow control."""

    def _update_break_state(self) -> None:
        """On the programming port a break, held through a reset, enters download mode."""
        if self._programming:
            robot = self._pump()
            with robot.lock:
                robot.bot.set_programming_lines(robot.clock(), brk=self._break_state)

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
