"""The host link against the fake robot over real pseudo-terminals, in real time."""

from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner
from testkit import needs_pty, poll

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.core import LinkConfig
from gpibot.link.fakebot import FakeBot, Faults
from gpibot.link.link import Link
from gpibot.link.ptyserver import PtyServer
from gpibot.link.tcpserver import TcpServer

# Nearly every test here serves the fake robot on a pty: where there is none, all skip.
pytestmark = needs_pty

ROOT = Path(__file__).resolve().parents[2]


def serve(bot: FakeBot, link: Path | None = None) -> Iterator[PtyServer]:
    server = PtyServer(bot, link=link)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop_event.set()
        thread.join(timeout=5)
        server.close()


@pytest.fixture
def faulty_robot() -> Iterator[PtyServer]:
    bot = FakeBot(faults=Faults(seed=7, corrupt=0.01, drop=0.005), start=time.monotonic())
    yield from serve(bot)


def drive(link: Link, commands: list[tuple[int, int]]) -> None:
    """Send each command once the previous one is acknowledged (or 1 s passed)."""
    for k, (left, right) in enumerate(commands):
        acked = link.stats.frames_acked
        link.send(left, right, frame_id=k)
        link.wait_acks(acked + 1, timeout_s=1.0)


def test_link_over_a_pty_with_faults(faulty_robot: PtyServer) -> None:
    bot = faulty_robot.bot
    commands = [(p.PULSE_MIN + (17 * k) % 201, p.PULSE_MAX - (29 * k) % 201) for k in range(80)]
    with Link.open(faulty_robot.path) as link:
        assert link.handshake() == p.VERSION
        drive(link, commands)
        acks = link.acks()
        stats = link.stats
    # close() stopped the robot before letting go.
    poll("a stop", lambda: bot.applied and bot.applied[-1].left == p.PULSE_STOP, 2.0)
    applied = list(bot.applied)
    steps = [p.seq_ahead(b.seq, a.seq) for a, b in itertools.pairwise(applied)]
    assert all(1 <= s <= p.SEQ_WINDOW for s in steps), "a command applied twice or out of order"
    assert {(a.seq, a.left, a.right) for a in acks} <= {(a.seq, a.left, a.right) for a in applied}
    assert stats.frames_acked > 50
    assert bot.counters.bytes_corrupted > 0 and stats.check_failures > 0
    rtt = stats.rtt_ms()
    assert 20 < rtt["p50"] < 40


def test_watchdog_stops_the_robot_when_the_host_dies() -> None:
    bot = FakeBot(start=time.monotonic())
    for server in serve(bot):
        host = subprocess.Popen([sys.executable, "-m", "gpibot.testing.watchdog_probe",
                                 server.path], cwd=ROOT, stdout=subprocess.PIPE, text=True)
        try:
            assert host.stdout.readline().strip() == "driving"
            poll("driving", lambda: bot.pulses and bot.pulses[-1].left == 850, 2.0)
            host.send_signal(signal.SIGKILL)
            host.wait(timeout=5)
        finally:
            host.kill()
        last = bot.applied[-1]
        poll("the watchdog", lambda: bot.pulses[-1].left == p.PULSE_STOP, 2.0)
        assert last.left == 850
        stop = next(x for x in bot.pulses if x.t > last.t and x.left == p.PULSE_STOP)
        # docs/protocol.md: 6 silent loops, ~0.37 s.
        assert 0.25 < stop.t - last.t < 0.5
        # The robot reports the stop in its next reply, a few ms after the first pulse.
        poll("the stop reported", lambda: bot.stopped, 1.0)
        assert bot.counters.watchdog_stops == 1


def test_reconnect_after_a_dropped_link_sends_stop_first(tmp_path: Path) -> None:
    rfcomm = tmp_path / "rfcomm0"
    faults = Faults(disconnect_every_s=0.8, disconnect_for_s=0.5)
    bot = FakeBot(faults=faults, start=time.monotonic())
    for server in serve(bot, rfcomm):
        config = LinkConfig(reconnect_s=0.05)
        with Link.open(str(rfcomm), config) as link:
            link.handshake()
            deadline = time.monotonic() + 2.4
            while time.monotonic() < deadline:
                drive(link, [(850, 650)] * 5)
            stats = link.stats
        assert server.disconnects >= 1
        outages = [(down, up) for down, up in server.outages if up < float("inf")]
    assert stats.reconnects >= 1
    applied = list(bot.applied)
    gaps = [(a, b) for a, b in itertools.pairwise(applied) if b.t - a.t > 0.4]
    # Under load a reconnect can itself be cut short before the next send() (so the frame
    # before a gap may be a stop); what must hold is that some gap interrupted driving and
    # that after every gap the first frame applied is a stop.
    # tests/link/test_fakebot.py checks the same in simulated time.
    assert any(before.left == 850 for before, _ in gaps), "no disconnect while driving"
    for _, after in gaps:
        assert (after.left, after.right) == (p.PULSE_STOP, p.PULSE_STOP)
    # The eb500's status pin followed the drop: the robot stopped at once, not after the
    # watchdog, and sent stop pulses until the link came back.
    assert bot.counters.unlinked_loops >= 1
    for down, up in outages:
        during = [x for x in bot.pulses if down + 0.05 < x.t < up]
        assert during and all((x.left, x.right) == (750, 750) for x in during)
    steps = [p.seq_ahead(b.seq, a.seq) for a, b in itertools.pairwise(applied)]
    assert all(1 <= s <= p.SEQ_WINDOW for s in steps)


def test_fake_robot_command_and_link_check() -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    gpibot = [sys.executable, "-m", "gpibot.cli"]
    robot = subprocess.Popen([*gpibot, "fake-robot", "--pty"], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        path = robot.stdout.readline().strip()
        assert path.startswith("/dev/"), path
        check = subprocess.run([*gpibot, "link", "check", path, "-n", "60", "--json",
                                "--max-p95-ms", "500", "--max-loss", "0.3"],
                               cwd=ROOT, capture_output=True, text=True, timeout=60,
                               check=False)
        assert check.returncode == 0, check.stdout + check.stderr
        report = json.loads(check.stdout)
        assert report["ok"] and report["firmware_version"] == p.VERSION
        assert report["frames_acked"] >= 60 and report["frames_sent"] >= 60
        assert set(report["rtt_ms"]) == {"p50", "p95", "max"}
        assert report["check_failures"] == 0
        robot.send_signal(signal.SIGTERM)
        _, err = robot.communicate(timeout=5)
        assert robot.returncode == 0
        assert "fake robot: loops" in err and "Traceback" not in err
    finally:
        robot.kill()


def test_link_over_tcp_with_socket_url() -> None:
    bot = FakeBot(faults=Faults(seed=4, corrupt=0.005), start=time.monotonic())
    server = TcpServer(bot)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        with Link.open(server.url) as link:
            assert link.handshake() == p.VERSION
            drive(link, [(800, 700)] * 30)
            stats = link.stats
    finally:
        server.stop_event.set()
        thread.join(timeout=5)
        server.close()
    assert stats.frames_acked >= 25
    assert bot.applied[-1].left == p.PULSE_STOP  # close() stopped it
    steps = [p.seq_ahead(b.seq, a.seq) for a, b in itertools.pairwise(bot.applied)]
    assert all(1 <= s <= p.SEQ_WINDOW for s in steps)


def test_tcp_server_survives_a_client_reset() -> None:
    bot = FakeBot(start=time.monotonic())
    server = TcpServer(bot)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        rude = socket.create_connection(server.address)
        rude.sendall(b"\x00" * 8)
        poll("the first client", lambda: server.clients == 1, 2.0)
        # SO_LINGER 0: close() sends a reset; the server's read then fails with ECONNRESET.
        rude.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        rude.close()
        # (If the reset is first seen by a write, the read sees end of file instead: the
        # server must survive both.)
        with Link.open(server.url) as link:
            assert link.handshake(timeout_s=2.0) == p.VERSION
        assert thread.is_alive() and server.clients == 2
    finally:
        server.stop_event.set()
        thread.join(timeout=5)
        server.close()


def test_pty_link_never_replaces_what_it_did_not_make(tmp_path: Path) -> None:
    precious = tmp_path / "rfcomm0"
    precious.write_text("not a pty")
    other = tmp_path / "elsewhere"
    other.symlink_to(precious)
    for path in (precious, other):
        with pytest.raises(GpibotError, match="something is already there"):
            PtyServer(FakeBot(), link=path)
    assert precious.read_text() == "not a pty" and other.is_symlink()
    with pytest.raises(GpibotError, match="cannot make the symlink: No such file"):
        PtyServer(FakeBot(), link=tmp_path / "missing" / "rfcomm0")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["elsewhere", "rfcomm0"]


def test_pty_link_replaces_a_stale_pty_link_and_removes_only_its_own(tmp_path: Path) -> None:
    link = tmp_path / "rfcomm0"
    first = PtyServer(FakeBot(), link=link)
    first._close()  # an earlier server that died without cleaning up
    second = PtyServer(FakeBot(), link=link)
    assert os.readlink(link) == os.ttyname(second._slave)
    second.close()
    assert not os.path.lexists(link)
    third = PtyServer(FakeBot(), link=link)
    link.unlink()
    link.write_text("put here by someone else")
    third.close()
    assert link.read_text() == "put here by someone else"
    assert [x.name for x in tmp_path.iterdir()] == ["rfcomm0"]  # no temporary names left


def test_fake_robot_refuses_bad_link_paths_and_options(tmp_path: Path) -> None:
    precious = tmp_path / "device"
    precious.write_text("x")
    runner = CliRunner()
    for args, message in (
            (["--pty", "--link", str(precious)], "refusing to replace it"),
            (["--pty", "--link", str(tmp_path / "no" / "link")], "No such file or directory"),
            (["--tcp", "0", "--disconnect-every", "2"], "work with --pty only"),
            (["--tcp", "0", "--link", str(tmp_path / "l")], "work with --pty only"),
            (["--pty", "--delay-ms", "nan"], "not a finite number"),
            (["--pty", "--jitter-ms", "-1"], "Invalid value for '--jitter-ms'"),
            (["--pty", "--burst-ms", "inf"], "Invalid value for '--burst-ms'"),
            (["--pty", "--connect-after", "-2"], "Invalid value for '--connect-after'")):
        result = runner.invoke(cli, ["fake-robot", *args])
        assert result.exit_code == 2, (args, result.output)
        assert message in result.output and "Traceback" not in result.output, result.output
    assert precious.read_text() == "x" and not (tmp_path / "l").exists()
