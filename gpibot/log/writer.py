"""The session log writer: MCAP with JSON channels, written from its own thread, crash-safe.

The control loop calls `write` (a queue put, a few microseconds); a writer thread turns the
messages into JSON and MCAP records. Chunks are closed, compressed and handed to the OS every
`flush_s` seconds (and never otherwise: the chunk size limit is set far above what that
interval holds), so a process killed with SIGKILL loses at most the last `flush_s` of
messages plus what is still queued. A reader (`gpibot.log.reader`) then reads every complete
chunk. The OS page cache survives the process; only a power cut needs ``fsync``, which this
writer does not do per chunk (it does on close).

What is stored besides the messages: the resolved configuration as the attachment
``config.yaml``, the software version and the command line as metadata ``gpibot``, and
anything else the caller attaches (a floor calibration, for instance).
"""

from __future__ import annotations

import base64
import json
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer

from gpibot import __version__
from gpibot.clock import now
from gpibot.errors import GpibotError
from gpibot.jsonout import plain
from gpibot.log.schemas import IMAGE, session_schemas
from gpibot.outputs import check_writable

PROFILE = "gpibot"
"""The MCAP profile of a session log; the reader refuses other files by it."""

FORMAT_VERSION = 1
"""Bumped when a channel's fields change meaning."""

CHANNEL_MAP = "gpibot.channels"
"""Metadata record: channel id (as a string) -> topic."""

_STOP = object()
_FLUSH = object()


class LogError(GpibotError):
    """A session log that cannot be written or read."""


class SessionWriter:
    """Writes one session to `path` (MCAP). Times given to `write` are on `clock` (s);
    `robots` (N) registers a group's channels (`gpibot.log.schemas.session_schemas`).

    Use as a context manager or call `close`. `error` is set if the writer thread failed
    (disk full, ...); the loop checks it and stops the robot rather than run unrecorded.
    """

    def __init__(self, path: str | Path, *, clock: Callable[[], float] = now,
                 flush_s: float = 0.5, video_quality: int = 80,
                 tee: Callable[[str, int, bytes], None] | None = None,
                 robots: int = 1) -> None:
        self.path = Path(path)
        self.flush_s = float(flush_s)
        self.video_quality = int(video_quality)
        self.error: str | None = None
        # Also handed every message as written, (topic, log time ns, JSON bytes), on the
        # writer thread: `gpibot run --foxglove` streams the log live with it.
        self.tee = tee
        self.messages = 0
        # One instant on both clocks: MCAP times are epoch nanoseconds, payload times are
        # seconds on the session clock.
        self._clock0 = clock()
        self._epoch0_ns = time.time_ns()
        try:
            check_writable(self.path, "session log")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        except GpibotError as exc:
            raise LogError(str(exc)) from None
        except OSError as exc:
            raise LogError(f"cannot write the session log {self.path}: {exc}") from None
        self._mcap = Writer(self._file, chunk_size=1 << 30, compression=CompressionType.ZSTD)
        self._mcap.start(profile=PROFILE, library=f"gpibot {__version__}")
        # Every channel is registered up front, in a fixed order, and the id -> topic map is
        # also stored as metadata (outside any chunk): channel records live in the first chunk
        # that follows, and a reader that loses that chunk still knows every later message.
        self._channels: dict[str, int] = {}
        for topic, schema in session_schemas(robots).items():
            sid = self._mcap.register_schema(schema["title"], "jsonschema",
                                             json.dumps(schema).encode())
            self._channels[topic] = self._mcap.register_channel(topic, "json", sid)
        self._mcap.add_metadata(CHANNEL_MAP, {str(c): t for t, c in self._channels.items()})
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="gpibot-log", daemon=True)
        self._thread.start()

    # ---- called from the session's threads ----------------------------------------------

    def log_time_ns(self, t: float) -> int:
        """The epoch time (ns) of session-clock time `t` (s)."""
        return self._epoch0_ns + round((t - self._clock0) * 1e9)

    def write(self, topic: str, t: float, payload: Mapping[str, Any]) -> None:
        """Queue one message on `topic` (a key of `session_schemas(robots)`) at session time
        `t` (s)."""
        self._queue.put((topic, t, payload))

    def write_image(self, t: float, frame_index: int, image: np.ndarray) -> None:
        """Queue a camera frame ((H, W, 3) uint8 BGR); JPEG encoding happens on the writer
        thread, off the control path."""
        self._queue.put((IMAGE, t, (frame_index, image)))

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream",
               t: float | None = None) -> None:
        """Store a file in the log (written at once, outside chunks)."""
        self._queue.put(("attach", t, (name, data, media_type)))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """Store a string-to-string record under `name`."""
        self._queue.put(("metadata", None, (name, {k: str(v) for k, v in data.items()})))

    def flush(self) -> None:
        """Close the current chunk once everything queued so far is written, without waiting
        for `flush_s` (what a crash then cannot lose)."""
        self._queue.put(_FLUSH)

    def close(self) -> str | None:
        """Write everything queued, the summary and the footer; fsync; close. Idempotent.

        Returns None if the log was written whole, else why not (`error`: a full disk, for
        instance); the file is closed either way and never raises for it. A log that was
        not written whole is read up to where the writing failed (`gpibot.log.reader`)."""
        if self._closed:
            return self.error
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        try:
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        except (OSError, ValueError) as exc:  # ValueError: the mcap writer after a failure
            self._failed(exc)
        try:
            self._file.close()  # flushes what is buffered, which can fail in turn
        except OSError as exc:
            self._failed(exc)
        return self.error

    def _failed(self, exc: Exception) -> None:
        if self.error is None:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            self.error = f"session log {self.path}: {reason}"

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the writer thread ----------------------------------------------------------------

    def _run(self) -> None:
        next_flush = now() + self.flush_s
        while True:
            # Flushing follows the wall clock on purpose: crash safety is about real seconds
            # lost, whatever clock the session runs on.
            timeout = max(0.0, next_flush - now())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if item is _FLUSH:
                next_flush = 0.0  # at once, below
            elif item is not None and self.error is None:
                try:
                    self._record(*item)
                except Exception as exc:  # the thread must survive to report it
                    self.error = f"session log {self.path}: {type(exc).__name__}: {exc}"
                    print(f"gpibot: {self.error}", file=sys.stderr)
            if now() >= next_flush:
                next_flush = now() + self.flush_s
                if self.error is None:
                    try:
                        self._mcap.flush()
                    except OSError as exc:
                        self.error = f"session log {self.path}: {exc}"

    def _record(self, topic: str, t: float | None, payload: Any) -> None:
        if topic == "attach":
            name, data, media_type = payload
            when = self.log_time_ns(t) if t is not None else time.time_ns()
            self._mcap.add_attachment(when, when, name, media_type, data)
            return
        if topic == "metadata":
            self._mcap.add_metadata(*payload)
            return
        assert t is not None
        if topic == IMAGE:
            index, image = payload
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.video_quality])
            if not ok:
                return
            ns = self.log_time_ns(t)
            payload = {"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
                       "frame_id": f"camera/{index}",
                       "data": base64.b64encode(jpeg.tobytes()).decode("ascii"),
                       "format": "jpeg"}
        channel = self._channels[topic]
        try:
            data = json.dumps(payload, separators=(",", ":"), allow_nan=False)
        except (TypeError, ValueError):
            data = json.dumps(plain(payload), separators=(",", ":"), allow_nan=False)
        ns = self.log_time_ns(t)
        body = data.encode()
        self._mcap.add_message(channel, ns, body, ns, sequence=self.messages)
        self.messages += 1
        if self.tee is not None:
            self.tee(topic, ns, body)
