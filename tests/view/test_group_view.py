"""The page with several robots, in headless Chromium: every robot drawn, the safety layer's
interventions marked and counted, a robot menu for the figures, one Stop for all.

The hub is fed exactly what the group's loop gives it (one frame per robot per camera frame,
each with its robot and whether the layer steered it), over the synthetic camera's floor
calibration; each frame is published once the previous one has reached the hub.

Set GPIBOT_SCREENSHOTS=DIR to keep the screenshot (docs/view.md shows it).
"""

from __future__ import annotations

import json
import math
import os
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
from testkit import poll

from gpibot.view.hub import ViewHub
from gpibot.view.serve import serve_view
from gpibot.view.setup import CameraSetup
from gpibot.view.snapshot import ViewFrame, pixels

ROBOTS = 4
FRAMES = 60
STEERED = {2: range(10, 15), 3: range(20, 10**6)}
"""Robot -> the frames on which the safety layer changed its input."""
ARENA = (-0.6, 0.6, -0.5, 0.5)
"""What the setup's synthetic camera sees of the floor (m), about its centre."""

RED_PIXELS = """
const c = document.getElementById('image'), d = c.getContext('2d')
  .getImageData(0, 0, c.width, c.height).data;
let n = 0;
for (let i = 0; i < d.length; i += 4) if (d[i] > 200 && d[i + 1] < 40 && d[i + 2] < 40) n++;
return n;
"""


def _get(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def _frame(setup: CameraSetup, frame: int, robot: int, image: np.ndarray) -> ViewFrame:
    """Robot `robot` on its own circle in its quadrant of `ARENA`, at frame `frame`."""
    t = frame / 30
    centre = (-0.3 + 0.6 * ((robot - 1) % 2), -0.25 + 0.5 * ((robot - 1) // 2))
    a = 0.5 * t + robot
    reference = (centre[0] + 0.1 * math.cos(a), centre[1] + 0.1 * math.sin(a))
    truth = (reference[0] + 0.003 * robot, reference[1])
    vf = ViewFrame(frame=frame, t=t, image=image, driving=True, found=True, measured=truth,
                   truth=truth, reference=reference, estimate=truth,
                   tracking_error_mm=3.0 * robot, wheel_rad_s=(1.0 * robot, 1.5),
                   pulses=(760 + robot, 740), latency_ms=60.0, host_ms=2.0, robot=robot,
                   intervened=frame in STEERED.get(robot, ()), connected=True)
    px = pixels(setup.floor, [truth])
    vf.marker_px = px[0] if px else None
    vf.project_paths(setup.floor)
    return vf


def _publish(hub: ViewHub, setup: CameraSetup, frames: range) -> None:
    h, w = setup.source.size[1], setup.source.size[0]
    image = np.full((h, w, 3), 40, np.uint8)
    for frame in frames:
        for robot in range(1, ROBOTS + 1):
            hub.publish(_frame(setup, frame, robot, image))
        poll(f"frame {frame} at the hub", lambda f=frame: all(
            r in hub.robots and hub.robots[r].frame == f for r in range(1, ROBOTS + 1)))


def test_the_page_shows_every_robot_and_the_interventions(browser: Any,
                                                           tmp_path: Path) -> None:
    setup = CameraSetup.open(None, width=352, height=288)
    stops: list[bool] = []
    lines: list[str] = []
    try:
        with serve_view("127.0.0.1:0", False, "run", on_stop=lambda: stops.append(True),
                        arena_m=ARENA, echo=lines.append, floor=setup.floor,
                        size=setup.source.size) as hub:
            assert hub is not None
            url = lines[0].removeprefix("view: ")
            browser.get(url)
            poll("the page's push channel", lambda: hub.clients == 1)
            _publish(hub, setup, range(0, 10))
            poll("an image", lambda: int(browser.find_element(
                "id", "image").get_attribute("data-frame")) >= 0)
            poll("the robot menu", lambda: browser.find_element("id", "robot").is_displayed())
            assert browser.execute_script(RED_PIXELS) == 0  # nobody steered yet
            _publish(hub, setup, range(10, FRAMES))
            # Pushes are paced during a run; a message goes at once, with the newest state.
            hub.event("all frames published")

            state = _get(url + "api/state")
            assert [r["robot"] for r in state["robots"]] == [1, 2, 3, 4]
            assert [r["interventions"] for r in state["robots"]] == [0, 5, 40, 0]
            assert [r["intervened"] for r in state["robots"]] == [False, False, True, False]
            assert state["robot"] == 1 and state["tracking_error_mm"] == 3.0

            figures = poll("robot 3 steered now", lambda: "40 safety interventions (now)" in (
                t := browser.find_element("id", "figures").text) and t)
            assert "robot 2" in figures and "5 safety interventions" in figures
            assert "shown below robot 1" in figures
            # Every robot's tracking error on one plot: all frames of all four.
            poll("every robot's errors plotted", lambda: int(browser.find_element(
                "id", "plot-error").get_attribute("data-points")) == ROBOTS * FRAMES)
            # The run goes on (robot 3 still steered): a newer image, with the marks.
            more = iter(range(FRAMES, 10**6))

            def marked() -> bool:
                _publish(hub, setup, range(next(more), 10**6)[:1])
                drawn = int(browser.find_element("id", "image").get_attribute("data-frame"))
                return drawn >= FRAMES and browser.execute_script(RED_PIXELS) > 20

            poll("the red marks of the interventions", marked)
            assert browser.execute_script("return window.gpibotView.robots") == [1, 2, 3, 4]

            menu = browser.find_element("id", "robot")
            assert [o.text for o in menu.find_elements("tag name", "option")] == [
                f"robot {k}" for k in range(1, ROBOTS + 1)]
            browser.execute_script("const m = document.getElementById('robot');"
                                   "m.value = '2'; m.dispatchEvent(new Event('change'));")
            poll("robot 2's figures", lambda: "shown below robot 2" in browser.find_element(
                "id", "figures").text)
            poll("robot 2's wheels", lambda: "2.00 / 1.50 rad/s" in browser.find_element(
                "id", "figures").text)
            folder = Path(os.environ.get("GPIBOT_SCREENSHOTS") or tmp_path)
            folder.mkdir(parents=True, exist_ok=True)
            browser.save_screenshot(str(folder / "view-group.png"))

            buttons = browser.find_elements("css selector", "header button")
            assert [b.get_attribute("id") for b in buttons] == ["stop"]  # one Stop for all
            buttons[0].click()
            poll("the Stop to reach the session", lambda: stops)
            assert hub.stop_requested and stops == [True]
    finally:
        setup.source.close()


def test_one_robot_keeps_the_single_robot_page(browser: Any) -> None:
    """A one-robot session: no robot menu, no robots list, no group legend."""
    lines: list[str] = []
    with serve_view("127.0.0.1:0", False, "run", echo=lines.append) as hub:
        assert hub is not None
        url = lines[0].removeprefix("view: ")
        browser.get(url)
        poll("the page's push channel", lambda: hub.clients == 1)
        hub.publish(ViewFrame(frame=0, t=0.0, driving=True, found=True, reference=(0.5, 0.5)))
        poll("the state", lambda: browser.execute_script(
            "return window.gpibotView.state && window.gpibotView.state.frame === 0"))
        assert "robots" not in _get(url + "api/state")
        assert not browser.find_element("id", "robot").is_displayed()
        assert not browser.find_element("id", "legend-group").is_displayed()
