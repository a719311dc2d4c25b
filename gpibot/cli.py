"""The `gpibot` command line: one click group, with each area's commands in its own module.

The commands are listed in the tables below and imported only when one runs or shows its
own help, so that `gpibot --help` and `gpibot run --help` load neither numpy nor scipy
(docs/bench.md, "Start-up"). To add a command: write it in a module of gpibot/commands/
and add one `Lazy` line to the table of its group; tests/test_cli.py checks that each
summary is the command's own.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import click

from gpibot import __version__
from gpibot.errors import GpibotError
from gpibot.process import one_blas_thread


@dataclass(frozen=True)
class Lazy:
    """A command imported when it is used: `target` is ``module:attribute``, `summary` the
    first sentence of its help, which the group's --help lists without importing it."""

    target: str
    summary: str

    def load(self) -> click.Command:
        module, _, name = self.target.partition(":")
        command = getattr(importlib.import_module(module), name)
        assert isinstance(command, click.Command), self.target
        return command


class _Error(click.ClickException):
    exit_code = 2  # the documented status of a GpibotError (errors.py)


class _Group(click.Group):
    """A group that turns `GpibotError` into a one-line message and exit status 2, and
    whose `lazy` commands are imported only when one of them is used."""

    def __init__(self, *args: Any, lazy: Mapping[str, Lazy] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy or {})

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*self.commands, *self.lazy})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in self.lazy:
            self.commands[cmd_name] = self.lazy[cmd_name].load()
        return self.commands.get(cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """click's listing, with a lazy command's summary in place of importing it."""
        names = [n for n in self.list_commands(ctx)
                 if n not in self.commands or not self.commands[n].hidden]
        if not names:
            return
        limit = formatter.width - 6 - max(map(len, names))
        with formatter.section("Commands"):
            # A stand-in command of the summary alone: click's own shortening, no import.
            shown = [self.commands[n] if n in self.commands
                     else click.Command(n, help=self.lazy[n].summary) for n in names]
            formatter.write_dl([(c.name or "", c.get_short_help_str(limit)) for c in shown])

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except GpibotError as exc:
            raise _Error(str(exc)) from None


SIM = {
    "boebot": Lazy("gpibot.commands.sim_boebot:boebot", "Boe-Bot: the flat GPI controller "
                   "of section 4 on a simulated robot and camera."),
    "generator": Lazy("gpibot.commands.sim_generator:generator", "Synchronous generator: "
                      "1 -> 0.6 rad manoeuvre, gain-mismatch sweep, short circuit."),
    "sweep": Lazy("gpibot.commands.sim_sweep:sweep", "Many Boe-Bot runs over flags and "
                  "seeds, in parallel: a table of errors per cell."),
}
CALIBRATE = {
    "camera": Lazy("gpibot.commands.calibrate:calibrate_camera_cmd", "Intrinsics and "
                   "distortion from chessboard views; prints per-view errors."),
    "floor": Lazy("gpibot.commands.calibrate:calibrate_floor_cmd", "Where the floor is: the "
                  "camera's pose from a floor chessboard or floor markers."),
    "servos": Lazy("gpibot.commands.servos:servos_command", "Measure each servo's transfer "
                   "curve, stop pulse, deadband and lag, and the wheelbase."),
}
COMMANDS = {
    "bench": Lazy("gpibot.commands.bench:bench_command", "Host time per frame by stage "
                  "(decode, track, control, send, log) and replay speed."),
    "camera": Lazy("gpibot.commands.camera:camera_group", "Cameras: their modes, open time, "
                   "measured rate and latency."),
    "doctor": Lazy("gpibot.commands.doctor:doctor_command", "Walk the first session's "
                   "checklist: port, eb500 status pin, firmware, a receive test, the watchdog "
                   "seen by the camera, resets, camera, floor and servo calibrations."),
    "fake-robot": Lazy("gpibot.commands.link:fake_robot_command", "Run the fake robot in "
                       "real time until killed (SIGINT, SIGTERM): a BASIC Stamp 2 "
                       "interpreter running the firmware file."),
    "firmware": Lazy("gpibot.commands.firmware:firmware_group", "The robot's firmware: "
                     "flash it from here, on any OS."),
    "identify": Lazy("gpibot.commands.servos:identify_command", "Fit the servo curves, stop "
                     "pulses, lags and wheelbase to logged sessions."),
    "link": Lazy("gpibot.commands.link:link_group", "The serial / Bluetooth link to the "
                 "robot."),
    "print": Lazy("gpibot.commands.printouts:print_group", "Pages to print for the bench, at "
                  "true size: the robots' tags, the chessboard."),
    "replay": Lazy("gpibot.commands.replay:replay_command", "Re-run observer and controller "
                   "on the measurements and times logged in LOG."),
    "run": Lazy("gpibot.commands.run:run_command", "Drive the robot along a trajectory with "
                "the GPI controller, at the camera rate."),
    "view": Lazy("gpibot.commands.view:view_command", "Set the camera up: its live image and "
                 "the tracker's detections in the browser, with the reprojected floor grid "
                 "once calibrated, a sharpness figure for focusing, the brightness and "
                 "exposure, and the frame interval."),
}

@click.group(cls=_Group, lazy=COMMANDS, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="gpibot")
@click.pass_context
def cli(ctx: click.Context) -> None:
    """Close a camera feedback loop around a Parallax Boe-Bot with GPI observers."""
    ctx.with_resource(one_blas_thread())


@cli.group(cls=_Group, lazy=SIM)
def sim() -> None:
    """Simulations in simulated time, faster than real time."""


@cli.group(cls=_Group, lazy=CALIBRATE)
def calibrate() -> None:
    """Calibrate the camera (intrinsics, distortion) and the floor (metres on the floor)."""


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="gpibot")


if __name__ == "__main__":
    main()
