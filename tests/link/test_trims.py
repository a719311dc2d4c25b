"""The TRIM frame (protocol version 3): the shipped firmware, run by the interpreter, stores
each servo's trim in its EEPROM only when it changes, reads the trims back at boot and after
a reset, and adds them to every pulse; `gpibot link trim` sets them over fakebot:// and a
pty, and refuses bad input by name."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner
from testkit import require_pty

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.firmware import SHIPPED
from gpibot.link import protocol as p
from gpibot.link.fakebot import FakeBot, Faults, Firmware
from gpibot.link.ptyserver import PtyServer
from gpibot.link.sim import SimLink
from gpibot.link.versions import ensure_trims


def stored(bot: FakeBot) -> tuple[int, int]:
    """The trims the Stamp's EEPROM holds (its two stop bytes less 100)."""
    at = bot.stamp.constant("Trims")
    return bot.stamp.eeprom[at] - 100, bot.stamp.eeprom[at + 1] - 100


def test_the_frame_round_trips_and_refuses_what_it_cannot_carry() -> None:
    frame = p.trim_command(5, 3, -4)
    assert frame.trim and (frame.left, frame.right) == (753, 746)
    assert p.Decoder().feed(p.encode_command(frame)) == [frame]
    reply = p.Trims(753, 746)
    assert p.Decoder().feed(p.encode_trims(reply)) == [reply] and reply.trims == (3, -4)
    assert p.trim_command(1, None, None).left == p.PULSE_MIN  # a query: outside 700..800
    with pytest.raises(ValueError, match="left trim must be .* -50..50, got 51"):
        p.trim_command(1, 51, 0)
    with pytest.raises(ValueError, match="both trims, or neither"):
        p.trim_command(1, 2, None)


def test_stored_trims_survive_a_reset_and_shape_every_pulse() -> None:
    bot = FakeBot()
    link = SimLink(bot)
    assert link.handshake() == 3
    assert link.store_trims(None, None).trims == (0, 0)  # flashed with TrimL = TrimR = 0
    assert link.store_trims(3, -4) == p.Trims(753, 746)
    assert stored(bot) == (3, -4)
    link.send(800, 700)
    link.wait_acks(link.stats.frames_acked + 5, timeout_s=1.0)
    assert bot.pulses[-1].left == 803 and bot.pulses[-1].right == 696
    link.silent = True  # nothing reaches the Stamp while it boots
    bot.reset(link.now)  # a power cycle: RAM cleared, the EEPROM kept
    link.advance(link.now + 0.1)
    link.silent = False
    assert bot.counters.resets == 1 and bot.stamp.variable("cmdL") == 100
    assert (bot.pulses[-1].left, bot.pulses[-1].right) == (753, 746)  # boot stop, trimmed
    link.handshake()
    assert link.store_trims(None, None).trims == (3, -4)  # READ at boot found them
    link.send(750, 750)
    link.wait_acks(link.stats.frames_acked + 3, timeout_s=1.0)
    assert {(q.left, q.right) for q in list(bot.pulses)[-3:]} == {(753, 746)}
    link.close()


def test_the_watchdog_stops_with_the_stored_trims() -> None:
    bot = FakeBot()
    link = SimLink(bot)
    link.handshake()
    link.store_trims(-5, 7)
    link.send(850, 650)
    link.wait_acks(link.stats.frames_acked + 3, timeout_s=1.0)
    link.silent = True  # the host goes quiet: the watchdog stops the wheels
    link.advance(link.now + 0.6)
    assert bot.stopped and (bot.pulses[-1].left, bot.pulses[-1].right) == (745, 757)


def test_write_happens_only_on_change_even_with_frames_in_flight() -> None:
    # 100 ms each way: the host streams ~25 TRIM frames before the first T reply is back,
    # and the Stamp answers every one it catches; only the first changes anything.
    bot = FakeBot(faults=Faults(delay_s=0.1))
    link = SimLink(bot)
    link.handshake()
    link.store_trims(3, -4)
    link.advance(link.now + 0.5)
    assert bot.counters.trim_replies > 3
    assert bot.stamp.eeprom_writes == {0: 1, 1: 1}  # one WRITE per byte that changed
    link.store_trims(3, -4)  # the same again: nothing written
    link.store_trims(None, None)  # a query: nothing written
    assert bot.stamp.eeprom_bytes_written == 2
    link.store_trims(3, 9)  # only the right one changed
    assert bot.stamp.eeprom_writes == {0: 1, 1: 2} and stored(bot) == (3, 9)
    link.close()


def test_a_version_2_firmware_is_driven_but_refused_the_trims_by_name(tmp_path: Path) -> None:
    link = SimLink(FakeBot(firmware=Firmware(overrides=("Version=2",))))
    assert link.handshake() == 2
    with pytest.raises(GpibotError, match=r"protocol version 2 \(gpibot.bs2 before the TRIM "
                                          r"frame.*no TRIM frame; flash firmware/gpibot.bs2"):
        link.store_trims(1, 1)
    ensure_trims(link, "x", 2, (0, 0))  # tables assuming no trim need nothing stored
    with pytest.raises(GpibotError, match="version 2"):
        ensure_trims(link, "x", 2, (1, 0))


def test_the_config_trims_are_stored_at_connect_once() -> None:
    bot = FakeBot()
    link = SimLink(bot)
    version = link.handshake()
    ensure_trims(link, "fakebot://", version, (2, -2))
    ensure_trims(link, "fakebot://", version, (2, -2))  # the next run: no wear
    assert stored(bot) == (2, -2) and bot.stamp.eeprom_bytes_written == 2
    with pytest.raises(GpibotError, match=r"link.trims: expected \[left, right\]"):
        ensure_trims(link, "fakebot://", version, (2, -2, 1))


def test_the_store_that_does_not_land_is_said(tmp_path: Path) -> None:
    # A firmware whose WRITE goes nowhere: the T reply reads back the old trims.
    source = SHIPPED.read_text()
    broken = tmp_path / "nowrite.bs2"
    broken.write_text(source.replace("THEN WRITE Trims + 1, right", "THEN Report"))
    link = SimLink(FakeBot(firmware=Firmware(source=str(broken))))
    link.handshake()
    with pytest.raises(GpibotError, match=r"asked to store trims \+3/\+4, but the robot's "
                                          r"EEPROM reads back \+3/\+0 .* did not land"):
        link.store_trims(3, 4, timeout_s=0.5)


def _trim(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(cli, ["link", "trim", *args])
    return result.exit_code, result.output


def test_link_trim_over_fakebot_sets_and_shows_them() -> None:
    code, out = _trim("fakebot://", "--left", "4", "--right", "-6", "--json")
    assert code == 0, out
    assert json.loads(out) == {"port": "fakebot://", "stored": True, "left": 4, "right": -6,
                               "stop_pulses": [754, 744]}
    code, out = _trim("fakebot://")  # a new robot each open: flashed with 0 and 0
    assert code == 0 and "trims in force: left +0, right +0" in out


@pytest.fixture
def pty_robot() -> Iterator[tuple[PtyServer, FakeBot]]:
    require_pty()
    bot = FakeBot(start=time.monotonic())
    server = PtyServer(bot)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        yield server, bot
    finally:
        server.stop_event.set()
        thread.join(timeout=5)
        server.close()


def test_link_trim_over_a_pty_from_a_fragment(pty_robot: tuple[PtyServer, FakeBot],
                                              tmp_path: Path) -> None:
    server, bot = pty_robot
    fragment = tmp_path / "servos.yaml"
    fragment.write_text(yaml.safe_dump({"controller": {"wheelbase_m": 0.106},
                                        "link": {"trims": [2, -3]}}))
    code, out = _trim(server.path, "--from", str(fragment))
    assert code == 0, out
    assert "trims stored: left +2, right -3" in out and stored(bot) == (2, -3)
    code, out = _trim(server.path)
    assert code == 0 and "trims in force: left +2, right -3" in out
    assert bot.stamp.eeprom_bytes_written == 2


@pytest.mark.parametrize(("args", "message"), [
    (["--left", "51", "--right", "0"], "Invalid value for '--left': 51 is not in the range"),
    (["--left", "3"], "give both --left and --right"),
    (["--left", "1", "--right", "1", "--from", "x.yaml"], "--from FILE or --left/--right"),
    (["--from", "{tmp}/missing.yaml"], "missing.yaml: no such file"),
    (["--from", "{tmp}/none.yaml"], "none.yaml: no link.trims"),
    (["--from", "{tmp}/wide.yaml"], r"wide.yaml: link.trims: expected \[left, right\], whole "
                                    r"PULSOUT units in -50..50, got \[3, 70\]"),
    (["--from", "{tmp}/broken.yaml"], "broken.yaml"),
])
def test_link_trim_refuses_bad_input(tmp_path: Path, args: list[str], message: str) -> None:
    (tmp_path / "none.yaml").write_text("controller: {wheelbase_m: 0.1}\n")
    (tmp_path / "wide.yaml").write_text("link: {trims: [3, 70]}\n")
    (tmp_path / "broken.yaml").write_text("link: {trims: [3\n")
    code, out = _trim("fakebot://", *(a.format(tmp=tmp_path) for a in args))
    assert code != 0
    assert "Traceback" not in out
    assert re.search(message, out), out


def test_link_trim_names_a_firmware_without_the_frame() -> None:
    code, out = _trim("fakebot://?con.Version=2", "--left", "1", "--right", "1")
    assert code != 0
    assert "protocol version 2" in out and "no TRIM frame" in out


def test_the_config_names_bad_trims() -> None:
    from gpibot.config import ConfigError
    from gpibot.loop.config import load_run_config

    assert load_run_config(None, ("link.trims=[2, -3]",)).link.trims == (2, -3)
    with pytest.raises(ConfigError, match=r"link.trims\[0\]: expected a number <= 50, got 70"):
        load_run_config(None, ("link.trims=[70, 0]",))
    with pytest.raises(ConfigError, match=r"link.trims: expected \[left, right\] or \[\]"):
        load_run_config(None, ("link.trims=[1, 2, 3]",))
