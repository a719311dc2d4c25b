"""The synthetic camera rendered in a child process.

Rendering a 352x288 frame is milliseconds of numpy work, about 3 ms with one robot and 12
with eight (docs/vision.md gives the figures and tools/render_cost.py measures them), most
of it holding the interpreter lock, so in
the loop's process it delays the control thread (the live host time's tail) and
makes the camera miss frame slots on a loaded machine. `RemoteCamera` has the interface the
sim:// source uses (`config`, `intrinsics`, `pose`, `render`), and renders in a child process
that builds the same `SyntheticCamera` from the same configuration: frames are identical
(the renderer is deterministic per frame index), only where the work happens differs.
The parent waits on a pipe, which releases the interpreter lock.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import signal
from collections.abc import Sequence
from multiprocessing.connection import Connection

from gpibot.vision.render import Pose, RenderConfig, Rendered, Renderer, SyntheticCamera


def _serve(conn: Connection, config: RenderConfig) -> None:
    # Ctrl-C reaches the whole process group: the parent closes this when it is done.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    camera = SyntheticCamera(config)
    conn.send("ready")
    while True:
        try:
            request = conn.recv()
        except EOFError:  # the parent is gone
            return
        if request is None:
            return
        pose, t, frame_index, path, robots = request
        conn.send(camera.render(pose, t, frame_index=frame_index, path=path, **robots))


class RemoteCamera:
    """A `SyntheticCamera` whose `render` runs in a child process. Call `close` when done."""

    def __init__(self, camera: Renderer, timeout_s: float = 60.0) -> None:
        self.config = camera.config
        self.intrinsics = camera.intrinsics
        self.pose = camera.pose
        self._timeout_s = timeout_s
        context = mp.get_context("spawn")  # no fork of a process that has threads
        self._conn, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, self.config),
                                        name="gpibot-render", daemon=True)
        self._process.start()
        child.close()
        self._expect("ready")

    def _expect(self, what: str) -> object:
        if not self._conn.poll(self._timeout_s):
            raise RuntimeError(f"the render process gave no {what} within {self._timeout_s:g} s")
        return self._conn.recv()

    def render(self, pose: Pose, t: float = 0.0, *, frame_index: int = 0,
               others: Sequence[Pose] = (), path: Sequence[Pose] = (),
               marker_id: int | None = None, other_ids: Sequence[int] = (),
               other_paths: Sequence[Sequence[Pose]] = ()) -> Rendered:
        """As `SyntheticCamera.render`."""
        robots = {"others": list(others), "marker_id": marker_id, "other_ids": list(other_ids),
                  "other_paths": [list(q) for q in other_paths]}
        self._conn.send((pose, t, frame_index, list(path), robots))
        result = self._expect("frame")
        assert isinstance(result, Rendered)
        return result

    @property
    def alive(self) -> bool:
        """Whether the render process is running."""
        return self._process.is_alive()

    @property
    def pid(self) -> int | None:
        """The render process's id."""
        return self._process.pid

    def close(self) -> None:
        """Stop the child process (bounded wait)."""
        if self._process.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError):
                self._conn.send(None)
            self._process.join(timeout=2.0)
            if self._process.is_alive():
                self._process.kill()
        self._conn.close()
