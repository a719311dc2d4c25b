"""Pages to print for the bench, drawn at their true size: the robots' tags and the
chessboard that `gpibot calibrate camera` looks for.

Every page is drawn in millimetres on the paper (`Paper`), black cells as exact vector
rectangles, with a 100 mm scale bar: a printer set to "fit to page" shrinks the page by a
few per cent, which would put every position the camera measures off by as much, so the
page says to print at actual size and to measure the bar and each tag. The tracker needs
the tag's side (`marker.size_m`) as printed, not as asked for.

A tag is drawn with its quiet zone (white, one cell wide at least: the tracker finds the
black border against it) and a label naming its id, dictionary, side and, for a group, its
robot, with an arrow to the robot's front: the tracker reads the tag's image-right as the
robot's +x (`gpibot.vision.marker`), so a tag mounted turned makes the heading wrong by
the turn.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gpibot.errors import GpibotError
from gpibot.vision.marker import marker_cells

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

MM_PER_INCH = 25.4
MARGIN_MM = 10.0
"""The page's blank edge (mm): most printers cannot print the outer 4 to 6 mm."""
HEADER_MM = 26.0
"""The band at the top of a page for its title, the scale bar and the advice (mm)."""
SCALE_BAR_MM = 100.0
LABEL_MM = 8.0
"""The band to the right of each tag for its label and front arrow (mm): beside the tag,
not under it, so that two 10 cm tags fit one above the other on A4."""
GAP_MM = 4.0
"""The space between two tags' quiet zones (mm)."""
MIN_QUIET_MM = 4.0
MAX_QUIET_MM = 10.0


def quiet_mm(cell_mm: float) -> float:
    """The white margin around a tag or a board (mm): one cell, within 4 to 10 mm (a
    4x4 tag's cells are large, and the border only needs to stand out against the robot)."""
    return max(MIN_QUIET_MM, min(cell_mm, MAX_QUIET_MM))


@dataclass(frozen=True)
class Paper:
    """A sheet of paper, portrait: `width_mm` x `height_mm`."""

    name: str
    width_mm: float
    height_mm: float


PAPERS = {"a4": Paper("A4", 210.0, 297.0), "a3": Paper("A3", 297.0, 420.0),
          "letter": Paper("Letter", 215.9, 279.4), "tabloid": Paper("Tabloid", 279.4, 431.8)}


@dataclass(frozen=True)
class Tag:
    """One tag to print: its id in `dictionary`, and the label's robot ("" for none)."""

    marker_id: int
    robot: str = ""


def parse_ids(spec: str) -> list[int]:
    """Tag ids from "0-7", "0,2,5" or "0-3,8" (in the order given, each once)."""
    ids: list[int] = []
    for part in (p.strip() for p in spec.split(",")):
        first, dash, last = part.partition("-")
        try:
            lo = int(first)
            hi = int(last) if dash else lo
        except ValueError:
            raise GpibotError(f"--ids {spec!r}: {part!r} is not an id or a range such as "
                              "0-7") from None
        if lo < 0 or hi < lo:
            raise GpibotError(f"--ids {spec!r}: {part!r} is not a range of ids from low to "
                              "high, each 0 or more")
        ids += [k for k in range(lo, hi + 1) if k not in ids]
    return ids


def _figure(width_mm: float, height_mm: float) -> tuple[Figure, Axes]:
    """A page of `width_mm` x `height_mm` whose data coordinates are millimetres from its
    bottom-left corner."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_mm / MM_PER_INCH, height_mm / MM_PER_INCH))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0.0, width_mm)
    ax.set_ylim(0.0, height_mm)
    ax.set_axis_off()
    return fig, ax


def _cells(ax: Axes, black: np.ndarray, x0: float, y0: float, cell_mm: float) -> None:
    """Draw the True cells of `black` (shape (rows, cols), row 0 at the top) as black
    squares of `cell_mm`, the grid's bottom-left corner at (x0, y0) mm. Each row's runs are
    one rectangle, and none is antialiased, so that no seam shows between two cells."""
    from matplotlib.collections import PolyCollection

    rows = black.shape[0]
    boxes = []
    for r, row in enumerate(black):
        edges = np.flatnonzero(np.diff(np.concatenate(([0], row.astype(np.int8), [0]))))
        y = y0 + (rows - 1 - r) * cell_mm
        for c0, c1 in zip(edges[::2], edges[1::2], strict=True):
            xa, xb = x0 + c0 * cell_mm, x0 + c1 * cell_mm
            boxes.append([(xa, y), (xb, y), (xb, y + cell_mm), (xa, y + cell_mm)])
    ax.add_collection(PolyCollection(boxes, facecolors="black", edgecolors="none",
                                     linewidths=0, antialiaseds=False))


def _header(ax: Axes, top: float, title: str, advice: str) -> None:
    """The title, the 100 mm scale bar and the printing advice, under `top` (mm)."""
    ax.text(MARGIN_MM, top - 5.0, title, fontsize=11, weight="bold", va="top")
    y = top - 13.0
    ax.plot([MARGIN_MM, MARGIN_MM + SCALE_BAR_MM], [y, y], color="black", lw=1.2)
    for x in (MARGIN_MM, MARGIN_MM + SCALE_BAR_MM):
        ax.plot([x, x], [y - 2.0, y + 2.0], color="black", lw=1.2)
    ax.text(MARGIN_MM + SCALE_BAR_MM + 3.0, y, f"this bar must measure {SCALE_BAR_MM:g} mm",
            fontsize=8, va="center")
    ax.text(MARGIN_MM, y - 5.0, advice, fontsize=7, va="top", wrap=False)


def tag_pages(dictionary: str, tags: Sequence[Tag], size_m: float, paper: Paper
              ) -> list[Figure]:
    """Pages with `tags` of `dictionary`, each `size_m` on a side (the outer black border),
    as many to a page as fit; raises `GpibotError` if one does not fit on `paper`, or an id
    is not in the dictionary."""
    if not tags:
        raise GpibotError("no tags to print")
    grids = [~marker_cells(dictionary, t.marker_id) for t in tags]
    side = size_m * 1000.0
    cell = side / grids[0].shape[0]
    quiet = quiet_mm(cell)
    pitch_x = side + 2 * quiet + LABEL_MM + GAP_MM
    pitch_y = side + 2 * quiet + GAP_MM
    usable_w = paper.width_mm - 2 * MARGIN_MM
    usable_h = paper.height_mm - 2 * MARGIN_MM - HEADER_MM
    cols = int((usable_w + GAP_MM) // pitch_x)
    rows = int((usable_h + GAP_MM) // pitch_y)
    if cols < 1 or rows < 1:
        largest = min(usable_w - 2 * MAX_QUIET_MM - LABEL_MM, usable_h - 2 * MAX_QUIET_MM)
        raise GpibotError(f"a {side:g} mm tag does not fit on {paper.name} paper with its "
                          f"quiet zone and label; the largest that fits is about "
                          f"{math.floor(largest)} mm (--size-m {math.floor(largest) / 1000:g})")
    per_page = cols * rows
    advice = ("Print at actual size (100 %, not 'fit to page'). Measure each tag's black "
              "square and set marker.size_m to it.\nMount each tag flat on the robot, its "
              "arrow to the robot's front; cut along the grey lines.")
    pages = []
    for first in range(0, len(tags), per_page):
        fig, ax = _figure(paper.width_mm, paper.height_mm)
        top = paper.height_mm - MARGIN_MM
        page = first // per_page + 1
        count = math.ceil(len(tags) / per_page)
        title = (f"gpibot tags: {dictionary}, {side:g} mm"
                 + (f" (page {page} of {count})" if count > 1 else ""))
        _header(ax, top, title, advice)
        for k, (tag, grid) in enumerate(zip(tags[first:first + per_page],
                                            grids[first:first + per_page], strict=True)):
            r, c = divmod(k, cols)
            left = MARGIN_MM + c * pitch_x
            bottom = top - HEADER_MM - (r + 1) * pitch_y + GAP_MM
            _tag(ax, tag, grid, dictionary, side, quiet, left, bottom)
        pages.append(fig)
    return pages


def _tag(ax: Axes, tag: Tag, black: np.ndarray, dictionary: str, side: float, quiet: float,
         left: float, bottom: float) -> None:
    """One tag, its quiet zone's bottom-left corner at (left, bottom) mm, its label (read
    from the top down) and front arrow in the LABEL_MM band to its right, and a grey
    cutting line round both."""
    from matplotlib.patches import FancyArrow, Rectangle

    box = side + 2 * quiet
    ax.add_patch(Rectangle((left, bottom), box + LABEL_MM, box, fill=False,
                           edgecolor="0.6", lw=0.4, ls=(0, (4, 3))))
    _cells(ax, black, left + quiet, bottom + quiet, side / black.shape[0])
    band = left + box + LABEL_MM / 2
    name = f"{tag.robot} · " if tag.robot else ""
    ax.text(band, bottom + box - 2.0, f"{name}id {tag.marker_id} · {dictionary} · "
            f"{side:g} mm", fontsize=6.5, rotation=270, ha="center", va="top")
    ax.add_patch(FancyArrow(band - 3.5, bottom + 9.0, 7.0, 0.0, width=0.6, head_width=2.6,
                            head_length=2.4, color="black", length_includes_head=True))
    ax.text(band, bottom + 12.0, "front", fontsize=6, rotation=270, ha="center", va="bottom")


def board_page(cols: int, rows: int, square_m: float, paper: Paper) -> Figure:
    """A chessboard of `cols` x `rows` inner corners (OpenCV's pattern, as
    `gpibot calibrate camera --board` takes it) of `square_m` squares, on `paper` turned to
    fit, with a white border (`quiet_mm`); raises `GpibotError` if it does not fit."""
    square = square_m * 1000.0
    width, height = (cols + 1) * square, (rows + 1) * square
    turns = ((paper.width_mm, paper.height_mm), (paper.height_mm, paper.width_mm))

    def room(w_mm: float, h_mm: float, border: float) -> tuple[float, float]:
        return (w_mm - 2 * MARGIN_MM - 2 * border,
                h_mm - 2 * MARGIN_MM - HEADER_MM - 2 * border)

    for w_mm, h_mm in turns:
        room_w, room_h = room(w_mm, h_mm, quiet_mm(square))
        if width <= room_w and height <= room_h:
            break
    else:
        fit = max(min(rw / (cols + 1), rh / (rows + 1))
                  for rw, rh in (room(w, h, MAX_QUIET_MM) for w, h in turns))
        raise GpibotError(f"a {cols}x{rows} board of {square:g} mm squares does not fit on "
                          f"{paper.name} paper with its white border; the largest square "
                          f"that fits is about {math.floor(fit)} mm "
                          f"(--square {math.floor(fit) / 1000:g})")
    fig, ax = _figure(w_mm, h_mm)
    top = h_mm - MARGIN_MM
    _header(ax, top, f"gpibot chessboard: {cols}x{rows} inner corners, {square:g} mm "
            "squares", "Print at actual size (100 %, not 'fit to page') and measure a square. "
            f"Glue it flat to card.\nThen: gpibot calibrate camera --board {cols}x{rows} "
            f"--square {square_m:g} (the square you measured, m)")
    black = (np.add.outer(np.arange(rows + 1), np.arange(cols + 1)) % 2) == 0
    x0 = (w_mm - width) / 2
    y0 = MARGIN_MM + (top - HEADER_MM - MARGIN_MM - height) / 2
    _cells(ax, black, x0, y0, square)
    return fig


def save_pages(pages: Sequence[Figure], path: Path, dpi: int) -> list[Path]:
    """Write `pages` to `path`: one PDF of every page, or for another format matplotlib
    writes (.png, .svg) one file per page, numbered from -1 when there are several. Raster
    pages are `dpi` dots per inch. Returns the files written."""
    if path.suffix.lower() == ".pdf":
        from matplotlib.backends.backend_pdf import PdfPages

        with PdfPages(path) as pdf:
            for fig in pages:
                pdf.savefig(fig)
        return [path]
    paths = ([path] if len(pages) == 1 else
             [path.with_name(f"{path.stem}-{k}{path.suffix}") for k in range(1, len(pages) + 1)])
    for fig, out in zip(pages, paths, strict=True):
        fig.savefig(out, dpi=dpi)
    return paths


def robot_tags(ids: Iterable[int], robots: bool) -> list[Tag]:
    """The tags of `ids`, labelled "robot 1", "robot 2", ... in order when `robots`."""
    return [Tag(k, f"robot {n}" if robots else "") for n, k in enumerate(ids, 1)]
