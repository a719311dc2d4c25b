"""``gpibot link check``, ``gpibot link trim`` and ``gpibot fake-robot``: the link's commands."""

from __future__ import annotations

import json
import signal
import sys
import threading
from dataclasses import asdict
from pathlib import Path

import click

from gpibot.addresses import parse_address
from gpibot.clock import now
from gpibot.commands.types import FRACTION, NON_NEGATIVE, POSITIVE, FiniteRange
from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.check import describe, run_check
from gpibot.link.fakebot import FakeBot, Faults, Firmware
from gpibot.link.ports import list_serial_ports, table
from gpibot.link.ptyserver import PtyServer
from gpibot.link.tcpserver import TcpServer
from gpibot.link.trims import store_trims, trims_from_file


@click.group(name="link")
def link_group() -> None:
    """The serial / Bluetooth link to the robot."""


@link_group.command(name="ports")
@click.option("--json", "as_json", is_flag=True, help="print one JSON list")
def ports_command(as_json: bool) -> None:
    """List the serial ports: device, kind (parallax, ftdi, bluetooth, usb, serial), USB
    vendor:product id and description. The device is what PORT and link.url take."""
    found = list_serial_ports()
    if as_json:
        click.echo(json.dumps([port.as_dict() for port in found], sort_keys=True))
    else:
        click.echo(table(found))


@link_group.command(name="check")
@click.argument("port")
@click.option("--count", "-n", default=200, show_default=True, type=click.IntRange(1, 100_000),
              help="command/reply round trips to run (the robot is commanded to stay stopped)")
@click.option("--baud", default=p.BAUD, show_default=True, type=click.IntRange(1))
@click.option("--handshake-timeout", default=2.0, show_default=True, type=POSITIVE,
              help="seconds to wait for the firmware's version reply")
@click.option("--max-loss", default=0.05, show_default=True, type=FRACTION,
              help="largest acceptable fraction of frames never acknowledged")
@click.option("--max-p95-ms", default=300.0, show_default=True, type=POSITIVE,
              help="largest acceptable 95th-percentile round trip, ms (100 ms of Bluetooth "
                   "latency each way, a loop and jitter)")
@click.option("--max-check-failures", default=0.02, show_default=True, type=FRACTION,
              help="largest acceptable check failures (both ends) per frame sent")
@click.option("--wiring", type=click.Choice(["auto", "bluetooth", "cable"]), default="auto",
              show_default=True, help="how the robot should be reached (auto: from PORT's "
                                      "name); firmware flashed for the other is refused")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def check_command(port: str, count: int, baud: int, handshake_timeout: float, max_loss: float,
                  max_p95_ms: float, max_check_failures: float, wiring: str,
                  as_json: bool) -> None:
    """Handshake with the robot on PORT, run round trips, report; exit 1 if the link is unfit.

    PORT is a device (/dev/ttyUSB0, /dev/rfcomm0, COM5) or a URL (socket://host:port,
    fakebot://). The robot is commanded to stop throughout.
    """
    report = run_check(port, count=count, baud=baud, handshake_timeout_s=handshake_timeout,
                       max_loss=max_loss, max_p95_ms=max_p95_ms,
                       max_check_failures=max_check_failures, wiring=wiring)
    if as_json:
        click.echo(json.dumps(report, sort_keys=True))
    else:
        click.echo(describe(report))
    if not report["ok"]:
        sys.exit(1)



@click.command(name="fake-robot")
@click.option("--pty", "use_pty", is_flag=True,
              help="serve on a pseudo-terminal; its path is the first line printed")
@click.option("--tcp", "tcp", default=None, metavar="[HOST:]PORT",
              help="serve on TCP instead (socket://HOST:PORT, printed as the first line); "
                   "host 127.0.0.1 unless given, port 0 picks a free one")
@click.option("--tcp-public", is_flag=True,
              help="allow --tcp on an address other than loopback: anyone who can reach it "
                   "can then drive the fake robot")
@click.option("--link", "link_path", type=click.Path(dir_okay=False), default=None,
              help="also make this symlink to the pty, kept across simulated disconnects "
                   "(--pty only; refuses to replace anything but a symlink to a pty)")
@click.option("--seed", default=0, show_default=True, type=int, help="fault injection seed")
@click.option("--corrupt", default=0.0, type=FRACTION,
              help="probability per byte of a flipped bit, each direction")
@click.option("--drop", default=0.0, type=FRACTION,
              help="probability per byte of losing it, each direction")
@click.option("--delay-ms", default=0.0, type=FiniteRange(0, 10_000),
              help="extra one-way latency")
@click.option("--jitter-ms", default=0.0, type=FiniteRange(0, 1000),
              help="standard deviation of the extra one-way latency (per write and per reply)")
@click.option("--burst-ms", default=0.0, type=FiniteRange(0, 1000),
              help="deliver bytes in bursts on this grid, as a Bluetooth stack coalesces them")
@click.option("--connect-after", default=0.0, type=NON_NEGATIVE,
              help="seconds before the simulated eb500 connects (pairing); until then the "
                   "robot is quiet and the host's bytes are lost")
@click.option("--disconnect-every", default=0.0, type=NON_NEGATIVE,
              help="drop the link every this many seconds (--pty with --link only)")
@click.option("--disconnect-for", default=0.5, show_default=True, type=NON_NEGATIVE,
              help="seconds a simulated disconnect lasts")
@click.option("--firmware", "firmware_path", type=click.Path(dir_okay=False), default=None,
              help="PBASIC 2.5 program the robot runs [default: the shipped "
                   "firmware/gpibot.bs2]")
@click.option("--con", "constants", multiple=True, metavar="NAME=VALUE",
              help="replace the program's CON NAME (repeatable), e.g. --con TrimL=3")
@click.option("--echo", is_flag=True, help="echo the host's bytes, like the programming port")
def fake_robot_command(use_pty: bool, tcp: str | None, tcp_public: bool,
                       link_path: str | None, seed: int,
                       corrupt: float, drop: float, delay_ms: float, jitter_ms: float,
                       burst_ms: float, connect_after: float, disconnect_every: float,
                       disconnect_for: float, firmware_path: str | None,
                       constants: tuple[str, ...], echo: bool) -> None:
    """Run the fake robot in real time until killed (SIGINT, SIGTERM): a BASIC Stamp 2
    interpreter running the firmware file.

    The first line printed is what to give the host: a device path (--pty) or a
    socket:// URL (--tcp).
    """
    if use_pty == (tcp is not None):
        raise GpibotError("fake-robot: give exactly one of --pty or --tcp [HOST:]PORT")
    if tcp is not None and (link_path or disconnect_every):
        raise GpibotError("fake-robot --tcp: --link and --disconnect-every work with --pty "
                          "only (a TCP client reconnects to the same address by itself)")
    if disconnect_every and not link_path:
        raise GpibotError("--disconnect-every needs --pty and --link PATH: each reconnect "
                          "makes a new pty, and the host must find it under a stable name")
    faults = Faults(seed=seed, corrupt=corrupt, drop=drop, delay_s=delay_ms / 1000,
                    jitter_s=jitter_ms / 1000, burst_s=burst_ms / 1000,
                    connect_after_s=connect_after, disconnect_every_s=disconnect_every,
                    disconnect_for_s=disconnect_for)
    firmware = Firmware(source=firmware_path or "", overrides=constants, echo=echo)
    bot = FakeBot(firmware=firmware, faults=faults, start=now(), record=10_000)
    server, where = _open_server(bot, tcp, tcp_public, link_path)
    _serve_until_stopped(server, where)
    counts = asdict(bot.counters)
    if isinstance(server, TcpServer):
        counts.update(clients=server.clients, client_errors=server.client_errors,
                      turned_away=server.turned_away)
    else:
        counts["disconnects"] = server.disconnects
    click.echo("fake robot: " + ", ".join(f"{k} {v}" for k, v in counts.items()), err=True)
    if not isinstance(server, TcpServer) and server.error:
        raise GpibotError(server.error)


def _open_server(bot: FakeBot, tcp: str | None, public: bool, link_path: str | None
                 ) -> tuple[PtyServer | TcpServer, str]:
    """The server `bot` answers through (a pty, or TCP at `tcp` = [HOST:]PORT, beyond
    loopback only if `public`) and what the host opens to reach it (a device path or
    socket:// URL). A pty needs a POSIX system: elsewhere `PtyServer` says what to use."""
    if tcp is None:
        pty = PtyServer(bot, link=link_path)
        return pty, pty.path
    host, port = parse_address(tcp, public=public, flag="--tcp",
                               exposure="anyone who can reach it could drive the fake robot")
    try:
        server = TcpServer(bot, host, port, public=public)
    except OSError as exc:
        raise GpibotError(f"fake-robot --tcp {tcp}: cannot listen: {exc.strerror or exc}"
                          ) from None
    return server, server.url


def _serve_until_stopped(server: PtyServer | TcpServer, where: str) -> None:
    """Print `where`, then serve until SIGINT or SIGTERM; the server is closed after."""
    previous = signal.signal(signal.SIGTERM, lambda *_: server.stop_event.set())
    thread = threading.Thread(target=server.serve, name="fake-robot", daemon=True)
    try:
        click.echo(where)
        sys.stdout.flush()
        thread.start()
        while thread.is_alive():
            thread.join(timeout=0.2)
    except KeyboardInterrupt:
        server.stop_event.set()
        thread.join(timeout=2.0)
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.close()


TRIM = click.IntRange(-p.TRIM_MAX, p.TRIM_MAX)


@link_group.command(name="trim")
@click.argument("port")
@click.option("--left", type=TRIM, help="left servo's trim, PULSOUT units (2 us)")
@click.option("--right", type=TRIM, help="right servo's trim, PULSOUT units (2 us)")
@click.option("--from", "from_path", type=click.Path(dir_okay=False, path_type=Path),
              help="take both trims from a calibration fragment (gpibot calibrate servos "
                   "--out FILE writes one: its link.trims)")
@click.option("--baud", default=p.BAUD, show_default=True, type=click.IntRange(1))
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def trim_command(port: str, left: int | None, right: int | None, from_path: Path | None,
                 baud: int, as_json: bool) -> None:
    """Store each servo's trim in the robot's EEPROM (no reflash), or show the stored ones.

    PORT is what `gpibot link check` takes (a device, socket://, fakebot://). A trim is
    added to every pulse the Stamp sends that servo, so that 750 stops it; the firmware
    writes only a trim that changed and reads them back to confirm. Without --left,
    --right or --from: print the trims stored. The robot stops.
    """
    if from_path is not None:
        if left is not None or right is not None:
            raise GpibotError("link trim: give --from FILE or --left/--right, not both")
        left, right = trims_from_file(from_path)
    elif (left is None) != (right is None):
        raise GpibotError("link trim: give both --left and --right (or --from FILE)")
    held = store_trims(port, left, right, baud=baud)
    report = {"port": port, "stored": left is not None,
              "left": held.trims[0], "right": held.trims[1],
              "stop_pulses": [held.left, held.right]}
    if as_json:
        click.echo(json.dumps(report, sort_keys=True))
    else:
        verb = "stored" if left is not None else "in force"
        click.echo(f"trims {verb}: left {held.trims[0]:+d}, right {held.trims[1]:+d} PULSOUT "
                   f"units (stop pulses {held.left} and {held.right}, read back from the "
                   "robot's EEPROM)")
