"""Where the fake robot's firmware is chosen (fakebot://, the run configuration, the command
line) and how the robot's hardware meets the program (the eb500's status pin)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from testkit import require_pty

from gpibot.errors import GpibotError
from gpibot.firmware import SHIPPED
from gpibot.link import protocol as p
from gpibot.link.fakebot import FakeBot, Faults
from gpibot.link.handlers import protocol_fakebot
from gpibot.link.link import Link
from gpibot.link.sim import SimLink
from gpibot.link.transport import open_port
from gpibot.loop.config import RunConfig, apply_overrides

ROOT = Path(__file__).resolve().parents[2]


def test_fakebot_url_chooses_the_file_and_overrides_constants(tmp_path: Path) -> None:
    copy = tmp_path / "copy.bs2"
    copy.write_text(SHIPPED.read_text(encoding="latin-1"), encoding="latin-1")
    with Link.open(f"fakebot://?firmware={copy}") as link:
        assert link.handshake() == p.VERSION
    with Link.open(f"fakebot://?firmware={copy}&con.Version=5") as link, \
            pytest.raises(GpibotError, match="protocol version 5"):
        link.handshake()
    with pytest.raises(GpibotError, match="no CON named NOPE"):
        open_port("fakebot://?con.Nope=1")


def test_run_config_chooses_the_file_and_overrides_by_name(tmp_path: Path) -> None:
    cfg = apply_overrides(RunConfig(), [f"sim.firmware.source={SHIPPED}",
                                        "sim.firmware.overrides=[TrimL=3, SerinMs=80]"])
    bot = FakeBot(firmware=cfg.sim.firmware)
    assert bot.firmware.path == SHIPPED
    assert (bot.stamp.constant("TrimL"), bot.stamp.constant("SerinMs")) == (3, 80)
    assert bot.stamp.eeprom[bot.stamp.constant("Trims")] == 100 + 3  # DATA follows it
    with pytest.raises(GpibotError, match="expected NAME=VALUE"):
        FakeBot(firmware=apply_overrides(RunConfig(), ["sim.firmware.overrides=[TrimL]"])
                .sim.firmware)


def test_the_eb500_status_pin_follows_the_port() -> None:
    try:
        port = open_port("fakebot://eb500-test")
        robot = protocol_fakebot._robots["eb500-test"].bot
        port.read(12)  # the robot runs on to now
        assert robot.stamp.variable("IN5") == 1  # connected while the port is open
        port.close()
        robot.run_until(robot.stamp.t + 0.1)
        assert robot.stamp.variable("IN5") == 0
    finally:
        protocol_fakebot.detach("eb500-test")


def test_fake_robot_command_runs_the_given_firmware(tmp_path: Path) -> None:
    require_pty()
    gpibot = [sys.executable, "-m", "gpibot.cli"]
    robot = subprocess.Popen([*gpibot, "fake-robot", "--pty", "--firmware", str(SHIPPED),
                              "--con", "Version=4"], cwd=ROOT, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        path = robot.stdout.readline().strip() if robot.stdout else ""
        check = subprocess.run([*gpibot, "link", "check", path, "-n", "5"], cwd=ROOT,
                               capture_output=True, text=True, timeout=60, check=False)
        assert check.returncode != 0
        assert "protocol version 4" in check.stdout + check.stderr
    finally:
        robot.terminate()
        robot.wait(timeout=10)


def test_until_the_eb500_connects_nothing_passes_and_its_pin_is_low() -> None:

    link = SimLink(FakeBot(faults=Faults(connect_after_s=0.5)))
    link.core.handshake(link.now)
    link.advance(0.4)
    bot = link.bot
    assert bot.stamp.variable("IN5") == 0 and link.core.version is None
    assert bot.counters.bytes_lost_unlinked > 0
    link.advance(1.5)
    assert bot.stamp.variable("IN5") == 1 and link.core.version == p.VERSION


def test_jitter_keeps_the_order_and_bursts_hand_replies_over_at_once() -> None:

    bot = FakeBot(faults=Faults(seed=3, jitter_s=0.005, burst_s=0.01))
    out = bot.run_until(1.0)
    times = [t for t, _ in out]
    assert times == sorted(times) and len(out) % p.REPLY_LEN == 0
    replies = [times[k:k + p.REPLY_LEN] for k in range(0, len(times), p.REPLY_LEN)]
    assert all(len(set(r)) == 1 and round(r[0] / 0.01, 6).is_integer() for r in replies)


def test_pulse_pairs_while_the_eb500_is_unconnected_are_counted() -> None:
    link = SimLink(FakeBot(faults=Faults(connect_after_s=0.5)))
    link.advance(1.0)
    c = link.bot.counters
    assert c.unlinked_loops == len([x for x in link.bot.pulses if x.t < 0.5]) > 0
