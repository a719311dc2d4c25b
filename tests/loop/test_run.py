"""End to end: `gpibot run` on the simulated bench (real time, short), then `gpibot replay`.

The bench is the real stack: the synthetic camera, the tracker, the controller, the link
over the fake robot's byte protocol, the session log. Runs are a few seconds of driving.
"""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io
from click.testing import CliRunner
from testkit import SHORT_RUN, as_options, poll, require_pty

from gpibot.cli import cli
from gpibot.log import read_session
from gpibot.log import schemas as topics
from gpibot.loop.config import RunConfig
from gpibot.loop.priority import realtime
from gpibot.vision.calibration import FloorCalibration, save_floor
from gpibot.vision.render import OUT_OF_VIEW, RenderConfig, SyntheticCamera

REPO = Path(__file__).resolve().parents[2]
SHORT = as_options((*SHORT_RUN, "settle_s=1", "safety.lost_link_s=1.0",
                    # On a loaded machine the fake robot's interpreter can take over the
                    # default 2 s to answer the handshake; these tests are about what
                    # follows it.
                    "link.handshake_timeout_s=10"))


def _run(args: list[str]) -> tuple[int, dict, str]:
    result = CliRunner().invoke(cli, ["run", *args, "--json", "--quiet"])
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        result.output
    assert result.stdout.startswith("{"), f"exit {result.exit_code}: {result.output}"
    return result.exit_code, json.loads(result.stdout), result.stderr


@pytest.fixture(scope="module")
def session_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("run") / "s.mcap"
    code, summary, stderr = _run(["--duration", "3", "--log", str(path), "--trajectory",
                                  "circle", "--video", "--status", *SHORT,
                                  # The defaults: calibrated from rendered views, as a user
                                  # would, and the camera latency measured by a robot step.
                                  "--set", "sim.calibration=rendered",
                                  "--set", "camera.latency_s=auto"])
    assert code == 0, summary["ended"]
    # The status line: rewritten in place with a carriage return.
    assert "\r" in stderr and " fps " in stderr and "rtt" in stderr, stderr
    return path, summary


def test_run_summary_has_the_documented_fields(session_log: tuple[Path, dict]) -> None:
    path, s = session_log
    assert s["ended"].startswith("finished") and not s["safety_stop"]
    assert s["frames"] > 60  # 3 s at 30 fps, less start-up and scheduling
    for key in ("mean", "rms", "max"):
        assert key in s["tracking_error_mm"]
    assert s["latency_ms"]["p50"] is not None and s["latency_ms"]["p95"] >= s["latency_ms"]["p50"]
    link = s["link"]
    assert link["frames_sent"] >= link["frames_acked"] > 50
    assert link["check_failures"] == 0
    assert "dropped_frames" in s and s["log"] == str(path)
    # The camera's latency was measured by the robot step (the bench delays frames 30 ms
    # from exposure to arrival and does not tell the loop).
    cam = s["camera"]
    assert cam["latency_source"] == "robot step" and cam["latency_spread_s"] >= 0
    assert 0 < cam["latency_s"] < 0.5 and cam["stale_frames"] >= 0
    assert cam["measured_fps"] > 0 and cam["fourcc"] == ""
    with realtime(RunConfig().realtime_priority) as expected:  # what this machine permits
        pass
    assert s["scheduling"] == expected


def test_log_holds_every_channel_config_and_version(session_log: tuple[Path, dict]) -> None:
    path, s = session_log
    log = read_session(path)
    assert log.problem is None and log.complete
    for topic in (topics.FRAME, topics.MEASUREMENT, topics.CONTROL_INPUT, topics.COMMAND,
                  topics.ESTIMATE, topics.REFERENCE, topics.TRUTH, topics.LINK_ACK,
                  topics.LINK_STATS, topics.EVENT):
        assert log.topic(topic), topic
    assert len(log.topic(topics.COMMAND)) == s["frames"]
    kinds = [e["kind"] for e in log.topic(topics.EVENT)]
    assert kinds[:9] == ["start", "camera", "scheduling", "link", "detect", "clutch",
                         "camera latency", "gains", "go"]
    assert kinds[-1] == "stop"
    assert "trajectory:" in log.config_text() and log.metadata["gpibot"]["version"]
    assert b"floor:" in log.attachments["floor.yaml"]
    image = log.topic(topics.IMAGE)[0]
    assert image["format"] == "jpeg"
    pixels = cv2.imdecode(np.frombuffer(base64.b64decode(image["data"]), np.uint8),
                          cv2.IMREAD_COLOR)
    assert pixels.shape == (288, 352, 3)
    # Every command names its frame, and acknowledgements name the frame they came from.
    frames = {c["frame"] for c in log.topic(topics.COMMAND)}
    acked = {a["frame"] for a in log.topic(topics.LINK_ACK) if a["frame"] is not None}
    assert acked and acked <= frames
    f = log.topic(topics.FRAME)[10]
    assert f["t_capture"] <= f["t_available"] <= f["t_start"] <= f["t_tracked"] \
        <= f["t_controlled"] <= f["t_sent"]


def test_gains_come_from_the_measured_start_sequence(session_log: tuple[Path, dict]) -> None:
    # While the robot is held still the start sequence measures frame interval, latency
    # (camera + link round trip) and position noise, chooses auto gains from them, and logs
    # both; the summary carries the same record.
    path, s = session_log
    event = next(e for e in read_session(path).topic(topics.EVENT) if e["kind"] == "gains")
    gains = event["data"]
    assert gains["mode"] == "auto" and gains == s["gains"]
    c = gains["conditions"]
    # The synthetic camera runs at 30 fps; a loaded machine skips frames.
    assert 1 / 40 < c["frame_interval_s"] < 0.5
    # Too few still frames on a busy machine fall back to the configured 2 mm.
    assert 0 < c["latency_s"] < 2 and 0 <= c["noise_m"] <= 0.002
    assert 0.2 <= gains["rule"]["scale"] <= 1.0


def test_replay_reproduces_the_logged_commands(session_log: tuple[Path, dict],
                                               tmp_path: Path) -> None:
    path, s = session_log
    plot, mat = tmp_path / "r.png", tmp_path / "r.mat"
    result = CliRunner().invoke(cli, ["replay", str(path), "--json", "--plot", str(plot),
                                      "--export", "mat", "--out", str(mat)])
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    assert r["frames"] == s["frames"]
    assert r["max_command_diff"] <= 1e-9 and r["pulse_mismatches"] == 0 and r["reproduces_log"]
    assert r["gains_match_log"] and r["gains"]["conditions"] == s["gains"]["conditions"]
    assert r["tracking_error_mm"]["mean"] is not None
    assert plot.stat().st_size > 10_000
    m = scipy.io.loadmat(mat)
    assert m["left"].shape == (s["frames"], 1) and "config" in m


def test_replay_with_other_gains_changes_the_commands(session_log: tuple[Path, dict],
                                                      tmp_path: Path) -> None:
    path, _ = session_log
    out = tmp_path / "r.csv"
    result = CliRunner().invoke(cli, ["replay", str(path), "--json", "--set",
                                      "controller.compensator.wn1=2.6", "--export", "csv",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    assert r["max_command_diff"] > 1e-3 and not r["reproduces_log"]
    header = out.read_text().splitlines()[0].split(",")
    assert header[:3] == ["frame", "t", "age"] and "left_logged" in header


def test_a_reference_too_fast_for_the_gains_is_refused_before_go(tmp_path: Path) -> None:
    # Poles a tenth of the paper's cannot follow the rose: refused after the clutch, before
    # controller time starts, with the slower time scale that would fit.
    path = tmp_path / "slow.mcap"
    result = CliRunner().invoke(cli, ["run", "--duration", "3", "--log", str(path), "--quiet",
                                      *SHORT, "--set", "controller.gains=fixed",
                                      "--set", "controller.compensator.wn1=0.18",
                                      "--set", "controller.compensator.wn2=0.19"])
    assert result.exit_code == 2, result.output
    assert "faster than the loop follows" in result.output
    assert "the largest omega that fits" in result.output
    kinds = [e["kind"] for e in read_session(path).topic(topics.EVENT)]
    assert "clutch" in kinds and "go" not in kinds


def test_bad_config_names_file_key_and_expectation(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller:\n  wheel_radius_m: -0.03\n")
    result = CliRunner().invoke(cli, ["run", "--config", str(bad)])
    assert result.exit_code == 2
    assert f"{bad}: controller.wheel_radius_m: expected a number > 0, got -0.03" in result.output
    bad.write_text("camera:\n  fsp: 30\n")
    result = CliRunner().invoke(cli, ["run", "--config", str(bad)])
    assert result.exit_code == 2 and "camera.fsp: unknown key" in result.output
    result = CliRunner().invoke(cli, ["run", "--set", "time_quantum_s=0.001"])
    assert result.exit_code == 2 and "time_quantum_s: expected a power of two" in result.output
    result = CliRunner().invoke(cli, ["run", "--port", "/dev/ttyUSB9"])
    assert result.exit_code == 2 and "link.url" in result.output


def test_link_loss_stops_the_robot_and_exits_cleanly(tmp_path: Path) -> None:
    path = tmp_path / "lost.mcap"
    # The fake robot's link goes down 1 s after the robot first drives and stays down for
    # 3 s: counted from an event of the session, not from when the port opened, so a start
    # sequence slowed by a loaded machine cannot move the drop before go.
    code, s, _ = _run(["--duration", "10", "--log", str(path), *SHORT,
                       "--set", "sim.faults.disconnect_every_s=1",
                       "--set", "sim.faults.disconnect_for_s=3",
                       "--set", "sim.faults.disconnect_from=drive"])
    assert code == 1 and s["safety_stop"] and s["ended"].startswith("lost link"), s["ended"]
    log = read_session(path)
    assert log.problem is None and log.complete  # closed properly
    kinds = [e["kind"] for e in log.topic(topics.EVENT)]
    assert "go" in kinds and kinds[-1] == "stop", kinds
    assert "lost link" in log.topic(topics.EVENT)[-1]["message"]
    # The robot drove before the drop: commands other than stop were acknowledged.
    assert any((a["left_pulse"], a["right_pulse"]) != (750, 750)
               for a in log.topic(topics.LINK_ACK))


def _spawn(log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "gpibot.cli", "run", "--duration", "20",
                             "--log", str(log), "--json", "--status", *SHORT],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=REPO)


def _wait_for_go(proc: subprocess.Popen, timeout_s: float = 30.0) -> float:
    """Read the child's stderr until the "go:" line; return when it came (monotonic)."""
    deadline = time.monotonic() + timeout_s
    assert proc.stderr is not None
    seen = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if line.startswith("go:"):
            return time.monotonic()
        seen.append(line)
        if not line and proc.poll() is not None:
            break
    proc.kill()
    pytest.fail(f"gpibot run did not reach go: {''.join(seen)}{proc.stderr.read()}")


def _wait_until_driven(proc: subprocess.Popen, driven_s: float, timeout_s: float = 60.0
                       ) -> None:
    """Read the child's status line (rewritten after a carriage return twice a second) until
    it reports `driven_s` seconds since go on its own clock: a blocking read of the child's
    progress, not a sleep. The child is killed if that takes over `timeout_s`."""
    assert proc.stderr is not None
    watchdog = threading.Timer(timeout_s, proc.kill)
    watchdog.start()
    try:
        line = ""
        while (char := proc.stderr.read(1)) != "":
            if char not in "\r\n":
                line += char
                continue
            m = re.match(r"t\s+([\d.]+)/", line)
            if m and float(m.group(1)) >= driven_s:
                return
            line = ""
    finally:
        watchdog.cancel()
    pytest.fail(f"gpibot run ended before {driven_s:g} s driven: exit {proc.poll()}")


def _frames_on_disk(log: Path) -> list[dict]:
    """The /frame records a reader finds in the log now, while its writer still runs."""
    return read_session(log).topic(topics.FRAME) if log.exists() else []


def _wait_until_on_disk(proc: subprocess.Popen, log: Path, count: int,
                        timeout_s: float = 60.0) -> list[dict]:
    """Wait until the child's log holds `count` frames on disk (the writer closes a chunk
    every 0.5 s of its own clock, later on a loaded machine): a condition, polled, with a
    bound after which the child is killed."""
    def enough() -> list[dict] | None:
        frames = _frames_on_disk(log)
        assert len(frames) >= count or proc.poll() is None, (
            f"gpibot run ended (exit {proc.poll()}) with {len(frames)} frames on disk")
        return frames if len(frames) >= count else None

    return poll(f"{count} frames in the log on disk", enough, timeout_s, 0.05)


def test_sigkill_mid_run_leaves_a_log_replay_reads(tmp_path: Path) -> None:
    log = tmp_path / "killed.mcap"
    proc = _spawn(log)
    try:
        _wait_for_go(proc)
        _wait_until_driven(proc, 2.0)
        # Kill once the log on disk holds frames of the drive, whatever the machine's load
        # did to the writer's pace; what was on disk then must survive and replay.
        before = _wait_until_on_disk(proc, log, 30)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        proc.kill()
    session = read_session(log)
    assert session.problem is not None and "truncated" in session.problem
    after = session.topic(topics.FRAME)
    assert len(after) >= len(before)
    assert [f["frame"] for f in after[:len(before)]] == [f["frame"] for f in before]
    result = CliRunner().invoke(cli, ["replay", str(log), "--json"])
    assert result.exit_code == 3, result.output  # replayed, but not the whole log
    r = json.loads(result.stdout)
    assert r["max_command_diff"] <= 1e-9 and not r["log_intact"]
    assert r["frames"] > 0


def test_sigterm_stops_the_robot_and_closes_the_log(tmp_path: Path) -> None:
    log = tmp_path / "term.mcap"
    proc = _spawn(log)
    try:
        _wait_for_go(proc)
        _wait_until_driven(proc, 1.0)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=15)
    finally:
        proc.kill()
    assert proc.returncode == 0
    summary = json.loads(out)
    assert summary["ended"].startswith("interrupted") and summary["frames"] > 10
    session = read_session(log)
    assert session.problem is None and session.topic(topics.EVENT)[-1]["kind"] == "stop"


@pytest.fixture(params=["fakebot", "pty"])
def robot_port(request: pytest.FixtureRequest) -> Iterator[str]:
    """A robot port: the in-process fake robot, or `gpibot fake-robot --pty` in its own
    process behind a real pseudo-terminal (termios, the kernel's tty layer)."""
    if request.param == "fakebot":
        yield "fakebot://"
        return
    require_pty()
    robot = subprocess.Popen([sys.executable, "-m", "gpibot.cli", "fake-robot", "--pty"],
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert robot.stdout is not None
        path = robot.stdout.readline().strip()
        assert path.startswith("/dev/"), path
        yield path
    finally:
        robot.send_signal(signal.SIGTERM)
        try:
            robot.wait(timeout=5)
        finally:
            robot.kill()


@pytest.fixture(scope="module")
def vanishing_marker(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """An image folder (the marker in view for 3 s at 30 fps, then gone) and the floor
    calibration file of its camera."""
    tmp = tmp_path_factory.mktemp("vanish")
    camera = SyntheticCamera(RenderConfig(supersample=1, marker_supersample=2, clutter=0))
    frames = tmp / "frames"
    frames.mkdir()
    for k in range(150):
        pose = (0.1, 0.05, 0.3) if k < 90 else OUT_OF_VIEW
        cv2.imwrite(str(frames / f"{k:04d}.png"), camera.render(pose, k / 30, frame_index=k).image)
    floor = tmp / "floor.yaml"
    save_floor(floor, FloorCalibration(camera.intrinsics, camera.pose))
    return frames, floor


def test_lost_tracking_stops_the_robot(tmp_path: Path, robot_port: str,
                                       vanishing_marker: tuple[Path, Path]) -> None:
    """A real-camera configuration: an image folder, a floor calibration file, a fake robot
    without a plant."""
    frames, floor = vanishing_marker
    path = tmp_path / "lost.mcap"
    settings = [f"camera.floor={floor}", "trajectory.kind=line", "arena_m=[-1, 1, -1, 1]",
                "trajectory.line.start_m=[0.1, 0.05]", "trajectory.line.end_m=[0.6, 0.05]"]
    code, s, _ = _run(["--camera", str(frames), "--port", robot_port, "--duration", "20",
                       "--log", str(path), *SHORT,
                       *(arg for item in settings for arg in ("--set", item))])
    assert code == 1 and s["safety_stop"] and s["ended"].startswith("lost tracking"), s["ended"]
    assert s["frames_tracked"] > 30 and s["tracking_error_source"] == "measurement"
    events = read_session(path).topic(topics.EVENT)
    assert events[-1]["kind"] == "stop" and "lost tracking" in events[-1]["message"]
