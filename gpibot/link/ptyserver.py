"""Serve a `FakeBot` on a pseudo-terminal, in real time (``gpibot fake-robot --pty``).

The host opens the pty's slave side as if it were ``/dev/ttyUSB0``: the whole stack, down to
termios and the kernel's tty layer, is the one a real robot would be reached through. The
server owns the master side: bytes read from it go to the robot at the time they were read;
bytes the robot sends are written when their last bit would have left the Stamp.

A simulated disconnect closes the pty and opens a new one after a while; with a `link`
path (a symlink, like a stable ``/dev/rfcomm0``) the host can reopen the same name. The
server replaces nothing at that path but a symlink into the pty folder (``/dev/pts/``, left by
an earlier server), and on close removes the link only if it is still the one it made.

Pseudo-terminals are POSIX: the module imports everywhere, and opening a server where there
are none (Windows) raises a `GpibotError` that says what to use instead (`posix_pty`).
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import threading
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from gpibot.clock import now
from gpibot.errors import GpibotError
from gpibot.link.exchange import exchange
from gpibot.link.fakebot import FakeBot

NO_PTY = ("a fake robot on a pseudo-terminal needs a POSIX system (Linux, macOS); on Windows "
          "serve it over TCP (gpibot fake-robot --tcp 0) and give the host its socket:// URL")


def posix_pty() -> tuple[ModuleType, ModuleType]:
    """The standard library's `pty` and `tty` modules; raises `GpibotError` (`NO_PTY`) where
    the system has no pseudo-terminals (Windows: no such modules, no ``os.openpty``)."""
    try:
        import pty
        import tty
    except ImportError:
        raise GpibotError(NO_PTY) from None
    if not hasattr(os, "openpty"):
        raise GpibotError(NO_PTY)
    return pty, tty


def _read_master(fd: int) -> Callable[[int], bytes]:
    def read(n: int) -> bytes:
        try:
            return os.read(fd, n)
        except OSError as exc:
            # EIO on a pty master: nobody has the slave open right now; nothing was sent.
            if exc.errno in (errno.EIO, errno.EAGAIN):
                raise BlockingIOError from None
            raise
    return read


class PtyServer:
    """A fake robot on a pty. `path` is what the host opens (the symlink, if `link`)."""

    def __init__(self, bot: FakeBot, *, link: str | Path | None = None,
                 clock: Callable[[], float] = now) -> None:
        self.bot = bot
        self.clock = clock
        self.link = Path(link) if link else None
        self.stop_event = threading.Event()
        self.disconnects = 0
        self.outages: list[list[float]] = []  # [down, up] times (s) of the simulated drops
        self.error: str | None = None  # why serve() stopped early, if it did
        self._master = -1
        self._slave = -1
        self._made: str | None = None  # the target of the symlink this server made
        self._open()

    @property
    def path(self) -> str:
        return str(self.link) if self.link else os.ttyname(self._slave)

    def _open(self) -> None:
        pty, tty = posix_pty()
        self._master, self._slave = pty.openpty()
        # Raw mode on both ends: no echo, no line editing, no CR/LF translation, no 0xFF
        # escaping, whatever the host does or does not configure.
        tty.setraw(self._master)
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        if self.link is not None:
            try:
                self._make_link(os.ttyname(self._slave))
            except BaseException:
                self._close()
                raise

    def _replaceable(self, target: str) -> bool:
        """Whether what is at `link` is a symlink a pty server made (ours or a stale one)."""
        link = self.link
        assert link is not None
        if not os.path.lexists(link):
            return True
        if not link.is_symlink():
            return False
        current = os.readlink(link)
        return current == self._made or os.path.dirname(current) == os.path.dirname(target)

    def _make_link(self, target: str) -> None:
        link = self.link
        assert link is not None
        if not self._replaceable(target):
            raise GpibotError(f"fake-robot --link {link}: something is already there (not a "
                              f"symlink to a pty); refusing to replace it")
        # A fresh name (symlink() never overwrites), renamed over the link atomically.
        tmp = link.with_name(f".{link.name}.{os.getpid()}.{id(self):x}.tmp")
        try:
            tmp.symlink_to(target)
            tmp.replace(link)
        except OSError as exc:
            with contextlib.suppress(OSError):
                if tmp.is_symlink():
                    tmp.unlink()
            raise GpibotError(f"fake-robot --link {link}: cannot make the symlink: "
                              f"{exc.strerror or exc}") from None
        self._made = target

    def _close(self) -> None:
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._master = self._slave = -1

    def close(self) -> None:
        """Close the pty and remove the symlink, if it is still the one this server made."""
        self._close()
        if self.link is not None and self._made is not None:
            with contextlib.suppress(OSError):
                if self.link.is_symlink() and os.readlink(self.link) == self._made:
                    self.link.unlink()
            self._made = None

    def serve(self) -> None:
        """Run until `stop_event` is set, honouring the robot's disconnect faults."""
        f = self.bot.faults
        next_drop = self.clock() + f.disconnect_every_s if f.disconnect_every_s else None
        if f.disconnect_from == "drive":
            next_drop = None  # set once the robot is driven
        while not self.stop_event.is_set():
            now = self.clock()
            if f.disconnect_every_s and next_drop is None and not self.disconnects \
                    and self.bot.driven_since is not None:
                next_drop = self.bot.driven_since + f.disconnect_every_s
            if next_drop is not None and now >= next_drop:
                self._close()
                self.bot.set_link(False, self.clock())
                self.disconnects += 1
                self.outages.append([now, math.inf])
                if self.stop_event.wait(f.disconnect_for_s):
                    break
                try:
                    self._open()
                except GpibotError as exc:  # someone put something else at the link path
                    self.error = str(exc)
                    break
                self.bot.set_link(True, self.clock())
                self.outages[-1][1] = self.clock()
                next_drop = self.clock() + f.disconnect_every_s
                continue
            try:
                exchange(self.bot, self._master, _read_master(self._master),
                         lambda data: os.write(self._master, data), self.clock)
            except GpibotError as exc:  # the program failed at run time (a FirmwareError)
                self.error = str(exc)
                break
