"""One step of serving a `FakeBot` on a byte stream: shared by the pty and TCP servers.

Portable: the stream is anything `select.select` takes on the platform (a socket
everywhere; a file descriptor such as a pty master on POSIX), read and written through the
given functions (`socket.recv`/`send`, or `os.read`/`os.write` for a descriptor).
"""

from __future__ import annotations

import contextlib
import select
from collections.abc import Callable
from typing import Any

from gpibot.link.fakebot import FakeBot


def exchange(bot: FakeBot, stream: Any, read: Callable[[int], bytes],
             write: Callable[[bytes], object], clock: Callable[[], float]) -> bool:
    """One step of serving `bot` on the non-blocking `stream`.

    Waits (at most 5 ms, less if the robot has a byte due) for input, hands it to the robot
    stamped with the time it was read, and writes what the robot has sent by now. Returns
    False if the far end has closed the stream (end of file), True otherwise. `read` may
    raise `BlockingIOError` (nothing after all); other `OSError`s are the caller's.
    """
    now = clock()
    due = bot.next_output_time()
    timeout = 0.005 if due is None else min(0.005, max(0.0, due - now))
    readable, _, _ = select.select([stream], [], [], timeout)
    now = clock()
    alive = True
    data = b""
    if readable:
        try:
            data = read(4096)
            alive = bool(data)
        except BlockingIOError:  # nothing after all
            pass
    hand_over(bot, data, now, write)
    return alive


def hand_over(bot: FakeBot, data: bytes, now: float,
              write: Callable[[bytes], object] | None, arrived: float | None = None) -> None:
    """Give `bot` the bytes `data` that arrived at `arrived` (s; default `now`), run it to
    `now` (s), and `write` what it has sent by then (None: nobody is connected, and it is
    lost)."""
    if data:
        bot.receive(data, now if arrived is None else arrived)
    out = bytes(b for _, b in bot.run_until(now))
    if out and write is not None:
        # Like a serial line with nobody listening: what does not fit is lost.
        with contextlib.suppress(BlockingIOError, OSError):
            write(out)
