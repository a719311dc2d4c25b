"""The page in a real browser (headless Chromium) during a simulated `gpibot run --view`,
then the session's replay, then the camera-setup view.

The run is the real stack on the simulated bench (synthetic camera, tracker, controller,
the fake robot behind the byte protocol), in real time, through `run_viewed`, the function
`gpibot run --view` calls. Waits poll with deadlines; nothing sleeps a fixed time.

Set GPIBOT_SCREENSHOTS=DIR to keep the screenshots (docs/view.md shows them).
"""

from __future__ import annotations

import json
import os
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from testkit import SHORT_RUN, poll

from gpibot.link.handlers import protocol_fakebot
from gpibot.log import read_session
from gpibot.loop.config import load_run_config
from gpibot.loop.session import RunResult
from gpibot.view.replay import SessionReplay
from gpibot.view.serve import run_viewed, serve_view
from gpibot.view.setup import CameraSetup

SHORT = (*SHORT_RUN, "settle_s=1", "trajectory.kind=circle")


def _screenshot(browser: Any, name: str, tmp_path: Path) -> Path:
    folder = Path(os.environ.get("GPIBOT_SCREENSHOTS") or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    browser.save_screenshot(str(path))
    return path


def _get(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def _attr(browser: Any, element: str, name: str) -> int:
    return int(browser.find_element("id", element).get_attribute(name))


@pytest.fixture(scope="module")
def live(browser: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A run watched in the browser and stopped with its Stop button: what was seen."""
    tmp = tmp_path_factory.mktemp("live")
    log = tmp / "s.mcap"
    cfg = load_run_config(None, (*SHORT, "duration_s=60", f"log.path='{log}'",
                                 "log.video=true"))
    stop = threading.Event()
    lines: list[str] = []
    result: list[RunResult] = []
    others = set(protocol_fakebot._robots)
    run = threading.Thread(target=lambda: result.append(run_viewed(
        cfg, "127.0.0.1:0", False, stop=stop, say=lambda msg: None, echo=lines.append)))
    run.start()
    seen: dict[str, Any] = {"log": log, "tmp": tmp}
    try:
        url = poll("the view's address", lambda: lines)[0].removeprefix("view: ")
        seen["first_line"] = lines[0]
        browser.get(url)
        poll("the run to start driving", lambda: _get(url + "api/state")["state"] == "running")
        first = poll("a first image", lambda: _attr(browser, "image", "data-frame") >= 0)
        seen["frames_drawn"] = (first, poll(
            "a newer image", lambda: (f := _attr(browser, "image", "data-frame")) > first and f))
        seen["plot_points"] = poll(
            "points on the error plot",
            lambda: (n := _attr(browser, "plot-error", "data-points")) > 30 and n)
        a = _get(url + "api/state")
        # Frames and acknowledgements each advance, but not necessarily within one frame:
        # the Stamp's loop is not the camera's (and under load an ack can take longer).
        b = poll("/api/state to advance",
                   lambda: ((s := _get(url + "api/state"))["frame"] > a["frame"]
                            and s["link"]["frames_acked"] > a["link"]["frames_acked"] and s))
        seen["states"] = (a, b)
        bots = [r.bot for name, r in protocol_fakebot._robots.items() if name not in others]
        assert len(bots) == 1, "expected the one simulated bench's fake robot"
        poll("the robot to be under way", lambda: _get(url + "api/state")["t"] > 8)
        seen["screenshot"] = _screenshot(browser, "view-run", tmp)
        seen["t_click"] = time.monotonic()
        browser.find_element("id", "stop").click()
        seen["t_clicked"] = time.monotonic()
        run.join(timeout=20)
        assert not run.is_alive(), "the run did not end after Stop"
        seen["pulses"] = list(bots[0].pulses)
        seen["t_request"] = browser.execute_script(
            "return window.gpibotView.state.stop_requested_at")
        seen["page_state"] = poll(
            "the page to show the end",
            lambda: (t := browser.find_element("id", "state").text) == "stopped" and t)
        seen["summary_shown"] = browser.find_element("id", "summary").is_displayed()
        _screenshot(browser, "view-stopped", tmp)
        seen["result"] = result[0]
    finally:
        stop.set()
        run.join(timeout=20)
    return seen


def test_first_line_names_the_address(live: dict[str, Any]) -> None:
    assert live["first_line"].startswith("view: http://127.0.0.1:")
    assert live["first_line"].endswith("/")


def test_the_image_updates(live: dict[str, Any]) -> None:
    first, later = live["frames_drawn"]
    assert later > first >= 0


def test_a_plot_has_points(live: dict[str, Any]) -> None:
    assert live["plot_points"] > 30


def test_api_state_advances(live: dict[str, Any]) -> None:
    a, b = live["states"]
    assert b["frame"] > a["frame"] and b["t"] > a["t"] and b["state"] == "running"
    for key in ("frame", "t", "tracking_error_mm", "pulses", "link", "state"):
        assert key in b
    assert b["link"]["frames_acked"] > a["link"]["frames_acked"] > 0
    assert len(b["pulses"]) == 2 and b["tracking_error_mm"] is not None


def test_stop_stops_the_robot_within_half_a_second(live: dict[str, Any]) -> None:
    """The fake robot's own pulse record: 750/750 (stop) on every servo pulse from at most
    0.5 s after the page's Stop request reached gpibot on. (From the click itself the
    browser's own time to send the request adds to that, printed: on a quiet machine a
    few ms, on an overloaded one seconds, none of it gpibot's.)"""
    t_click, t_request, pulses = live["t_click"], live["t_request"], live["pulses"]
    assert t_request is not None and t_request >= t_click
    before = [p for p in pulses if p.t < t_click]
    assert any((p.left, p.right) != (750, 750) for p in before), "the robot was not moving"
    after = [p for p in pulses if p.t >= t_click]
    moving = [p for p in after if (p.left, p.right) != (750, 750)]
    stopped_from = moving[-1].t if moving else t_request
    assert after and (after[-1].left, after[-1].right) == (750, 750)
    print(f"click command {live['t_clicked'] - t_click:.3f} s; "
          f"stop request {t_request - t_click:.3f} s after the click; wheels at 750/750 "
          f"{stopped_from - t_request:.3f} s after the request")
    assert stopped_from - t_request <= 0.5, \
        f"still driving {stopped_from - t_request:.3f} s after the stop request"
    r = live["result"]
    assert r.reason.startswith("interrupted") and not r.safety_stop
    assert live["page_state"] == "stopped" and live["summary_shown"]


def test_replay_plays_the_logged_video(browser: Any, live: dict[str, Any]) -> None:
    session = read_session(live["log"])
    replay = SessionReplay(session)
    assert replay.video and replay.frames
    lines: list[str] = []
    with serve_view("127.0.0.1:0", False, "replay", arena_m=replay.arena_m, replay=replay,
                    echo=lines.append, floor=replay.floor, size=replay.size,
                    video=replay.video) as hub:
        assert hub is not None
        hub.finish(replay.summary())
        url = lines[0].removeprefix("view: ")
        browser.get(url)
        poll("the slider", lambda: browser.find_element("id", "replay").is_displayed())
        browser.execute_script(
            "const s = document.getElementById('slider');"
            "s.value = Number(s.min) + 0.75 * (Number(s.max) - Number(s.min));"
            "s.dispatchEvent(new Event('input'));")
        poll("the slider to move the time", lambda: not browser.find_element(
            "id", "replay-time").text.startswith("0.00"))
        middle = replay.frames[len(replay.frames) // 2].frame
        frame = poll("a stored frame from the middle drawn",
                       lambda: (f := _attr(browser, "image", "data-frame")) > middle - 30 and f)
        assert frame in {vf.frame for vf in replay.frames}
        assert browser.find_element("id", "figures").text.count("--") < 3
        assert poll("plot points", lambda: _attr(browser, "plot-error", "data-points"))
        _screenshot(browser, "view-replay", live["tmp"])


def test_camera_setup_shows_the_figures(browser: Any, tmp_path: Path) -> None:
    setup = CameraSetup.open(None, width=352, height=288)
    stop = threading.Event()
    lines: list[str] = []
    with serve_view("127.0.0.1:0", False, "setup", echo=lines.append, floor=setup.floor,
                    size=setup.source.size) as hub:
        assert hub is not None
        setup.start(hub, stop)
        try:
            url = lines[0].removeprefix("view: ")
            browser.get(url)
            first = poll("an image", lambda: _attr(browser, "image", "data-frame") >= 0)
            poll("a newer image", lambda: _attr(browser, "image", "data-frame") > first)
            state = poll("a frame interval", lambda: "frame_interval_ms" in (
                s := _get(url + "api/state")) and s)
            assert state["sharpness"] > 0 and 0 < state["brightness"] < 255
            assert 20 < state["frame_interval_ms"] < 1000
            # The page shows the figures from its next push, which may follow the state read.
            poll("the figures", lambda: "sharpness" in browser.find_element("id", "figures").text)
            assert not browser.find_element("id", "stop").is_displayed()
            assert len(_get(url + "api/scene")["grid"]) > 4
            _screenshot(browser, "view-setup", tmp_path)
            _hidden_tab_closes_its_stream(browser, hub)
        finally:
            setup.close()


def _hidden_tab_closes_its_stream(browser: Any, hub: Any) -> None:
    """Another tab in front hides the page: it closes its push channel (the server then
    encodes nothing for it), and opens it again, drawing new images, when shown."""
    page = browser.current_window_handle
    poll("the page's push channel", lambda: hub.clients == 1)
    browser.switch_to.new_window("tab")
    try:
        poll("the hidden page to close its push channel", lambda: hub.clients == 0)
    finally:
        browser.close()
        browser.switch_to.window(page)
    shown = _attr(browser, "image", "data-frame")
    poll("the page, shown again, to reconnect", lambda: hub.clients == 1)
    poll("a newer image once shown", lambda: _attr(browser, "image", "data-frame") > shown)
