"""`gpibot camera latency` in a real browser (headless Chromium): the page flips at the
host's due times, and the whole measurement finds the delay of a camera that watches it.

The camera here is a `FrameSource` that films the page as the page says it painted: each
frame is exposed at its time on the session clock and shows the patch white if the last
flip the page reported before then turned it white; it arrives `DELAY_S` later (later still
when its thread wakes up late on a loaded machine: the truth is the age it measured), stamped
on arrival as a real camera's frame is. The host's clock is offset by an hour from the
browser's, so a page that did not synchronise its clock would paint nowhere near the due
times.
"""

from __future__ import annotations

import http.client
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import click
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from testkit import SHORT_RUN, as_options, poll

from gpibot.cli import cli
from gpibot.clock import now
from gpibot.view import flash as flash_page
from gpibot.view.flash import FlashSession, Paints, serve
from gpibot.view.hub import ViewHub
from gpibot.view.server import ViewServer
from gpibot.vision import camera as camera_module
from gpibot.vision.camera import Frame, FrameSource
from gpibot.vision.flash_latency import FlashResult, fragment_text

DELAY_S = 0.15
FPS = 30.0


def host_clock() -> float:
    """The session clock an hour ahead of the browser's, s."""
    return now() + 3600.0


class ScreenCamera(FrameSource):
    """A live camera filming the page's patch (see the module docstring): 64x48 grey frames,
    the patch in the middle, seeded noise."""

    live = True

    def __init__(self, session: FlashSession, delay_s: float) -> None:
        super().__init__("screen://", FPS, None)
        self.session, self.delay_s = session, delay_s
        self._clock = session.clock
        self._rng = np.random.default_rng(5)
        self._room = self._rng.uniform(60, 140, (48, 64))
        self._exposed = self._clock()
        self._ages: list[float] = []

    @property
    def true_latency_s(self) -> float | None:
        """The frames' median age at their stamps (s): `delay_s`, and on a loaded machine
        the time the camera's own thread took to wake up."""
        return float(np.median(self._ages)) if self._ages else None

    @property
    def size(self) -> tuple[int, int]:
        return 64, 48

    def _next(self) -> Frame | None:
        self._exposed += self.period_s
        while (wait := self._exposed + self.delay_s - self._clock()) > 0:
            time.sleep(wait)  # the camera's own pace: its frame is not there before
        paints = self.session.paints()
        before = paints.painted <= self._exposed
        white = bool(paints.white[before][-1]) if before.any() else False
        image = self._room + self._rng.normal(0, 2.0, self._room.shape)
        image[12:36, 20:44] = (200.0 if white else 30.0) + self._rng.normal(0, 2.0, (24, 24))
        t = self._clock()
        self._ages.append(t - self._exposed)
        return Frame(np.clip(image, 0, 255).astype(np.uint8), t, 0)

    def close(self) -> None:
        pass


def _start(browser: Any, url: str) -> None:
    browser.get(url)
    poll("the page's clock", lambda: "ready" in browser.find_element("id", "status").text)
    browser.find_element("id", "start").click()


def test_the_page_flips_at_the_hosts_due_times(browser: Any) -> None:
    session = FlashSession(12, 0.25, clock=host_clock, seed=1)
    server = ViewServer(ViewHub("flash"), "127.0.0.1", 0, flash=session)
    server.start()
    try:
        _start(browser, server.url_of("flash.html"))
        assert session.all_painted.wait(30), session.paints().describe()
        paints = session.paints()
        late = paints.painted - paints.due
        print(paints.describe())
        assert paints.due.size == 12
        # A 60 Hz page paints within half a frame of the due time, its clock within half a
        # round trip; 0.1 s leaves room for a loaded machine, an hour's offset does not.
        assert np.all(np.abs(late) < 0.1), late
        assert browser.find_element("id", "patch").get_attribute("data-flip") == "11"
        assert "done" in browser.find_element("id", "status").text
    finally:
        server.close()


def test_the_measurement_finds_the_delay_of_a_camera_watching_the_page(browser: Any) -> None:
    session = FlashSession(20, 0.3, clock=host_clock, seed=2)
    camera = ScreenCamera(session, DELAY_S)
    lines: list[str] = []
    out: list[tuple[FlashResult, Paints]] = []
    run = threading.Thread(target=lambda: out.append(serve(
        camera, session, "127.0.0.1:0", False, stop=threading.Event(), say=lines.append,
        start_timeout_s=60)))
    run.start()
    try:
        url = poll("the page's address", lambda: lines)[0].removeprefix("flash: ")
        _start(browser, url)
    finally:
        run.join(60)
    result, paints = out[0]
    fragment = fragment_text(result, camera.url, "latency.yaml")
    truth = camera.true_latency_s
    assert truth is not None
    print(result.describe(), paints.describe(), f"true age {1e3 * truth:.1f} ms "
          f"({camera.stats.stale} stale frames passed over)", fragment, sep="\n")
    assert result.seen == 20
    # The frames are 33 ms apart: over 20 flips the median errs by 0.11 frames (1 sd) when
    # the browser paints on time. Beside another test worker the page's reported paint
    # times have been 13 ms off; a frame's bound still fails an estimator that loses or
    # gains a frame, or ignores the paint times (150 ms off).
    assert result.estimate.latency_s == pytest.approx(truth, abs=1 / FPS)
    assert truth == pytest.approx(DELAY_S, abs=0.05)  # the camera kept near its pace
    assert result.patch_share == pytest.approx(24 * 24 / (64 * 48))
    assert yaml.safe_load(fragment) == {"camera": {"latency_s": round(
        result.estimate.latency_s, 4), "latency_source": "screen flash"}}


def test_the_command_measures_a_camera_watching_the_page_and_the_run_takes_it(
        browser: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`gpibot camera latency SOURCE --out F --json` through click, in this process, the
    camera being `ScreenCamera` (what the command opens as SOURCE: no physical camera), and
    then `gpibot run --config F`, which reports the flash as its latency's source."""
    sessions: list[FlashSession] = []
    cameras: list[ScreenCamera] = []
    said: list[str] = []

    class ClockedSession(FlashSession):
        def __init__(self, flips: int, interval_s: float) -> None:
            super().__init__(flips, interval_s, clock=host_clock, seed=3)
            sessions.append(self)

    def open_screen(url: str, **_: Any) -> ScreenCamera:
        assert url == "screen://"
        cameras.append(ScreenCamera(sessions[0], DELAY_S))
        return cameras[0]

    echo = click.echo

    def heard(message: Any = None, *args: Any, **kwargs: Any) -> None:
        said.append(str(message))
        echo(message, *args, **kwargs)

    monkeypatch.setattr(flash_page, "FlashSession", ClockedSession)
    monkeypatch.setattr(camera_module, "open_source", open_screen)
    monkeypatch.setattr(click, "echo", heard)
    # The command takes the signals, which only the main thread may: the browser is driven
    # from another.
    page = threading.Thread(target=lambda: _start(browser, poll(
        "the page's address", lambda: [m for m in said if m.startswith("flash: ")]
    )[0].removeprefix("flash: ")))
    page.start()
    out = tmp_path / "latency.yaml"
    try:
        result = CliRunner().invoke(cli, ["camera", "latency", "screen://", "--flips", "20",
                                          "--interval", "0.3", "--out", str(out), "--json"])
    finally:
        page.join(60)
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    truth = cameras[0].true_latency_s
    assert truth is not None
    assert report["seen"] == 20 and report["latency_source"] == "screen flash"
    assert report["latency_s"] == pytest.approx(truth, abs=1 / FPS)  # as the test above
    assert report["stamps"] == "host" and report["out"] == str(out)
    fragment = yaml.safe_load(out.read_text())
    assert fragment == {"camera": {"latency_s": round(report["latency_s"], 4),
                                   "latency_source": "screen flash"}}

    monkeypatch.undo()
    run = CliRunner().invoke(cli, ["run", "--config", str(out), "--duration", "1", "--log", "",
                                   "--json", "--quiet",
                                   *as_options(o for o in SHORT_RUN
                                               if not o.startswith("camera.latency_s"))])
    assert run.exit_code == 0, run.output
    camera = json.loads(run.stdout)["camera"]
    assert camera["latency_source"] == "screen flash"
    assert camera["latency_s"] == fragment["camera"]["latency_s"]


def test_a_camera_that_does_not_see_the_screen_gets_one_line_and_no_fragment(
        browser: Any, tmp_path: Path) -> None:
    out = tmp_path / "latency.yaml"
    small = tmp_path / "small.yaml"  # the synthetic camera keeps its rate on a loaded machine
    small.write_text("camera: {width: 96, height: 72}\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "gpibot.cli", "camera", "latency", "sim://", "--flips", "10",
         "--interval", "0.25", "--config", str(small), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert proc.stderr is not None
    line = proc.stderr.readline()
    assert line.startswith("flash: http://127.0.0.1:"), line
    _start(browser, line.split()[1])
    _, err = proc.communicate(timeout=60)
    print(err)
    assert proc.returncode == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith("Error: no flips seen: ") and "point the camera at" in last
    assert "Traceback" not in err and not out.exists()


def _request(port: int, method: str, path: str, body: bytes | None = None,
             headers: dict[str, str] | None = None) -> tuple[int, Any]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        r = conn.getresponse()
        return r.status, json.loads(r.read()) if "json" in r.getheader("Content-Type", "") \
            else None
    finally:
        conn.close()


def test_the_flash_endpoints_exist_only_for_a_flash_session_and_check_what_they_get() -> None:
    plain = ViewServer(ViewHub("setup"), "127.0.0.1", 0)
    session = FlashSession(10, 0.5, clock=host_clock)
    flash = ViewServer(ViewHub("flash"), "127.0.0.1", 0, flash=session)
    plain.start()
    flash.start()
    try:
        for path in ("/flash.html", "/api/flash/clock"):
            assert _request(plain.port, "GET", path)[0] == 404
        assert _request(flash.port, "GET", "/flash.html")[0] == 200
        status, clock = _request(flash.port, "GET", "/api/flash/clock")
        assert status == 200 and abs(clock["t"] - host_clock()) < 5
        due = _request(flash.port, "POST", "/api/flash/start")[1]["due"]
        assert len(due) == 10 and due[0] > clock["t"]
        for body, says in ((b"{", "expected"), (b'{"flip": 10, "t": 1, "rtt": 0}', "no flip"),
                           (json.dumps({"flip": 0, "t": due[0] + 5, "rtt": 0}).encode(),
                            "not near its due time")):
            status, answer = _request(flash.port, "POST", "/api/flash/painted", body)
            assert status == 400 and says in answer["error"]
        good = json.dumps({"flip": 0, "t": due[0], "rtt": 0.001}).encode()
        origin = {"Origin": "http://evil.example"}
        assert _request(flash.port, "POST", "/api/flash/painted", good, origin)[0] == 403
        assert session.paints().due.size == 0
        assert _request(flash.port, "POST", "/api/flash/painted", good)[0] == 200
        assert session.paints().painted.tolist() == [due[0]]
    finally:
        plain.close()
        flash.close()


@pytest.mark.parametrize(("args", "says"), [
    (["sim://", "--out", "{file}/latency.yaml"], "--out {file}/latency.yaml: {file} is a file"),
    (["no-such-camera"], "no camera, file or folder called 'no-such-camera'"),
    (["sim://", "--view", "0.0.0.0:0"], "--view-public"),
])
def test_bad_input_is_one_line_before_anything_is_served(tmp_path: Path, args: list[str],
                                                         says: str) -> None:
    afile = tmp_path / "a.txt"
    afile.write_text("")
    result = CliRunner().invoke(cli, ["camera", "latency", *(a.format(file=afile)
                                                             for a in args)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and "flash: http" not in result.output
    assert says.format(file=afile) in result.output.strip().splitlines()[-1]
