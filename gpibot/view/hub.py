"""The view thread: a one-slot mailbox from the loop, the last 30 s for the plots, the JPEG.

    control thread --publish(LoopFrame)--> [one slot] --view thread--> ViewFrame, points,
    JPEG, state --> HTTP handler threads (one per browser) --> page

`publish` swaps one reference under a lock and sets an event: it never waits for the
view thread, the encoder or a browser. A frame the view thread has not taken when the next
arrives is replaced (counted in `dropped`); nothing queues. The view thread does all the
converting, projecting and JPEG encoding, and only encodes while a browser is connected.
Each browser's handler thread waits for a newer push and sends the newest state, so a
slow browser misses frames instead of holding anyone up.

Pushes to the browsers are paced (`push_hz`, `RUN_PUSH_HZ` during a run): a browser drawing
the page on the loop's own cores takes CPU time in proportion to the messages and images it
is sent, so during a run it gets the newest state and image ten times a second (the plots
still get every frame's point) and the JPEG is encoded for those pushes only. A push is
never delayed: the stop, the end of the session, events and the scene go at once.

A group's loop publishes one frame per robot: the slot holds the newest of each robot, the
view thread converts them together, and the state, the overlay and the plot points carry
every robot (`robot`, and whether the safety layer changed its input, `intervened`).
"""

from __future__ import annotations

import base64
import itertools
import math
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from gpibot.clock import now
from gpibot.loop.publish import LoopFrame
from gpibot.view.snapshot import ViewFrame, to_view
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.geometry import plane_to_pixels

WINDOW_S = 30.0
"""The plots and paths show this many seconds, s."""

MAX_WIDTH_PX = 640
"""Frames wider than this are scaled down before JPEG encoding, px."""

GRID_STEP_M = 0.1
"""Spacing of the reprojected floor grid, m."""

RUN_PUSH_HZ = 10.0
"""Pushes (state and image) to the browsers a second during a run, Hz. The camera setup
and replay are not paced: no loop shares the cores there."""


class ViewHub:
    """The view's state (see the module docstring).

    mode: "run", "setup" or "replay" (what the page shows); arena_m: (x_min, x_max, y_min,
    y_max) m, drawn on the floor, or None; on_stop: called (on an HTTP thread) when the
    page's Stop is pressed; it must only set a flag, as the Ctrl-C handler does; push_hz:
    at most this many pushes to the browsers a second (Hz), or None for every frame.
    """

    def __init__(self, mode: str, *, arena_m: tuple[float, float, float, float] | None = None,
                 on_stop: Callable[[], None] | None = None, jpeg_quality: int = 75,
                 max_width_px: int = MAX_WIDTH_PX, clock: Callable[[], float] = now,
                 push_hz: float | None = None) -> None:
        self.mode, self.arena_m, self.on_stop = mode, arena_m, on_stop
        self.push_period_s = 1.0 / push_hz if push_hz else 0.0
        self.jpeg_quality, self.max_width_px, self.clock = jpeg_quality, max_width_px, clock
        self._slot: dict[int, LoopFrame | ViewFrame] = {}
        self._slot_lock = threading.Lock()
        self._wake = threading.Event()
        self._events_in: deque[str] = deque(maxlen=100)
        self._cond = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None
        # Read by the handler threads under _cond:
        self.version = 0
        self.push_version = 0
        self._last_push = -math.inf
        self.lifecycle = "starting"
        self.published = 0
        self.dropped = 0
        self.clients = 0
        self.latest: ViewFrame | None = None
        self.robots: dict[int, ViewFrame] = {}
        """The newest frame of each robot (robot -> frame); `latest` is robot 1's."""
        self.interventions: dict[int, int] = {}
        """Frames on which the safety layer changed each robot's input (robot -> count)."""
        self.points: deque[tuple[int, dict[str, Any]]] = deque()
        self.events: deque[str] = deque(maxlen=20)
        self.summary: dict[str, Any] | None = None
        self.stop_requested = False
        self.stop_requested_at: float | None = None
        self.scene: dict[str, Any] = {"mode": mode, "size": None, "grid": [], "arena": []}
        self.scene_version = 1
        self.jpeg: bytes | None = None
        self.jpeg_frame = -1
        self.jpeg_version = 0
        self._floor: FloorCalibration | None = None
        self._delivered: dict[int, int] = {}
        self._next_client = 0
        self._t0: float | None = None
        self._held: dict[int, LoopFrame] = {}
        self._seq = 0

    # ---- the producer's side (the control thread) ----------------------------------------

    def publish(self, item: LoopFrame | ViewFrame) -> None:
        """Offer the newest frame (of its robot); returns at once, replacing the same
        robot's frame if not yet taken."""
        with self._slot_lock:
            self.published += 1
            if item.robot in self._slot:
                self.dropped += 1
            self._slot[item.robot] = item
        self._wake.set()

    def event(self, message: str) -> None:
        """A line of the session's progress (the messages it prints on stderr)."""
        self._events_in.append(message)
        self._wake.set()

    def tee(self, say: Callable[[str], None]) -> Callable[[str], None]:
        """`say` that also shows each message on the page (as `event`)."""
        def both(message: str) -> None:
            self.event(message)
            say(message)
        return both

    def finish(self, summary: dict[str, Any] | None) -> None:
        """The session has ended with `summary` (the --json object): the state is stopped."""
        with self._cond:
            self.summary = summary
            self.lifecycle = "stopped"
            self._bump(push=True)

    def request_stop(self) -> None:
        """The page's Stop: the same flag as Ctrl-C (`on_stop`)."""
        with self._cond:
            self.stop_requested = True
            if self.stop_requested_at is None:
                self.stop_requested_at = self.clock()
            self._bump(push=True)
        if self.on_stop is not None:
            self.on_stop()

    # ---- the view thread -----------------------------------------------------------------

    def start(self) -> None:
        """Start the view thread."""
        self._thread = threading.Thread(target=self._run, name="gpibot-view", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the view thread and release any waiting browser."""
        self._closed = True
        self._wake.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        previous: dict[int, ViewFrame] = {}
        while not self._closed:
            self._wake.wait(0.5)
            self._wake.clear()
            with self._slot_lock:
                items, self._slot = self._slot, {}
            messages = []
            while self._events_in:
                messages.append(self._events_in.popleft())
            if not items and not messages:
                continue
            loop = [i for i in items.values() if isinstance(i, LoopFrame)]
            if loop:
                self._set_floor(loop[0].measurer.floor, loop[0].frame.image)
                if self.clients == 0:
                    # Nobody watching: keep the frames as they are; /api/state converts
                    # them if asked. The loop's host time is then untouched by the view.
                    self._hold(loop, messages)
                    continue
            frames = [self._convert(items[k], previous.get(k)) for k in sorted(items)]
            previous.update((vf.robot, vf) for vf in frames)
            self._update(frames, messages)

    def _convert(self, item: LoopFrame | ViewFrame, previous: ViewFrame | None) -> ViewFrame:
        vf = to_view(item, previous) if isinstance(item, LoopFrame) else item
        if self._t0 is None:
            self._t0 = vf.t
        vf.t -= self._t0
        return vf

    def _hold(self, items: list[LoopFrame], messages: list[str]) -> None:
        with self._cond:
            self.events.extend(messages)
            self._held.update((item.robot, item) for item in items)
            if self.lifecycle == "starting" and any(i.step is not None for i in items):
                self.lifecycle = "running"
            self._bump(push=False)

    def set_scene(self, floor: FloorCalibration | None, size: tuple[int, int],
                  **extra: Any) -> None:
        """The static part of the page: image size (w, h px), the reprojected floor grid and
        arena (px polylines) when `floor` is known, and any `extra` keys."""
        self._floor = floor
        scene = {"mode": self.mode, "size": list(size), "arena_m": self.arena_m, **extra,
                 **floor_overlay(floor, size, self.arena_m)}
        with self._cond:
            self.scene = scene
            self.scene_version += 1
            self._bump(push=True)

    def _set_floor(self, floor: FloorCalibration, image: np.ndarray | None) -> None:
        if floor is not self._floor and image is not None:
            self.set_scene(floor, (image.shape[1], image.shape[0]))

    def _update(self, frames: list[ViewFrame], messages: list[str]) -> None:
        """Take the frames just converted (one per robot, robot order) and `messages`."""
        now = self.clock()
        starts = self.lifecycle == "starting" and any(vf.driving for vf in frames)
        push = bool(messages) or starts or now - self._last_push >= self.push_period_s
        jpeg = None
        # The robots of a group share the camera frame: one image, encoded once.
        shot = next(((vf.frame, vf.image) for vf in frames if vf.image is not None), None)
        if push and shot is not None and self.clients > 0:
            jpeg = self.encode(shot[1])
        points = [vf.point() for vf in frames if vf.driving]
        with self._cond:
            self.events.extend(messages)
            for vf in frames:
                self._take(vf)
            if starts:
                self.lifecycle = "running"
            for point in points:
                self._seq += 1
                self.points.append((self._seq, point))
            while points and points[-1]["t"] - self.points[0][1]["t"] > WINDOW_S:
                self.points.popleft()
            if jpeg is not None and shot is not None:
                self.jpeg, self.jpeg_frame = jpeg, shot[0]
                self.jpeg_version += 1
            if push:
                self._last_push = now
            self._bump(push)

    def _take(self, vf: ViewFrame) -> None:
        """`vf` is its robot's newest frame (under _cond)."""
        self.robots[vf.robot] = vf
        self._held.pop(vf.robot, None)
        if vf.robot == min(self.robots):
            self.latest = vf
        if vf.intervened and vf.driving:
            self.interventions[vf.robot] = self.interventions.get(vf.robot, 0) + 1

    def _bump(self, push: bool) -> None:
        """A new state (under _cond); with `push`, one the browsers are sent now."""
        self.version += 1
        if push:
            self.push_version += 1
        self._cond.notify_all()

    def encode(self, image: np.ndarray) -> bytes | None:
        """`image` as JPEG bytes, at most `max_width_px` wide."""
        w = image.shape[1]
        if w > self.max_width_px:
            h = round(image.shape[0] * self.max_width_px / w)
            image = cv2.resize(image, (self.max_width_px, h), interpolation=cv2.INTER_AREA)
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        return data.tobytes() if ok else None

    # ---- the browsers' side (HTTP handler threads) ---------------------------------------

    def state(self) -> dict[str, Any]:
        """GET /api/state: the newest frame's figures and the session's state."""
        with self._cond:
            for k in sorted(self._held):
                self._take(self._convert(self._held[k], self.robots.get(k)))
            frame = self.latest.state() if self.latest is not None else {
                "frame": None, "t": None, "tracking_error_mm": None, "pulses": None,
                "link": None}
            group = {}
            if len(self.robots) > 1:
                group = {"robots": [{**self.robots[k].state(),
                                     "interventions": self.interventions.get(k, 0)}
                                    for k in sorted(self.robots)]}
            return {**frame, **group, "state": self.lifecycle, "mode": self.mode,
                    "stop_requested": self.stop_requested,
                    "stop_requested_at": self.stop_requested_at,
                    "frames_published": self.published,
                    "frames_dropped_by_view": self.dropped, "events": list(self.events),
                    "summary": self.summary, "version": self.version}

    def wait(self, version: int, timeout_s: float, *, push: bool = False) -> int:
        """Wait up to `timeout_s` (s) for a version newer than `version`; the newest. With
        `push`, versions are those of the pushes to the browsers (paced by `push_hz`)."""
        def newest() -> int:
            return self.push_version if push else self.version

        with self._cond:
            if newest() <= version and not self._closed:
                self._cond.wait_for(lambda: newest() > version or self._closed, timeout_s)
            return newest()

    def message(self, since_point: int, since_jpeg: int, since_scene: int
                ) -> tuple[dict[str, Any], int, int, int]:
        """One push message: the state, the plot points after `since_point`, the overlay,
        the JPEG if newer than `since_jpeg` (base64), the scene if newer than
        `since_scene`. Returns it with the new (point, jpeg, scene) marks."""
        state = self.state()
        with self._cond:
            points = [p for seq, p in self.points if seq > since_point]
            last_point = self.points[-1][0] if self.points else since_point
            msg: dict[str, Any] = {"state": state, "points": points,
                                   "overlay": self.latest.overlay() if self.latest else None}
            if len(self.robots) > 1:
                msg["overlays"] = [self.robots[k].overlay() for k in sorted(self.robots)]
            if self.jpeg is not None and self.jpeg_version > since_jpeg:
                msg["jpeg"] = base64.b64encode(self.jpeg).decode("ascii")
                msg["jpeg_frame"] = self.jpeg_frame
            if self.scene_version > since_scene:
                msg["scene"] = self.scene
            return msg, last_point, self.jpeg_version, self.scene_version

    def open_client(self) -> int:
        """A browser's push channel opened; returns its number for `delivered`."""
        with self._cond:
            self.clients += 1
            self._next_client += 1
            self._delivered[self._next_client] = -1
            return self._next_client

    def close_client(self, client: int) -> None:
        """A browser's push channel closed."""
        with self._cond:
            self.clients -= 1
            self._delivered.pop(client, None)
            self._cond.notify_all()

    def delivered(self, client: int, version: int) -> None:
        """`client` has been sent everything up to push `version`."""
        with self._cond:
            self._delivered[client] = version
            self._cond.notify_all()

    def drain(self, timeout_s: float) -> None:
        """Wait up to `timeout_s` (s) until every connected browser has the newest state
        (so that the page shows how the session ended)."""
        deadline = self.clock() + timeout_s
        with self._cond:
            while any(v < self.push_version for v in self._delivered.values()):
                left = deadline - self.clock()
                if left <= 0:
                    return
                self._cond.wait(left)


def floor_overlay(floor: FloorCalibration | None, size: tuple[int, int],
                  arena_m: tuple[float, float, float, float] | None) -> dict[str, Any]:
    """The floor grid (lines every `GRID_STEP_M`) and the arena's outline as polylines of
    image points (px), each line sampled finely so that lens distortion bends it as in the
    image. Over the arena, or over the floor in view when there is none."""
    if floor is None:
        return {"grid": [], "arena": []}
    if arena_m is not None:
        x0, x1, y0, y1 = arena_m
    else:
        w, h = size
        edge = np.array([[u, v] for u in np.linspace(0, w - 1, 5) for v in (0, h - 1)]
                        + [[u, v] for v in np.linspace(0, h - 1, 5) for u in (0, w - 1)])
        xy = floor.to_floor(edge)
        xy = xy[np.all(np.isfinite(xy), axis=1)].clip(-5.0, 5.0)
        if len(xy) == 0:
            return {"grid": [], "arena": []}
        x0, y0 = xy.min(axis=0)
        x1, y1 = xy.max(axis=0)
    s = np.linspace(0.0, 1.0, 25)

    def line(a: tuple[float, float], b: tuple[float, float]) -> list[list[float]]:
        pts = np.column_stack([a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])])
        px = plane_to_pixels(pts, floor.camera, floor.pose)
        return [[round(float(u), 1), round(float(v), 1)] for u, v in px]

    grid = [line((x, y0), (x, y1)) for x in _steps(x0, x1)]
    grid += [line((x0, y), (x1, y)) for y in _steps(y0, y1)]
    arena = []
    if arena_m is not None:
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
        for a, b in itertools.pairwise(corners):
            arena += line(a, b)
    return {"grid": grid, "arena": arena}


def _steps(lo: float, hi: float) -> list[float]:
    """Multiples of `GRID_STEP_M` from `lo` to `hi` (m)."""
    first = math.ceil(lo / GRID_STEP_M - 1e-9)
    last = math.floor(hi / GRID_STEP_M + 1e-9)
    return [k * GRID_STEP_M for k in range(first, last + 1)]
