"""`gpibot camera latency`: a patch flips on a page at host times; the camera films it.

The host decides when each flip is due (`FlashSession.start`, on the session clock). The
page (static/flash.html, flash.js) keeps its own clock's offset to the host's from round
trips to ``GET /api/flash/clock`` (the one of least round trip among the recent ones, so
its error is under half of that round trip), turns the patch in the animation frame whose
display is nearest the due time, and reports when that frame was displayed (the time of
the next animation frame, converted to the host's clock) to ``POST /api/flash/painted``.
The host uses the reported paint times, not the scheduled ones. `measure` reads the
camera all along and gives the frames and the paints to `gpibot.vision.flash_latency`;
`serve` runs it with the page served.

==========================  ==========================================================
``GET /flash.html``         the page (and ``/flash.js``, ``/flash.css``)
``GET /api/flash/clock``    ``{"t": host time (s)}``
``POST /api/flash/start``   a new schedule: ``{"due": [s, ...], "white": [bool, ...]}``
``POST /api/flash/painted`` ``{"flip": i, "t": host time (s), "rtt": s}``: flip i shown
==========================  ==========================================================
"""

from __future__ import annotations

import json
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpibot.clock import Clock, now
from gpibot.errors import GpibotError
from gpibot.view.hub import ViewHub
from gpibot.view.server import ViewServer, parse_address
from gpibot.vision.camera import FrameSource
from gpibot.vision.flash_latency import (
    MAX_LATENCY_S,
    FlashError,
    FlashResult,
    changing_region,
    flash_latency,
    patch_levels,
    shrink,
)

LEAD_S = 1.5
"""The first flip is due this long after Start, for the page's clock to settle (s)."""
JITTER = 0.25
"""Each interval between flips is the one asked for, times 1 +- up to this: flips at
random phases of the camera's frames, so that the frames' quantisation averages out."""
MIN_INTERVAL_S = 0.25
"""The shortest mean interval between flips (s): even jittered, each state then lasts
more than a frame at 7.5 fps."""
MAX_SKEW_S = 1.0
"""A reported paint more than this from its due time is refused as nonsense (s)."""


@dataclass(frozen=True)
class Paints:
    """The flips the page reported: their due and painted host times (N,) s, whether each
    turned the patch white (N,) bool, and the clock round trip of each report (N,) s."""

    due: np.ndarray
    painted: np.ndarray
    white: np.ndarray
    rtt: np.ndarray

    def describe(self) -> str:
        """How close to their due times the page painted the flips, and its clock's bound."""
        if self.due.size == 0:
            return "no flips painted"
        late = 1e3 * (self.painted - self.due)
        return (f"page painted {self.due.size} flips {np.median(late):+.1f} ms from their due "
                f"times (median; {np.min(late):+.1f} to {np.max(late):+.1f}), its clock within "
                f"{1e3 * np.max(self.rtt) / 2:.1f} ms of the host's")


class FlashSession:
    """The host's side of the page: the clock it syncs to, the schedule, the paints.

    `flips` flips, `interval_s` apart on average (s), on `clock`; `seed` seeds the
    intervals' jitter. Thread-safe: the server's threads call `get` and `post`."""

    def __init__(self, flips: int = 50, interval_s: float = 0.6, *, clock: Clock = now,
                 seed: int = 0) -> None:
        if flips < 1 or not interval_s >= MIN_INTERVAL_S:
            raise GpibotError(f"flips must be >= 1 and the interval >= {MIN_INTERVAL_S} s, got "
                              f"{flips} and {interval_s:g} s")
        self.flips, self.interval_s, self.clock = flips, interval_s, clock
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._due = np.zeros(0)
        self._painted: dict[int, tuple[float, float]] = {}
        self.started = threading.Event()
        self.all_painted = threading.Event()

    @property
    def due(self) -> np.ndarray:
        """The current schedule's due times (N,) s; empty before Start."""
        with self._lock:
            return self._due.copy()

    def start(self) -> dict[str, Any]:
        """A new schedule from now (a reload of the page starts again): the due times, and
        which flips turn the patch white (the patch starts black)."""
        steps = self.interval_s * (1 + self._rng.uniform(-JITTER, JITTER, self.flips))
        with self._lock:
            self._due = self.clock() + LEAD_S + np.concatenate([[0.0], np.cumsum(steps[1:])])
            self._painted = {}
            self.all_painted.clear()
            due = self._due.tolist()
        self.started.set()
        return {"due": due, "white": [i % 2 == 0 for i in range(self.flips)]}

    def get(self, path: str) -> dict[str, Any]:
        """The answer to ``GET path`` (one of `FLASH_GETS`)."""
        return {"t": self.clock()}

    def post(self, path: str, body: bytes) -> dict[str, Any]:
        """The answer to ``POST path`` (one of `FLASH_POSTS`); `ValueError` for a bad body."""
        if path == "/api/flash/start":
            return self.start()
        try:
            report = json.loads(body)
            i, t, rtt = int(report["flip"]), float(report["t"]), float(report["rtt"])
        except (ValueError, KeyError, TypeError):
            raise ValueError('expected {"flip": N, "t": seconds, "rtt": seconds}') from None
        with self._lock:
            if not 0 <= i < self._due.size:
                raise ValueError(f"no flip {i} in the schedule")
            if not (math.isfinite(t) and abs(t - self._due[i]) <= MAX_SKEW_S
                    and math.isfinite(rtt) and rtt >= 0):
                raise ValueError(f"flip {i}: a paint at {t!r} with round trip {rtt!r} s is "
                                 f"not near its due time {self._due[i]:.3f} s")
            self._painted[i] = (t, rtt)
            if len(self._painted) == self._due.size:
                self.all_painted.set()
        return {"flip": i}

    def paints(self) -> Paints:
        """The flips reported so far, in order."""
        with self._lock:
            order = sorted(self._painted)
            return Paints(self._due[order], np.array([self._painted[i][0] for i in order]),
                          np.array([i % 2 == 0 for i in order], dtype=bool),
                          np.array([self._painted[i][1] for i in order]))


class _Reader:
    """Reads `source` on its own thread, doing nothing else (a reader held up finds the
    camera's queued frames stale, and they are passed over): each frame's stamp and
    `shrink` of it go to `frames`. A file or the synthetic camera is read at its rate, as a
    camera runs."""

    def __init__(self, source: FrameSource, clock: Clock) -> None:
        self.source, self.clock = source, clock
        self.frames: deque[tuple[float, np.ndarray]] = deque()
        self.error: BaseException | None = None
        self.ended = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gpibot-flash-camera",
                                        daemon=True)

    def __enter__(self) -> _Reader:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        paced = self.clock()
        try:
            while not self._done.is_set():
                if not self.source.live:
                    self._done.wait(max(0.0, paced - self.clock()))
                    paced = max(paced, self.clock() - self.source.period_s)
                    paced += self.source.period_s
                frame = self.source.read()
                if frame is None:
                    break
                self.frames.append((frame.t, shrink(frame.image)))
        except Exception as exc:  # given to the measuring thread, which says it
            self.error = exc
        finally:
            self.ended.set()


def measure(source: FrameSource, session: FlashSession, *, stop: threading.Event,
            say: Callable[[str], None], start_timeout_s: float = 300.0) -> tuple[FlashResult,
                                                                                  Paints]:
    """Read `source` (its frames stamped by `session.clock`) while the page flips; the
    latency it shows, and the page's paints.

    Frames are read from the start (a live camera's queue must not fill while the page is
    opened) and kept from the first flip due less a second to the last plus
    `MAX_LATENCY_S`. Raises `FlashError` (the page not started within `start_timeout_s`,
    the flips not seen) or `GpibotError` (the camera ended or failed, `stop` was set)."""
    clock = session.clock
    deadline = clock() + start_timeout_s
    reported = 0
    with _Reader(source, clock) as reader:
        while True:
            if stop.wait(0.05):
                raise GpibotError("stopped before the last flip; nothing written")
            if reader.ended.is_set():
                raise GpibotError(f"{source.url}: the camera ended before the last flip"
                                  + (f": {reader.error}" if reader.error else ""))
            due = session.due
            if due.size == 0:
                while len(reader.frames) > 1:  # only the flips' frames are kept
                    reader.frames.popleft()
                if clock() > deadline:
                    raise FlashError(f"the page was not started within {start_timeout_s:.0f} "
                                     "s: open its address on the screen the camera films and "
                                     "press Start")
                continue
            done = len(session.paints().due)
            if done >= reported + 10:
                reported = done - done % 10
                say(f"flip {reported} of {due.size}")
            late = clock() - due[-1]
            if late > MAX_LATENCY_S and (session.all_painted.is_set() or late > MAX_SKEW_S):
                break
    first = session.due[0] - 1.0  # after a restart, only the frames of the last schedule
    kept = [(x, f) for x, f in reader.frames if x >= first]
    if not kept:
        raise FlashError(f"{source.url}: no frames came during the flips")
    t = np.array([x for x, _ in kept])
    frames = np.stack([f for _, f in kept])
    mask = changing_region(frames)
    paints = session.paints()
    return flash_latency(paints.painted, paints.white, t, patch_levels(frames, mask),
                         float(mask.mean())), paints


def serve(source: FrameSource, session: FlashSession, address: str, public: bool, *,
          stop: threading.Event, say: Callable[[str], None],
          start_timeout_s: float = 300.0) -> tuple[FlashResult, Paints]:
    """`measure`, with the page served at `address` ([HOST:]PORT, as ``--view``) while it
    runs; its address goes to `say` first, as ``flash: URL``."""
    host, port = parse_address(address, public=public)
    server = ViewServer(ViewHub("flash"), host, port, flash=session)
    server.start()
    try:
        say(f"flash: {server.url_of('flash.html')}")
        if server.public:
            say(f"warning: the page listens on {host}, not on loopback")
        say("open it on the screen the camera films, aim the camera at the square and press "
            "Start")
        return measure(source, session, stop=stop, say=say, start_timeout_s=start_timeout_s)
    finally:
        server.close()
