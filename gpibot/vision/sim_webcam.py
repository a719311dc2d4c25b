"""The synthetic camera as a live webcam, with a webcam's faults hidden from its reader.

``sim://?...&frame_delay_s=0.12&camera_buffers=4&low_light_fps=15`` (or, on the simulated
bench, ``sim.frame_delay_s``, ``sim.camera_buffers``, ``sim.low_light_fps``):

- ``frame_delay_s`` (s): each frame reaches the host this long after its exposure;
- ``camera_buffers``: the driver's queue, that many frames, handed out oldest first; a frame
  that arrives to a full queue is lost (as V4L2 does when every buffer is filled);
- ``low_light_fps`` (Hz): the rate auto-exposure has fallen to; the source still reports
  its nominal rate, as a driver does.

The reader is told none of them: like OpenCV's camera, `SimWebcam` stamps a frame when the
read returns and does not number it. What it knows it must measure: the delay from the
frames' content (`gpibot.vision.latency`), the queue from the timing of its reads
(`gpibot.vision.frame_timing`), the rate from the frames' intervals. Only `Frame.t_exposure`
and `Frame.truth` keep the truth, for scoring.

A frame is rendered when its exposure comes due during a read, and one frame is rendered
per read at most, so that a slow render delays only its own frame. After the reader was
held up, the frames that arrived meanwhile are rendered when read, with the robot where a
pose provider that cannot go back (the simulated bench's) puts it then.
"""

from __future__ import annotations

import time
import urllib.parse
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from gpibot.clock import Clock, now
from gpibot.vision.camera import CameraError, Frame, FrameSource, PoseProvider, SimSource

FAULT_KEYS = ("frame_delay_s", "camera_buffers", "low_light_fps")


@dataclass(frozen=True)
class WebcamFaults:
    """What the simulated webcam hides from its reader (see the module docstring):
    `frame_delay_s` (s, 0..1), `camera_buffers` (1..32 frames), `low_light_fps` (Hz, 0:
    the nominal rate)."""

    frame_delay_s: float = 0.0
    camera_buffers: int = 1
    low_light_fps: float = 0.0

    @property
    def live(self) -> bool:
        """Whether any fault is set (the synthetic camera is then a live webcam)."""
        return self != WebcamFaults()

    def check(self, url: str, fps: float) -> None:
        """Raise `CameraError` naming the key of a value out of range."""
        if not 0.0 <= self.frame_delay_s <= 1.0:
            raise CameraError(f"{url}: frame_delay_s: expected 0..1 s, got {self.frame_delay_s}")
        if not 1 <= self.camera_buffers <= 32:
            raise CameraError(f"{url}: camera_buffers: expected 1..32 frames, got "
                              f"{self.camera_buffers}")
        if self.low_light_fps and not 0.0 < self.low_light_fps <= fps:
            raise CameraError(f"{url}: low_light_fps: expected 0 (off) or a rate up to the "
                              f"camera's {fps:g} fps, got {self.low_light_fps}")


def split_faults(url: str) -> tuple[str, WebcamFaults]:
    """The sim:// `url` without its webcam fault keys, and those faults (the last value of a
    key wins, as for every sim:// key)."""
    parsed = urllib.parse.urlsplit(url)
    kept: list[tuple[str, str]] = []
    values: dict[str, Any] = {}
    types = {f.name: f.type for f in fields(WebcamFaults)}
    for key, value in urllib.parse.parse_qsl(parsed.query, keep_blank_values=True):
        if key not in FAULT_KEYS:
            kept.append((key, value))
            continue
        try:
            number = float(value)
            values[key] = int(number) if types[key] == "int" else number
        except ValueError:
            raise CameraError(f"sim://?{key}={value}: {key}: expected a number") from None
        if types[key] == "int" and number != int(number):
            raise CameraError(f"sim://?{key}={value}: {key}: expected a whole number")
    query = urllib.parse.urlencode(kept, safe="[],'.")
    return f"sim://?{query}" if query else "sim://", WebcamFaults(**values)


def open_sim(url: str, *, width: int, height: int, fps: float, clock: Clock | None,
             poses: PoseProvider | None, stall_s: float | None) -> FrameSource:
    """``sim://...``: the synthetic camera, or the live simulated webcam when the URL sets a
    fault (`SimWebcam`, stamped by `clock`, default the session clock)."""
    plain, faults = split_faults(url)
    sim = SimSource.from_url(plain, width=width, height=height, fps=fps, clock=clock,
                             poses=poses, stall_s=stall_s)
    if not faults.live:
        return sim
    return SimWebcam(sim, faults, clock=clock, stall_s=stall_s, url=url)


class SimWebcam(FrameSource):
    """`sim` (a `SimSource`) as a live webcam with `faults` (see the module docstring).

    `clock` stamps the frames (default the session clock); `wait_until(t)` returns at
    session time t (default: sleeps on `clock`; a test injects one that moves its clock)."""

    live = True
    _clock: Clock

    def __init__(self, sim: SimSource, faults: WebcamFaults, *, clock: Clock | None = None,
                 wait_until: Callable[[float], None] | None = None,
                 stall_s: float | None = None, url: str | None = None) -> None:
        super().__init__(url or sim.url, sim.fps, stall_s)
        faults.check(self.url, sim.fps)
        self.sim, self.faults = sim, faults
        self._clock = clock or now
        self._wait = wait_until or self._sleep_until
        self._interval = 1.0 / (faults.low_light_fps or sim.fps)
        self._t_next = self._clock()
        self._inflight: deque[Frame] = deque()
        self._queue: deque[Frame] = deque()
        self._owed: deque[float] = deque()
        self.lost_in_driver = 0
        """Frames that arrived to a full queue (the truth, for tests)."""
        self._closed = False
        self._ages: deque[float] = deque(maxlen=2000)

    @property
    def true_latency_s(self) -> float | None:
        """The median age of the last 2000 frames read (stale ones too) at their stamps (s):
        the truth the loop measures, for scoring."""
        return float(np.median(self._ages)) if self._ages else None

    @property
    def size(self) -> tuple[int, int]:
        return self.sim.size

    def close(self) -> None:
        self._closed = True
        self.sim.close()

    def _sleep_until(self, t: float) -> None:
        time.sleep(max(0.0, t - self._clock()))

    def _next(self) -> Frame | None:
        while not self._closed:
            t = self._clock()
            self._catch_up(t)
            if self._queue:
                return self._stamped(self._queue.popleft())
            if self._owed:
                return self._stamped(self.sim.shoot(self._owed.popleft()))
            if self._t_next <= t:  # exposed now, arrives later: rendered now, held back
                self._inflight.append(self.sim.shoot(self._t_next))
                self._t_next += self._interval
                continue
            due = self._t_next
            if self._inflight:
                due = min(due, self._inflight[0].t + self.faults.frame_delay_s)
            self._wait(due)
        return None

    def _stamped(self, f: Frame) -> Frame:
        t = self._clock()
        self._ages.append(t - f.t)
        return replace(f, t=t, index=0, t_exposure=f.t)

    def _catch_up(self, t: float) -> None:
        """Put in the queue every frame that has arrived by session time `t` (s), losing
        those that find it full: the rendered ones in flight, then those exposed and
        arrived while nobody read (`_owed`: rendered when read, the robot where it is
        then)."""
        delay, depth = self.faults.frame_delay_s, self.faults.camera_buffers
        while self._inflight and self._inflight[0].t + delay <= t:
            frame = self._inflight.popleft()
            if len(self._queue) + len(self._owed) < depth:
                self._queue.append(frame)
            else:
                self.lost_in_driver += 1
        while not self._inflight and self._t_next + delay <= t:
            if len(self._queue) + len(self._owed) < depth:
                self._owed.append(self._t_next)
            else:
                self.lost_in_driver += 1
            self._t_next += self._interval
