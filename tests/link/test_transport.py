"""Opening ports: fakebot://, loop://, socket://, real paths, and clear errors for bad ones."""

from __future__ import annotations

import random
import socket
import threading
from collections.abc import Iterator

import pytest
import serial
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.check import run_check
from gpibot.link.core import LinkConfig
from gpibot.link.handlers import protocol_fakebot
from gpibot.link.link import Link
from gpibot.link.transport import open_port, register_handlers


def test_fakebot_scheme_is_registered_with_pyserial() -> None:
    register_handlers()
    port = serial.serial_for_url("fakebot://?seed=3", baudrate=9600, timeout=0.5)
    try:
        data = port.read(p.REPLY_LEN)  # the fresh robot's first status reply
    finally:
        port.close()
    assert p.Decoder().feed(data) == [p.Status(0, p.OUT_TIMEOUT | p.ST_STOPPED | p.ST_BOOT)]


def test_named_fakebot_outlives_its_port() -> None:
    try:
        first = open_port("fakebot://bench-test?con.TrimL=4")
        first.close()
        again = open_port("fakebot://bench-test")
        again.close()
        with pytest.raises(GpibotError, match="already running with other options"):
            open_port("fakebot://bench-test?con.TrimL=5")
    finally:
        protocol_fakebot.detach("bench-test")


@pytest.mark.parametrize(("url", "message"), [
    ("/dev/does-not-exist", "cannot open port '/dev/does-not-exist': No such file"),
    ("nosuch://robot", "port 'nosuch://robot': unknown URL scheme 'nosuch'"),
    ("fakebot://?bogus=1", "unknown option 'bogus'"),
    ("fakebot://?drop=2", "drop: expected a number <= 1"),
    ("fakebot://?jitter_ms=-3", r"jitter_ms \(as jitter_s\): expected a number >= 0"),
    ("fakebot://?burst_ms=x", "option burst_ms: expected a number"),
    ("fakebot://?connect_after=-1", r"connect_after \(as connect_after_s\): expected a number"),
    ("", "expected a device path or a URL"),
    ("socket://nohost", r"'socket://nohost': socket:// needs a host and a port number"),
    ("socket://:5000", "needs a host and a port"),
    ("socket://host:99999", "Port out of range"),
    ("rfc2217://host", "rfc2217:// needs a host and a port"),
])
def test_bad_ports_give_clear_errors(url: str, message: str) -> None:
    with pytest.raises(GpibotError, match=message):
        open_port(url)


def test_cli_names_the_bad_port_without_a_traceback() -> None:
    result = CliRunner().invoke(cli, ["link", "check", "/dev/does-not-exist"])
    assert result.exit_code != 0
    assert "/dev/does-not-exist" in result.output and "Traceback" not in result.output


def test_loopback_is_recognised_as_our_own_echo() -> None:
    with Link.open("loop://", LinkConfig(handshake_timeout_s=0.3)) as link, \
            pytest.raises(GpibotError, match="only our own frames came back"):
        link.handshake()


@pytest.fixture
def garbage_server() -> Iterator[str]:
    """A TCP server that answers everything with seeded random bytes (no valid frames)."""
    rng = random.Random(11)
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    stop = threading.Event()

    def run() -> None:
        conn, _ = listener.accept()
        conn.settimeout(0.05)
        with conn:
            while not stop.is_set():
                try:
                    if not conn.recv(64):
                        break
                except TimeoutError:
                    pass
                try:
                    conn.sendall(bytes(rng.randrange(255) for _ in range(32)))
                except (BrokenPipeError, ConnectionResetError):
                    break  # the client under test hung up, as it should on garbage

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    yield f"socket://127.0.0.1:{listener.getsockname()[1]}"
    stop.set()
    thread.join(timeout=2)
    listener.close()


def test_garbage_bytes_give_a_clear_handshake_error(garbage_server: str) -> None:
    with pytest.raises(GpibotError, match=r"socket://127\.0\.0\.1:\d+: no handshake reply.*"
                                          r"bytes arrived but no valid reply"):
        run_check(garbage_server, count=5, handshake_timeout_s=0.5)


def test_link_check_reports_an_unfit_link() -> None:
    result = CliRunner().invoke(cli, ["link", "check", "fakebot://?seed=5&drop=0.05", "-n", "30",
                                      "--max-loss", "0.01"])
    assert result.exit_code == 1, result.output
    assert "link UNFIT" in result.output and "lost" in result.output


def test_link_check_passes_on_a_clean_fake_robot() -> None:
    # Generous limits: this checks the pipeline, not the speed of a loaded test machine.
    report = run_check("fakebot://?seed=1", count=40, max_p95_ms=500, max_loss=0.3)
    assert report["ok"], report["problems"]
    assert report["firmware_version"] == p.VERSION
    assert report["frames_acked"] >= 40


@pytest.mark.parametrize(("option", "value"), [
    ("--max-p95-ms", "nan"), ("--max-p95-ms", "0"), ("--max-p95-ms", "inf"),
    ("--max-loss", "nan"), ("--max-check-failures", "nan"), ("--handshake-timeout", "nan"),
    ("--handshake-timeout", "0"), ("--baud", "0"),
])
def test_link_check_refuses_limits_that_would_pass_anything(option: str, value: str) -> None:
    result = CliRunner().invoke(cli, ["link", "check", "fakebot://", "-n", "1", option, value])
    assert result.exit_code == 2, result.output
    assert option in result.output and "Traceback" not in result.output


def test_run_check_refuses_a_nan_limit() -> None:
    with pytest.raises(GpibotError, match="max_p95_ms: nan is not a finite number"):
        run_check("fakebot://", count=1, max_p95_ms=float("nan"))


class _Port:
    """The part of a pyserial port the link's thread uses; `fail` makes every read fail."""

    def __init__(self, fail: bool = False) -> None:
        self.fail = fail
        self.closed = False

    @property
    def in_waiting(self) -> int:
        if self.fail or self.closed:
            raise serial.SerialException("device reports readiness to read but returned no data")
        return 0

    def read(self, size: int = 1) -> bytes:
        threading.Event().wait(0.001)  # a read timeout
        return b""

    def write(self, data: bytes) -> int:
        return len(data)

    def close(self) -> None:
        self.closed = True


def test_close_while_the_thread_reopens_leaves_no_port_open(monkeypatch) -> None:
    entered, release = threading.Event(), threading.Event()
    ports = [_Port(fail=True)]

    def factory() -> _Port:
        if ports:
            return ports.pop()
        entered.set()
        release.wait(5.0)  # a slow reopen (Bluetooth), still going when close() gives up
        late.append(_Port())
        return late[-1]

    late: list[_Port] = []
    monkeypatch.setattr(Link, "join_timeout_s", 0.01, raising=False)
    link = Link(factory, LinkConfig(reconnect_s=0.001))
    assert entered.wait(5.0), "the link did not try to reopen the port"
    link.close()
    release.set()
    link._thread.join(timeout=5.0)
    assert not link._thread.is_alive()
    (port,) = late
    assert port.closed, "the port opened after close() was left open"
    assert link._port is None and not link.connected


def test_a_socket_port_sends_each_write_at_once() -> None:
    with socket.create_server(("127.0.0.1", 0)) as listener:
        port = open_port(f"socket://127.0.0.1:{listener.getsockname()[1]}")
        try:
            stream = port._socket  # pyserial's socket:// handler's own
            assert stream.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
        finally:
            port.close()
