"""The `gpibot` command line: one click group, with each area's commands in its own module."""

from __future__ import annotations

from typing import Any

import click
from threadpoolctl import threadpool_limits

from gpibot import __version__
from gpibot.errors import GpibotError


class _Error(click.ClickException):
    exit_code = 2  # the documented status of a GpibotError (errors.py)


class _Group(click.Group):
    """A group that turns `GpibotError` into a one-line message and exit status 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except GpibotError as exc:
            raise _Error(str(exc)) from None


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="gpibot")
@click.pass_context
def cli(ctx: click.Context) -> None:
    """Close a camera feedback loop around a Parallax Boe-Bot with GPI observers."""
    # Every command steps matrices of 8x8 at most, thousands of times: BLAS worker threads
    # only compete for the cores and make each step several times slower
    # (tools/blas_threads.py measures it; docs/bench.md).
    ctx.with_resource(threadpool_limits(limits=1))


@cli.group(cls=_Group)
def sim() -> None:
    """Simulations in simulated time, faster than real time."""


# Each area registers its commands here, one import and one add_command per command, so that
# the areas stay in their own modules.
from gpibot.commands.sim_generator import generator  # noqa: E402

sim.add_command(generator)
from gpibot.commands.sim_boebot import boebot  # noqa: E402

sim.add_command(boebot)
from gpibot.commands.sim_sweep import sweep  # noqa: E402

sim.add_command(sweep)
from gpibot.commands.link import fake_robot_command, link_group  # noqa: E402

cli.add_command(link_group)
cli.add_command(fake_robot_command)
from gpibot.commands.calibrate import calibrate  # noqa: E402

cli.add_command(calibrate)
from gpibot.commands.servos import identify_command, servos_command  # noqa: E402

calibrate.add_command(servos_command)
cli.add_command(identify_command)
from gpibot.commands.bench import bench_command  # noqa: E402
from gpibot.commands.run import run_command  # noqa: E402

cli.add_command(run_command)
cli.add_command(bench_command)
from gpibot.commands.replay import replay_command  # noqa: E402

cli.add_command(replay_command)
from gpibot.commands.view import view_command  # noqa: E402

cli.add_command(view_command)


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="gpibot")


if __name__ == "__main__":
    main()
