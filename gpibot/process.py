"""What a command holds while it runs: BLAS on one thread, signals that ask it to stop
instead of killing it, and prompt thread switches for the real-time loop.

Stop requests from outside the process become one event the loop watches: Ctrl-C (SIGINT)
and SIGTERM on every system; on Windows also Ctrl-Break (SIGBREAK) and the console being
closed, logged off or shut down. Windows reports those last three to a console control
handler (``SetConsoleCtrlHandler``), which Python's `signal` module does not install, and
ends the process as soon as the handler returns (or after about 5 s): so the handler sets
the event and then waits, up to `CLOSE_GRACE_S`, for the block to finish stopping the robot
and closing the log. Without it the process would die with the wheels still turning,
stopped only by the firmware's watchdog.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

from gpibot.stop import StopFlag

_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                 "BLIS_NUM_THREADS")


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS and OpenMP on one thread while a command (or a tool) runs, and in the child
    processes it starts meanwhile (they inherit the environment).

    Every command steps matrices of 8x8 at most, thousands of times: worker threads only
    compete for the cores and make each step several times slower (tools/blas_threads.py
    measures it; docs/bench.md). A library loaded later reads the environment as it loads;
    one already loaded (in a test, say) is limited through threadpoolctl."""
    saved = {name: os.environ.get(name) for name in _BLAS_THREADS}
    os.environ.update(dict.fromkeys(_BLAS_THREADS, "1"))
    with contextlib.ExitStack() as stack:
        if "numpy" in sys.modules or "scipy" in sys.modules:
            from threadpoolctl import threadpool_limits

            stack.enter_context(threadpool_limits(limits=1))
        try:
            yield
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value


CTRL_CLOSE_EVENT, CTRL_LOGOFF_EVENT, CTRL_SHUTDOWN_EVENT = 2, 5, 6
CLOSE_EVENTS = frozenset({CTRL_CLOSE_EVENT, CTRL_LOGOFF_EVENT, CTRL_SHUTDOWN_EVENT})
CLOSE_GRACE_S = 4.5
"""How long (s) the console handler holds the process open after a close: Windows ends it
after 5 s whatever the handler does."""

_KEPT: list[Any] = []
"""Every console handler installed: ctypes frees a callback with its object, and Windows may
still be running a removed handler on its own thread (a close while the loop ends)."""


def stop_signals() -> tuple[signal.Signals, ...]:
    """The signals that ask gpibot to stop on this system."""
    windows = ("SIGBREAK",) if sys.platform == "win32" else ()
    return tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", *windows))


def _kernel32() -> Any:
    """Windows' kernel32 (a seam for the tests)."""
    import ctypes

    return ctypes.WinDLL("kernel32")  # type: ignore[attr-defined,unused-ignore]


def _handler_type() -> Callable[[Callable[[int], int]], Any]:
    """The C type of a console control handler, BOOL WINAPI (DWORD) (a seam for the tests)."""
    import ctypes

    return ctypes.WINFUNCTYPE(  # type: ignore[attr-defined,unused-ignore]
        ctypes.c_int, ctypes.c_uint)


@contextlib.contextmanager
def _console_close_handler(stop: threading.Event, done: threading.Event) -> Iterator[None]:
    """On Windows, a console close, log-off or shut-down sets `stop`, then holds the process
    until `done` (or `CLOSE_GRACE_S`); elsewhere nothing."""
    if sys.platform != "win32":
        yield
        return

    def on_event(event: int) -> int:
        if event not in CLOSE_EVENTS:
            return 0  # Ctrl-C and Ctrl-Break: Python's own handler raises the signal
        stop.set()
        done.wait(CLOSE_GRACE_S)
        return 1

    kernel32 = _kernel32()
    handler = _handler_type()(on_event)
    _KEPT.append(handler)
    kernel32.SetConsoleCtrlHandler(handler, 1)
    try:
        yield
    finally:
        kernel32.SetConsoleCtrlHandler(handler, 0)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    """The stop requests of this system (`stop_signals`, and on Windows the console's close)
    set the returned flag instead of killing the process, so the loop can stop the robot
    and close the log; the previous handlers come back afterwards."""
    stop, done = StopFlag(), threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in stop_signals()}
    try:
        with _console_close_handler(stop, done):
            try:
                yield stop
            finally:
                done.set()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def prompt_thread_switches(interval_s: float = 0.0005) -> Iterator[None]:
    """Let a waiting thread take the interpreter within `interval_s` instead of the default
    5 ms: the control thread wakes for a new frame while the capture thread renders."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(interval_s)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


def wait_for_stop(stop: threading.Event) -> None:
    """Block until `stop` is set (Ctrl-C, SIGTERM or the page), waking to let signals in."""
    while not stop.wait(0.2):
        pass
