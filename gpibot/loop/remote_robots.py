"""The simulated robots in a child process, each reached through a loopback TCP socket.

On the real-time simulated bench each robot's fake robot runs the PBASIC firmware through
the interpreter (`gpibot.link.fakebot.FakeBot`), statement by statement. In the loop's own
process that work holds the interpreter lock in short bursts from the link threads, and
with several robots the control thread waits for it (docs/group.md gives the figures).
`RemoteRobots` holds every robot (`SimRobot`: the fake robot and the true Boe-Bot it drives)
in one child process instead:

    Link --bytes--> socket://127.0.0.1:PORT --> child: FakeBot (the firmware) --> BoeBot
    SimSource <--every robot's pose at the frame's time, one round trip-- child

Each robot listens on its own loopback socket, made in this process (so the ports are
known at once, and the child starts while the renderer does) and handed to the child. The
host's link opens it with pyserial's ``socket://`` handler and speaks the firmware's byte
protocol, as over a serial cable. One client at a time; the eb500's status pin is high
while one is in. `sim.faults`' disconnect schedule is kept as on a ``fakebot://`` port: the
child drops the connection when the link goes down and refuses one while it is down.

The child serves everything from one thread: it waits (at most 5 ms, less when a robot has
a byte due) on the sockets, hands each robot the bytes read, stamped with the time they
arrived (the kernel's receive timestamp on Linux and macOS, else the time they were read),
runs it to now and writes what it sent. The poses are asked over a control
socket (a socket pair) as a time (s) and answered as 3 doubles per robot. When this
process ends, however it ends, the control socket closes and the child exits: the robots
stop as a real robot's watchdog stops it when its host dies.

Portable: the spawn start method (no fork), sockets only (`select.select` takes sockets on
every platform), and both processes read the session clock (`gpibot.clock.now`, a
system-wide monotonic clock).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import select
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Sequence

from gpibot.clock import now
from gpibot.link.exchange import hand_over
from gpibot.link.fakebot import FakeBot
from gpibot.link.handlers.protocol_fakebot import LinkSchedule
from gpibot.loop.priority import realtime
from gpibot.loop.sim_robots import Pose, RobotSpec, SimRobot

_TIME = struct.Struct("<d")
_READY = b"R"
POLL_S = 0.005
"""The child's longest wait for bytes (s): bounds how late a robot's reply can leave."""


class _Port:
    """One robot's socket in the child: the listener, the client connected to it (if any),
    and the disconnect schedule of `sim.faults`."""

    def __init__(self, bot: FakeBot, listener: socket.socket) -> None:
        self.bot = bot
        self.listener = listener
        listener.setblocking(False)
        self.schedule = LinkSchedule(bot, now)
        self.client: socket.socket | None = None
        self._epoch = 0

    def sockets(self) -> list[socket.socket]:
        return [self.listener] + ([self.client] if self.client is not None else [])

    def _drop(self, t: float) -> None:
        assert self.client is not None
        self.client.close()
        self.client = None
        self.bot.set_link(False, t)

    def _accept(self, t: float) -> None:
        try:
            conn, _ = self.listener.accept()
        except OSError:  # nothing after all, or the connection was aborted meanwhile
            return
        if self.client is not None:  # the host reconnected before its close was read
            self._drop(t)
        if self.schedule.epoch is None:
            self.schedule.epoch = t
        if not self.schedule.link_up(t):
            conn.close()  # the simulated link is down: the host's open fails on reading
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        _stamp_arrivals(conn)
        self.client = conn
        self._epoch = self.schedule.link_epoch(t)
        self.bot.set_link(True, t)

    def serve(self, readable: Sequence[socket.socket], t: float) -> None:
        """Accept, read, run the robot to `t` (s) and write what it sent."""
        if self.listener in readable:
            self._accept(t)
        client = self.client
        if client is not None and (not self.schedule.link_up(t)
                                   or self.schedule.link_epoch(t) != self._epoch):
            self._drop(t)  # the eb500 reports the drop
            client = None
        data, arrived = b"", t
        if client is not None and client in readable:
            try:
                data, arrived = _recv_stamped(client, t)
                gone = not data
            except BlockingIOError:  # nothing after all
                gone = False
            except OSError:  # reset by the host
                gone = True
            if gone:
                self._drop(t)
                client = None
        hand_over(self.bot, data, t, client.send if client is not None else None, arrived)


# The kernel's receive timestamp (struct timeval, wall clock), where the platform has one:
# (SOL_SOCKET option and control message type) on Linux and macOS.
_RX_STAMP = {"linux": (29, 29), "darwin": (0x400, 0x02)}.get(sys.platform)
MAX_HELD_S = 2.0
"""The longest a received byte is taken to have waited unread (s); a kernel stamp further
back, or ahead of the read, comes from a step of the wall clock and is not used."""


def _stamp_arrivals(conn: socket.socket) -> None:
    """Have the kernel stamp what `conn` receives, where it can (`_recv_stamped`)."""
    if _RX_STAMP is not None:
        with contextlib.suppress(OSError):
            conn.setsockopt(socket.SOL_SOCKET, _RX_STAMP[0], 1)


def _recv_stamped(conn: socket.socket, t: float) -> tuple[bytes, float]:
    """What `conn` has received, and when it arrived on the session clock (s): the kernel's
    receive timestamp where there is one, else `t` (now). On loopback a byte arrives as the
    host writes it, so a robot whose process was not scheduled for a while still sees the
    host's bytes at the times they were sent, as a robot on a cable would; stamped when
    read, they would miss the firmware's short SERIN window after each reply."""
    if _RX_STAMP is None:
        return conn.recv(4096), t
    data, ancillary, _, _ = conn.recvmsg(4096, socket.CMSG_SPACE(16))
    for level, kind, raw in ancillary:
        if level == socket.SOL_SOCKET and kind == _RX_STAMP[1] and len(raw) >= 12:
            sec, usec = struct.unpack_from("<qi", raw)  # tv_sec, low half of tv_usec
            arrived = sec + usec * 1e-6 - (time.time() - now())
            # The stamp is on the wall clock: were it stepped meanwhile, the read time
            # is the better guess.
            if t - MAX_HELD_S <= arrived <= t:
                return data, arrived
    return data, t


def _serve(control: socket.socket, listeners: list[socket.socket], specs: list[RobotSpec],
           priority: int, t0: float) -> None:
    """The child: build the robots, then serve their sockets and the pose requests until
    the control socket closes."""
    # Ctrl-C reaches the whole process group: the host stops the robots, then closes this.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    robots = [SimRobot(spec, now, t0) for spec in specs]
    ports = [_Port(robot.bot, listener) for robot, listener in zip(robots, listeners,
                                                                    strict=True)]
    # The robots stand in for hardware, which the host's load does not slow: they run at
    # the loop's own priority (`realtime_priority`), as the link threads they replace did.
    with realtime(priority), contextlib.suppress(OSError):
        _serve_robots(control, robots, ports)


def _serve_robots(control: socket.socket, robots: list[SimRobot], ports: list[_Port]) -> None:
    control.sendall(_READY)
    pending = b""
    while True:
        t = now()
        due = [d for p in ports if (d := p.bot.next_output_time()) is not None]
        timeout = min([POLL_S, *(max(0.0, d - t) for d in due)])
        waiting = [control, *(s for p in ports for s in p.sockets())]
        readable, _, _ = select.select(waiting, [], [], timeout)
        t = now()
        for port in ports:
            port.serve(readable, t)
        if control in readable:
            data = control.recv(4096)
            if not data:  # the host is gone, or closed the bench
                return
            pending += data
            while len(pending) >= _TIME.size:
                (t_pose,) = _TIME.unpack_from(pending)
                pending = pending[_TIME.size:]
                poses = [v for robot in robots for v in robot.pose(t_pose)]
                control.sendall(struct.pack(f"<{len(poses)}d", *poses))


class RemoteRobots:
    """The simulated robots `specs` in a child process (module docstring), at scheduling
    `priority` (`realtime_priority`: SCHED_FIFO where permitted, 0: normal). Their clocks
    start at `t0` (s, session clock). The child starts at once; `urls` are known at once,
    `wait_ready` waits for the robots to be served. Call `close` when done."""

    def __init__(self, specs: Sequence[RobotSpec], priority: int, t0: float,
                 timeout_s: float = 60.0) -> None:
        self.n = len(specs)
        self._timeout_s = timeout_s
        self._lock = threading.Lock()
        listeners = [socket.create_server(("127.0.0.1", 0)) for _ in specs]
        self.urls = tuple(f"socket://127.0.0.1:{s.getsockname()[1]}" for s in listeners)
        """Every robot's port, robot 1 first."""
        self._control, child = socket.socketpair()
        context = mp.get_context("spawn")  # no fork of a process that has threads
        self._process = context.Process(target=_serve, name="gpibot-robots", daemon=True,
                                        args=(child, listeners, list(specs), priority, t0))
        try:
            self._process.start()
        finally:  # the child has its own copies now
            child.close()
            for s in listeners:
                s.close()
        self._control.settimeout(timeout_s)
        self._ready = False

    def _recv_exactly(self, size: int, what: str) -> bytes:
        data = b""
        while len(data) < size:
            try:
                chunk = self._control.recv(size - len(data))
            except TimeoutError:
                chunk = None
            if not chunk:
                raise RuntimeError(f"the robots' process gave no {what} within "
                                   f"{self._timeout_s:g} s" if chunk is None else
                                   f"the robots' process ended (exit code "
                                   f"{self._process.exitcode}) before its {what}")
            data += chunk
        return data

    def wait_ready(self) -> None:
        """Return once the child serves the robots (at once after the first time)."""
        with self._lock:
            if not self._ready:
                self._recv_exactly(len(_READY), "start")
                self._ready = True

    def poses(self, t: float) -> list[Pose]:
        """Every robot's true pose (m, m, rad) at session time `t` (s), robot 1 first."""
        self.wait_ready()
        with self._lock:
            self._control.sendall(_TIME.pack(t))
            values = struct.unpack(f"<{3 * self.n}d",
                                   self._recv_exactly(3 * self.n * 8, "poses"))
        return [(values[3 * k], values[3 * k + 1], values[3 * k + 2]) for k in range(self.n)]

    @property
    def alive(self) -> bool:
        """Whether the child process is running."""
        return self._process.is_alive()

    @property
    def pid(self) -> int | None:
        """The child's process id."""
        return self._process.pid

    def close(self) -> None:
        """Stop the child (closing the control socket ends it; bounded wait)."""
        with contextlib.suppress(OSError):
            self._control.close()
        self._process.join(timeout=2.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout=2.0)
