"""The latest-frame slot and the quantised controller time."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import cv2
import numpy as np

from gpibot.loop.capture import Capture, FrameSlot
from gpibot.loop.step import quantise
from gpibot.vision.camera import Frame, open_source


def _frame(k: int) -> Frame:
    return Frame(np.zeros((2, 2, 3), np.uint8), k / 30, k)


def test_slot_keeps_only_the_newest_frame_and_counts_the_rest() -> None:
    slot = FrameSlot()
    for k in range(3):
        slot.put(_frame(k), k / 30 + 0.001)
    d = slot.take(0.0)
    assert d is not None and d.frame.index == 2 and d.skipped == 2
    assert slot.take(0.0) is None
    slot.put(_frame(3), 0.2)
    d = slot.take(0.0)
    assert d is not None and d.skipped == 0 and slot.skipped_total == 2


def test_slot_close_carries_the_error() -> None:
    slot = FrameSlot()
    slot.close(RuntimeError("camera unplugged"))
    assert slot.take(0.0) is None and slot.closed and "unplugged" in str(slot.error)


def test_quantised_differences_are_exact() -> None:
    q = 2.0 ** -10
    rng = np.random.default_rng(1)
    t = np.cumsum(1 / 30 + rng.normal(0, 0.002, 200))
    tq = [quantise(float(x), q) for x in t]
    steps = {b - a for a, b in itertools.pairwise(tq)}
    # Every step is an exact multiple of q, so equal intervals are equal floats.
    assert all((s / q).is_integer() for s in steps)
    assert len(steps) < 20
    assert max(abs(a - b) for a, b in zip(t, tq, strict=True)) <= q / 2
    assert quantise(0.123, 0.0) == 0.123


def test_capture_never_waits_for_the_loop(tmp_path: Path) -> None:
    for k in range(12):
        cv2.imwrite(str(tmp_path / f"f{k:02d}.png"), np.full((8, 8, 3), k, np.uint8))
    slot = FrameSlot()
    source = open_source(str(tmp_path), fps=1000.0)
    capture = Capture(source, slot, time.monotonic, paced=False)
    capture.start()
    # Nobody takes a frame until the source is exhausted: the capture thread runs on.
    assert capture.join(timeout_s=10.0)
    d = slot.take(0.0)
    assert slot.closed and slot.error is None
    assert d is not None and d.frame.index == 11 and d.skipped == 11
