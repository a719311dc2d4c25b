"""The live view served around a session: `serve_view` for any mode (setup, run, replay),
and `run_viewed`, `run_session` with the view and the Foxglove bridge beside it."""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

from gpibot.clock import now
from gpibot.loop.config import RunConfig
from gpibot.loop.publish import LoopFrame, Publish
from gpibot.loop.session import RunResult, run_session
from gpibot.stop import PAGE_STOP, StopFlag
from gpibot.view.hub import RUN_PUSH_HZ, ViewHub
from gpibot.view.server import Replay, ViewError, ViewServer, is_loopback, parse_address
from gpibot.vision.calibration import FloorCalibration


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@contextlib.contextmanager
def serve_view(address: str | None, public: bool, mode: str, *,
               on_stop: Callable[[], None] | None = None,
               arena_m: tuple[float, float, float, float] | None = None,
               replay: Replay | None = None, echo: Callable[[str], None] | None = None,
               floor: FloorCalibration | None = None, size: tuple[int, int] | None = None,
               **scene: Any) -> Iterator[ViewHub | None]:
    """The view's hub, served at `address` while the block runs (None if `address` is None).

    With `size` (w, h px) the page's scene is set before serving (`ViewHub.set_scene`;
    during a run the loop's first frame sets it). Prints ``view: URL`` first (and a
    warning when public) on stderr, or through `echo`. On leaving, the browsers are given
    the final state before the server closes."""
    if address is None:
        yield None
        return
    say = echo or _stderr
    host, port = parse_address(address, public=public)
    hub = ViewHub(mode, arena_m=arena_m, on_stop=on_stop,
                  push_hz=RUN_PUSH_HZ if mode == "run" else None)
    if size is not None:
        hub.set_scene(floor, size, **scene)
    server = ViewServer(hub, host, port, replay)
    server.start()
    say(f"view: {server.url}")
    if server.public:
        say(f"warning: the view listens on {host}, not on loopback: anyone who can reach "
            f"{server.url} can see the camera and stop the robot")
    try:
        yield hub
    finally:
        hub.drain(timeout_s=2.0)
        server.close()


def run_viewed(cfg: RunConfig, address: str | None, public: bool, *, stop: threading.Event,
               say: Callable[[str], None], echo: Callable[[str], None] | None = None,
               timing: Callable[[LoopFrame, float], None] | None = None,
               foxglove: str | None = None,
               foxglove_public: bool = False, foxglove_origins: tuple[str, ...] | None = None,
               **kwargs: Any) -> RunResult:
    """`run_session` with the view served at `address` (none if None): the page's Stop
    sets `stop`, the flag Ctrl-C and SIGTERM set; the session's messages go to the page
    as well as to `say`; `kwargs` go to `run_session`. `timing`, if given, is told each
    frame published and how long the call took (s; tools/view_cost.py). With `foxglove`
    ([HOST:]PORT), the log's channels are also served to Foxglove (`FoxgloveStream`), to
    the web pages `foxglove_origins` (default: the Foxglove app's)."""
    with contextlib.ExitStack() as stack:
        if foxglove is not None:
            kwargs["log_tee"] = _serve_foxglove(cfg, foxglove, foxglove_public,
                                                foxglove_origins, stack, echo or _stderr)
        on_stop = (lambda: stop.request(PAGE_STOP)) if isinstance(stop, StopFlag) else stop.set
        view = stack.enter_context(serve_view(address, public, "run", on_stop=on_stop,
                                              arena_m=cfg.arena_m, echo=echo))
        if view is None:
            return run_session(cfg, stop=stop, say=say, **kwargs)
        publish = view.publish if timing is None else _timed(view.publish, timing)
        try:
            result = run_session(cfg, stop=stop, say=view.tee(say), publish=publish, **kwargs)
        except BaseException as exc:  # the page says why before the server goes
            view.finish({"ended": f"{type(exc).__name__}: {exc}"})
            raise
        view.finish(result.summary.to_json())
    return result


def _serve_foxglove(cfg: RunConfig, address: str, public: bool,
                    origins: tuple[str, ...] | None, stack: contextlib.ExitStack,
                    echo: Callable[[str], None]) -> Callable[[str, int, bytes], None]:
    from gpibot.view.foxglove import FOXGLOVE_ORIGINS, FoxgloveStream

    host, port = parse_address(address, public=public, flag="--foxglove")
    if not cfg.log.path:
        raise ViewError("--foxglove streams the session log as it is written, and there is "
                        "no log (log.path is ''); give --log PATH or leave the default")
    stream = FoxgloveStream(host, port, origins or FOXGLOVE_ORIGINS, robots=cfg.n_robots)
    stack.callback(stream.close)
    echo(f"foxglove: {stream.url}")
    if not is_loopback(host):
        echo(f"warning: Foxglove is served on {host}, not on loopback: anyone who can reach "
             f"{stream.url} can watch the session")
    return stream.tee


def _timed(publish: Publish, timing: Callable[[LoopFrame, float], None]) -> Publish:
    def timed(frame: LoopFrame) -> None:
        t0 = now()
        publish(frame)
        timing(frame, now() - t0)
    return timed
