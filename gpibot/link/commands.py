"""Command-line tools of the link: ``gpibot link check`` and ``gpibot fake-robot``."""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import click

from gpibot.config import ConfigError, build, load_yaml
from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.core import LinkConfig, LinkStats
from gpibot.link.fakebot import FakeBot, Faults, Firmware
from gpibot.link.link import Link


class FiniteRange(click.FloatRange):
    """A `click.FloatRange` that also refuses nan and infinities (which compare false with
    every bound, so a plain range lets them through)."""

    name = "finite float range"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{rv} is not a finite number", param, ctx)
        return rv


POSITIVE = FiniteRange(0, min_open=True)
NON_NEGATIVE = FiniteRange(0)
FRACTION = FiniteRange(0, 1)


@click.group(name="link")
def link_group() -> None:
    """The serial / Bluetooth link to the robot."""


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
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def check_command(port: str, count: int, baud: int, handshake_timeout: float, max_loss: float,
                  max_p95_ms: float, max_check_failures: float, as_json: bool) -> None:
    """Handshake with the robot on PORT, run round trips, report; exit 1 if the link is unfit.

    PORT is a device (/dev/ttyUSB0, /dev/rfcomm0, COM5) or a URL (socket://host:port,
    fakebot://). The robot is commanded to stop throughout.
    """
    report = run_check(port, count=count, baud=baud, handshake_timeout_s=handshake_timeout,
                       max_loss=max_loss, max_p95_ms=max_p95_ms,
                       max_check_failures=max_check_failures)
    if as_json:
        click.echo(json.dumps(report, sort_keys=True))
    else:
        click.echo(_describe(report))
    if not report["ok"]:
        sys.exit(1)


def run_check(port: str, *, count: int = 200, baud: int = p.BAUD,
              handshake_timeout_s: float = 2.0, max_loss: float = 0.05,
              max_p95_ms: float = 300.0, max_check_failures: float = 0.02) -> dict[str, Any]:
    """Run the link self-test against `port`; return the report (see ``gpibot link check``)."""
    _check_limits(max_loss=max_loss, max_p95_ms=max_p95_ms,
                  max_check_failures=max_check_failures)
    try:
        config = build(LinkConfig, {"url": port, "baud": baud,
                                    "handshake_timeout_s": handshake_timeout_s}, "link check")
    except ConfigError as exc:
        raise GpibotError(str(exc)) from None
    run = _round_trips(port, config, count)
    stats, period = run.stats, run.period_s
    rtt = stats.rtt_ms()
    latency = one_way_latency_s(rtt["p50"], period)
    problems = _problems(stats, count, max_loss, max_p95_ms, max_check_failures)
    return {
        "ok": not problems,
        "advice": advice(stats.robot_timeouts, stats.replies, period, latency, run.pacing),
        "loop_period_ms": None if period is None else 1000 * period,
        "one_way_latency_ms": None if latency is None else 1000 * latency,
        "pacing": run.pacing,
        "booted_at_open": run.booted,
        "replies": stats.replies,
        "frames_superseded": stats.frames_superseded,
        "problems": problems,
        "port": port,
        "firmware_version": run.version,
        "rtt_ms": rtt,
        "frames_sent": stats.frames_sent,
        "frames_acked": stats.frames_acked,
        "frames_lost": stats.frames_lost,
        "frames_late": stats.frames_late,
        "check_failures": stats.check_failures,
        "check_failures_host": stats.check_failures_host,
        "check_failures_robot": stats.check_failures_robot,
        "robot_timeouts": stats.robot_timeouts,
        "robot_resets": stats.robot_resets,
        "echoes": stats.echoes,
        "frames_per_s": stats.frames_acked / run.elapsed_s if run.elapsed_s > 0 else None,
        "robot_status": None if run.robot is None else run.robot.status,
    }


def _check_limits(**limits: float) -> None:
    """Refuse (GpibotError naming it) a pass/fail limit out of its range."""
    kinds = {"max_loss": FRACTION, "max_p95_ms": POSITIVE, "max_check_failures": FRACTION}
    for name, value in limits.items():
        try:
            kinds[name].convert(value, None, None)
        except click.BadParameter as exc:
            raise GpibotError(f"link check: {name}: {exc.message}") from None


@dataclass(frozen=True)
class _RoundTrips:
    """What `_round_trips` saw: the counters, the loop period (s), the pacing, whether the
    Stamp booted at open, its protocol version and last status, and the seconds it took."""

    stats: LinkStats
    period_s: float | None
    pacing: str
    booted: bool | None
    version: int
    robot: p.Status | None
    elapsed_s: float


def _round_trips(port: str, config: LinkConfig, count: int) -> _RoundTrips:
    """Handshake, then keep the robot stopped until `count` frames are acknowledged."""
    with Link.open(port, config) as link:
        version = link.handshake()
        link.reset_stats()
        link.stop()
        started = time.monotonic()
        # About one frame is applied per loop (~34 ms); allow a generous margin.
        link.wait_acks(count, timeout_s=5.0 + 0.2 * count)
        return _RoundTrips(link.stats, link.loop_period_s, link.pacing, link.booted_at_open,
                           version, link.robot, time.monotonic() - started)


def _problems(stats: LinkStats, count: int, max_loss: float, max_p95_ms: float,
              max_check_failures: float) -> list[str]:
    """Why the link is unfit, one sentence each (empty: fit)."""
    sent = max(stats.frames_sent, 1)
    rtt = stats.rtt_ms()
    problems = []
    if stats.frames_acked < count:
        problems.append(f"only {stats.frames_acked} of {count} round trips completed")
    loss = stats.frames_lost / sent
    if loss > max_loss:
        problems.append(f"{100 * loss:.1f}% of frames lost (limit {100 * max_loss:g}%)")
    if rtt["p95"] is not None and rtt["p95"] > max_p95_ms:
        problems.append(f"p95 round trip {rtt['p95']:.1f} ms (limit {max_p95_ms:g} ms)")
    failures = stats.check_failures / sent
    if failures > max_check_failures:
        problems.append(f"{stats.check_failures} check failures in {sent} frames "
                        f"(limit {100 * max_check_failures:g}%)")
    return problems


def one_way_latency_s(rtt_p50_ms: float | None, period_s: float | None) -> float | None:
    """The one-way latency (s) that a round trip implies, given the Stamp's loop period.

    A streamed frame is caught on average half a frame time after the Stamp starts
    listening; from its first byte to the last byte of the reply naming it, the Stamp spends
    the rest of its loop less pulse pair A (two stop pulses, 3 ms, plus the two PULSOUT
    statements). What the round trip has beyond that is the link, both ways."""
    if rtt_p50_ms is None or period_s is None:
        return None
    stamp = period_s - 0.0037 - p.COMMAND_LEN * p.BYTE_TIME_S / 2
    return max(0.0, (rtt_p50_ms / 1000 - stamp) / 2)


def command_delay_s(rtt_p50_ms: float | None, period_s: float | None) -> float | None:
    """The mean time (s) from a command handed to a streaming link to the Stamp's first
    pulse pair with it, given the round trip p50 (ms) and the Stamp's loop period (s).

    The Stamp applies one frame per loop, so a command waits on average half a loop for the
    first frame that carries it and is caught; from that frame's write to its pulse pair A
    (which follows the reply naming it) is the round trip less the reply's trip back, the
    one-way latency (`one_way_latency_s`). The servo's own lag comes after this
    (docs/math/latency.md)."""
    latency = one_way_latency_s(rtt_p50_ms, period_s)
    if rtt_p50_ms is None or period_s is None or latency is None:
        return None
    return period_s / 2 + rtt_p50_ms / 1000 - latency


def advice(timeouts: int, replies: int, period_s: float | None,
           latency_s: float | None, pacing: str = "stream") -> list[str]:
    """Firmware constants that do not suit the measured link, and what to set them to."""
    out = []
    if replies and timeouts / replies > 0.05:
        # Streamed, a timeout means the line fell silent for SerinMs inside a window:
        # jitter or bursts leave gaps longer than that. Answered, the host's answer came
        # after the window had closed.
        why = ("gaps in the byte stream (jitter, bursts) exceed" if pacing == "stream" else
               "the host's answers reach the Stamp after its window closes:")
        out.append(f"{100 * timeouts / replies:.0f}% of the Stamp's loops timed out: {why} "
                   f"SerinMs ({p.SERIN_TIMEOUT_MS} ms); raise SerinMs to "
                   f"{2 * p.SERIN_TIMEOUT_MS} in firmware/gpibot.bs2 and SERIN_TIMEOUT_MS in "
                   "gpibot/link/protocol.py (every servo gap grows by as much; keep it under "
                   "25 ms)")
    if period_s is not None and latency_s is not None:
        in_flight = (2 * latency_s + period_s) / (p.COMMAND_LEN * p.BYTE_TIME_S)
        if in_flight > p.SEQ_WINDOW * 0.8:
            out.append(f"about {in_flight:.0f} frames are in flight, near SeqWindow "
                       f"({p.SEQ_WINDOW}): raise frame_gap_s (link.frame_gap_s) to "
                       f"{(2 * latency_s + period_s) / (p.SEQ_WINDOW * 0.5):.3f} s")
        watchdog_s = p.WATCHDOG_LOOPS * period_s
        if watchdog_s > 0.5:
            out.append(f"the watchdog stops after {watchdog_s:.2f} s of silence: lower "
                       f"WatchdogLoops to {max(1, int(0.45 / period_s))}")
    return out


def _describe(r: dict[str, Any]) -> str:
    rtt = r["rtt_ms"]
    lines = [f"port {r['port']}: firmware protocol version {r['firmware_version']}",
             f"round trips: {r['frames_acked']} acknowledged of {r['frames_sent']} sent, "
             f"{r['frames_lost']} lost, {r['frames_late']} late"]
    if rtt["p50"] is not None:
        lines.append(f"rtt: p50 {rtt['p50']:.1f} ms, p95 {rtt['p95']:.1f} ms, "
                     f"max {rtt['max']:.1f} ms")
    lines.append(f"check failures: {r['check_failures_host']} at the host, "
                 f"{r['check_failures_robot']} at the robot; robot timeouts "
                 f"{r['robot_timeouts']}")
    if r["loop_period_ms"] is not None:
        latency = r["one_way_latency_ms"]
        lines.append(f"Stamp loop period {r['loop_period_ms']:.1f} ms (from {r['replies']} "
                     f"replies); one-way latency about {latency:.0f} ms; pacing {r['pacing']}")
    if r["echoes"]:
        lines.append(f"echoed frames: {r['echoes']} (programming port)")
    if r["booted_at_open"]:
        lines.append("the Stamp had just started when the port opened (on the programming "
                     "port, opening it resets the Stamp through DTR; expected)")
    lines.extend(f"advice: {a}" for a in r["advice"])
    lines.append("link OK" if r["ok"] else "link UNFIT: " + "; ".join(r["problems"]))
    return "\n".join(lines)


@click.command(name="fake-robot")
@click.option("--pty", "use_pty", is_flag=True,
              help="serve on a pseudo-terminal; its path is the first line printed")
@click.option("--tcp", "tcp", default=None, metavar="[HOST:]PORT",
              help="serve on TCP instead (socket://HOST:PORT, printed as the first line); "
                   "port 0 picks a free one")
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
def fake_robot_command(use_pty: bool, tcp: str | None, link_path: str | None, seed: int,
                       corrupt: float, drop: float, delay_ms: float, jitter_ms: float,
                       burst_ms: float, connect_after: float, disconnect_every: float,
                       disconnect_for: float, firmware_path: str | None,
                       constants: tuple[str, ...], echo: bool) -> None:
    """Run the fake robot in real time until killed (SIGINT, SIGTERM): a BASIC Stamp 2
    interpreter running the firmware file.

    The first line printed is what to give the host: a device path (--pty) or a
    socket:// URL (--tcp).
    """
    from gpibot.link.ptyserver import PtyServer
    from gpibot.link.tcpserver import TcpServer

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
    bot = FakeBot(firmware=firmware, faults=faults, start=time.monotonic(), record=10_000)
    server: PtyServer | TcpServer
    if tcp is None:
        server = PtyServer(bot, link=link_path)
        where = server.path
    else:
        host, _, port = tcp.rpartition(":")
        if not port.isdigit() or int(port) > 65535:
            raise GpibotError(f"fake-robot --tcp {tcp}: expected [HOST:]PORT with PORT 0..65535")
        try:
            server = TcpServer(bot, host or "127.0.0.1", int(port))
        except OSError as exc:
            raise GpibotError(f"fake-robot --tcp {tcp}: cannot listen: {exc}") from None
        where = server.url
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
    counts = asdict(bot.counters)
    if isinstance(server, PtyServer):
        counts["disconnects"] = server.disconnects
    else:
        counts["clients"] = server.clients
        counts["client_errors"] = server.client_errors
    click.echo("fake robot: " + ", ".join(f"{k} {v}" for k, v in counts.items()), err=True)
    if isinstance(server, PtyServer) and server.error:
        raise GpibotError(server.error)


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


def store_trims(port: str, left: int | None, right: int | None, *,
                baud: int = p.BAUD) -> p.Trims:
    """Open `port`, handshake, store the trims (both None: read them), close; the stop
    pulses the robot reports. GpibotError names a firmware without the TRIM frame."""
    try:
        config = build(LinkConfig, {"url": port, "baud": baud}, "link trim")
    except ConfigError as exc:
        raise GpibotError(str(exc)) from None
    with Link.open(port, config) as link:
        link.handshake()
        return link.store_trims(left, right)


def trims_from_file(path: Path) -> tuple[int, int]:
    """The (left, right) trims a calibration fragment names (`link.trims`). GpibotError
    naming the file and the key when it cannot be read or holds no valid trims."""
    link = load_yaml(path).get("link")
    trims = link.get("trims") if isinstance(link, dict) else None
    if trims is None:
        raise GpibotError(f"{path}: no link.trims (a fragment from gpibot calibrate servos "
                          "--out FILE has them)")
    if not isinstance(trims, list) or len(trims) != 2 or not all(
            isinstance(t, int) and not isinstance(t, bool) and abs(t) <= p.TRIM_MAX
            for t in trims):
        raise GpibotError(f"{path}: link.trims: expected [left, right], whole PULSOUT units "
                          f"in -{p.TRIM_MAX}..{p.TRIM_MAX}, got {trims!r}")
    return trims[0], trims[1]
