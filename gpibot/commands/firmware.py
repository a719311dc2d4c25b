"""``gpibot firmware flash``: flash the robot's firmware with the constants its config implies."""

from __future__ import annotations

from pathlib import Path

import click

from gpibot.clock import now
from gpibot.firmware import SHIPPED
from gpibot.firmware.tokenizer import EEPROM_BYTES, RAM_BYTES, TOKENIZER_VERSION, Tokenized
from gpibot.link.flash import build_program, firmware_constants, flash, verify
from gpibot.link.versions import describe_constants, expected_wiring
from gpibot.loop.config import load_run_config


@click.group(name="firmware")
def firmware_group() -> None:
    """The robot's firmware: flash it from here, on any OS."""


def _cons(ctx: click.Context, param: click.Parameter, items: tuple[str, ...]) -> dict[str, int]:
    out: dict[str, int] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = int(value.strip(), 0)
        except ValueError:
            sep = ""
        if not sep or not name.strip().isidentifier():
            raise click.BadParameter(f"expected NAME=VALUE with a whole number, got {item!r}")
    return out


@firmware_group.command(name="flash")
@click.argument("port")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              multiple=True, help="YAML run configuration, as for `gpibot run` (repeat to "
                                  "merge, e.g. a robot's config and its servo calibration "
                                  "fragment, whose link.trims are flashed)")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="override a config value, e.g. --set link.wiring=cable")
@click.option("--con", "cons", multiple=True, metavar="NAME=VALUE", callback=_cons,
              help="set the firmware's constant NAME (CON) to VALUE, e.g. --con SerinMs=8; "
                   "over what the config implies")
@click.option("--firmware", "firmware_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="PBASIC 2.5 file to flash [default: firmware/gpibot.bs2]")
@click.option("--link-port", default=None,
              help="the port the handshake checks the firmware on [default: the config's "
                   "link.url; for a cable, PORT itself]")
@click.option("--dry-run", is_flag=True,
              help="print the constants, the RAM and EEPROM use and the packet count; send "
                   "nothing")
def flash_command(port: str, config_path: tuple[Path, ...], overrides: tuple[str, ...],
                  cons: dict[str, int], firmware_path: Path | None, link_port: str | None,
                  dry_run: bool) -> None:
    """Flash the firmware to the BASIC Stamp 2 on its programming PORT, then check it.

    PORT is the programming cable's port (/dev/ttyUSB0, COM5, fakebot://NAME?port=programming).
    The firmware's constants come from the config (--config/--set as for `gpibot run`): the
    serial pins and Eb500 from link.wiring (Bluetooth or a cable), the trims from link.trims,
    WatchdogLoops from link.watchdog_loops; --con sets any constant by name. After the
    download the protocol's handshake on the link port must report what was flashed.
    """
    started = now()
    cfg = load_run_config(config_path or None, overrides, bench=False).link
    wiring = expected_wiring(cfg)
    link = link_port or (port if wiring == "cable" else cfg.url)
    constants = firmware_constants(cfg, cons, url=link)
    path = firmware_path or SHIPPED
    program = build_program(path, constants)
    shown = "firmware/gpibot.bs2" if firmware_path is None else str(path)
    click.echo(f"{shown} for {'a cable' if constants['Eb500'] == 0 else 'Bluetooth'} (link "
               f"port {link}): " + ", ".join(f"{k} = {v}" for k, v in constants.items()))
    click.echo(_usage(program))
    if dry_run:
        click.echo("dry run: nothing sent")
        return
    with click.progressbar(length=program.packet_count, label=f"flashing {port}",
                           show_pos=True) as bar:
        done = flash(port, program, on_packet=lambda k, total: bar.update(1))
    click.echo(f"{done.module.name} (firmware {done.module.firmware_text}) on {port}: "
               f"{done.packets} packets written and acknowledged")
    version, reply = verify(cfg, constants, url=link)
    click.echo(f"handshake on {link}: protocol version {version}{describe_constants(reply)}")
    click.echo(f"flashed and checked in {now() - started:.1f} s")


def _usage(program: Tokenized) -> str:
    used = program.program_bytes + program.data_bytes
    return (f"tokenized ({program.engine}, pbasic-tokenizer {TOKENIZER_VERSION}): RAM "
            f"{program.ram_bytes} of {RAM_BYTES} bytes, EEPROM {used} of {EEPROM_BYTES} bytes "
            f"(program {program.program_bytes}, data {program.data_bytes}), "
            f"{program.packet_count} packets")

