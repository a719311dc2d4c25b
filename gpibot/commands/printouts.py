"""`gpibot print tags` and `gpibot print board`: the pages a bench needs, at true size."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from gpibot.commands.types import POSITIVE
from gpibot.errors import GpibotError
from gpibot.outputs import check_figure

if TYPE_CHECKING:
    from gpibot.loop.config import RunConfig
    from gpibot.vision.marker import MarkerConfig

_PAPER = click.Choice(["a4", "a3", "letter", "tabloid"], case_sensitive=False)
_OUT_HELP = ("The file to write: .pdf (every page in one file), or .png / .svg (one file per "
             "page, numbered when there are several).")


def configured_marker(cfg: RunConfig) -> MarkerConfig:
    """The marker `gpibot run` would look for with `cfg`: `camera.tracker`'s; without one,
    on the simulated bench the one its camera draws (`sim.marker_*`), on a real camera the
    tracker's default."""
    from gpibot.vision.marker import MarkerConfig
    from gpibot.vision.pipeline import load_tracker

    if cfg.camera.tracker:
        return load_tracker(cfg.camera.tracker).marker
    if cfg.simulated:
        return MarkerConfig(dictionary=cfg.sim.marker_dictionary, size_m=cfg.sim.marker_size_m)
    return MarkerConfig()


def _written(paths: list[Path]) -> None:
    for p in paths:
        click.echo(f"wrote {p}")


@click.group("print")
def print_group() -> None:
    """Pages to print for the bench, at true size: the robots' tags, the chessboard."""


@print_group.command("tags")
@click.option("--config", "config_path", multiple=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="YAML run configuration, as for gpibot run: its robots' marker ids and its "
                   "marker (camera.tracker's, or the simulated bench's); default: the "
                   "simulated bench's.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a config value, as for gpibot run.")
@click.option("--ids", metavar="IDS", help="Tag ids instead of the config's, e.g. 0-7 or "
              "0,2,5.")
@click.option("--dictionary", metavar="NAME", help="Fiducial family instead of the "
              "config's, e.g. apriltag_36h11 or 4x4_50.")
@click.option("--size-m", "size_m", type=POSITIVE, metavar="M",
              help="Side of each tag's black square, m, instead of the config's.")
@click.option("--paper", type=_PAPER, default="a4", show_default=True)
@click.option("--dpi", type=click.IntRange(72, 1200), default=300, show_default=True,
              help="Dots per inch of a .png.")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help=_OUT_HELP)
def print_tags_command(config_path: tuple[Path, ...], overrides: tuple[str, ...],
                       ids: str | None, dictionary: str | None, size_m: float | None,
                       paper: str, dpi: int, out: Path) -> None:
    """The robots' tags at their true size, each labelled with its id (and robot), with an
    arrow to the robot's front and a scale bar to check the printer against.

    With a group config (robots:), one tag per robot, labelled robot 1, robot 2, ..."""
    from gpibot.loop.config import load_run_config
    from gpibot.vision.printouts import PAPERS, parse_ids, robot_tags, save_pages, tag_pages

    check_figure(out, "--out")
    cfg = load_run_config(config_path or None, overrides, bench=False)
    marker = configured_marker(cfg)
    if ids is not None:
        tags = robot_tags(parse_ids(ids), robots=False)
    elif cfg.robots:
        tags = robot_tags((r.marker_id for r in cfg.robots), robots=True)
    elif marker.marker_id < 0:
        raise GpibotError("the config's marker_id is -1 (any tag): give the ids to print "
                          "with --ids")
    else:
        tags = robot_tags([marker.marker_id], robots=False)
    pages = tag_pages(dictionary or marker.dictionary, tags, size_m or marker.size_m,
                      PAPERS[paper.lower()])
    _written(save_pages(pages, out, dpi))


@print_group.command("board")
@click.option("--board", "pattern", default="9x6", show_default=True, metavar="COLSxROWS",
              help="Inner corners, as gpibot calibrate camera --board takes them.")
@click.option("--square", "square_m", type=POSITIVE, default=0.02, show_default=True,
              metavar="M", help="Side of a square, m.")
@click.option("--paper", type=_PAPER, default="a4", show_default=True)
@click.option("--dpi", type=click.IntRange(72, 1200), default=300, show_default=True,
              help="Dots per inch of a .png.")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help=_OUT_HELP)
def print_board_command(pattern: str, square_m: float, paper: str, dpi: int,
                        out: Path) -> None:
    """The chessboard for gpibot calibrate camera, at its true size, with a scale bar."""
    from gpibot.vision.calibration import Board
    from gpibot.vision.printouts import PAPERS, board_page, save_pages

    check_figure(out, "--out")
    board = Board.parse(pattern, square_m)
    page = board_page(board.cols, board.rows, board.square_m, PAPERS[paper.lower()])
    _written(save_pages([page], out, dpi))
