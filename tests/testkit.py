"""What the tests share beyond fixtures: waiting on a condition, and the settings of a short
run on the simulated bench. Importable as `testkit` (pyproject's pytest `pythonpath`)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from typing import TypeVar

import pytest

from gpibot.errors import GpibotError
from gpibot.link.ptyserver import posix_pty

T = TypeVar("T")

SHORT_RUN = ("safety.clutch_s=0.2", "safety.detect_frames=3", "sim.calibration=exact",
             # A configured camera latency: no robot step before go.
             "camera.latency_s=0.03")
"""Run overrides (KEY=VALUE) that shorten the start sequence on the simulated bench: a
0.2 s clutch, the robot found in 3 frames, the renderer's exact floor calibration."""


def as_options(overrides: Iterable[str]) -> tuple[str, ...]:
    """`overrides` (KEY=VALUE) as command-line options: ``--set KEY=VALUE`` each."""
    return tuple(arg for kv in overrides for arg in ("--set", kv))


def poll(what: str, check: Callable[[], T], timeout_s: float = 30.0,
         interval_s: float = 0.02) -> T:
    """Call `check` until it returns something truthy and return that; fail naming `what`
    after `timeout_s`. For real I/O done by other threads or processes, which no event
    announces."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() >= deadline:
            pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(interval_s)


def has_pty() -> bool:
    """Whether this system has POSIX pseudo-terminals, as the pty server checks it
    (`gpibot.link.ptyserver.posix_pty`): not on Windows, nor under the harness that
    imitates it (no ``pty`` module, no ``os.openpty``)."""
    try:
        posix_pty()
    except GpibotError:
        return False
    return True


needs_pty = pytest.mark.skipif(not has_pty(), reason="needs a POSIX pseudo-terminal")
"""Mark a test (or a module, as ``pytestmark``) that serves or opens a pty."""


def require_pty() -> None:
    """Skip the calling test where there is no pseudo-terminal (`has_pty`)."""
    if not has_pty():
        pytest.skip("needs a POSIX pseudo-terminal")


def openpty() -> tuple[int, int]:
    """A POSIX pseudo-terminal: its (controller, device) file descriptors. Skips the test where
    there is none (`require_pty`)."""
    require_pty()
    return os.openpty()
