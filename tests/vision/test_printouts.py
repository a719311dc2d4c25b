"""`gpibot print tags` and `gpibot print board`: the printed pages are read back by the
detectors the bench uses, at the size asked for."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.vision.marker import aruco_dictionary
from gpibot.vision.printouts import PAPERS, parse_ids, robot_tags, save_pages, tag_pages

DPI = 150
PX_PER_MM = DPI / 25.4


def _print(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(cli, ["print", *args])
    return result.exit_code, result.output


def _detect(png: Path, dictionary: str) -> dict[int, np.ndarray]:
    """Corners (px, shape (4, 2), OpenCV's order) of every tag OpenCV reads on the page."""
    gray = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), params)
    corners, ids, _ = detector.detectMarkers(gray)
    return {} if ids is None else {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners,
                                                                           strict=True)}


@pytest.mark.parametrize(("dictionary", "size_m"), [("apriltag_36h11", 0.10),
                                                     ("4x4_50", 0.05)])
def test_tags_are_read_back_at_their_size_and_upright(tmp_path: Path, dictionary: str,
                                                      size_m: float) -> None:
    code, out = _print("tags", "--ids", "0-2,7", "--dictionary", dictionary, "--size-m",
                       str(size_m), "--dpi", str(DPI), "--out", str(tmp_path / "t.png"))
    assert code == 0, out
    pages = sorted(tmp_path.glob("t*.png"))
    assert [f"wrote {p}" for p in pages] == out.splitlines()
    found: dict[int, np.ndarray] = {}
    for page in pages:
        h, w = cv2.imread(str(page)).shape[:2]
        assert (w, h) == pytest.approx((210 * PX_PER_MM, 297 * PX_PER_MM), abs=1)  # A4
        found |= _detect(page, dictionary)
    assert sorted(found) == [0, 1, 2, 7]
    for corners in found.values():
        sides = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
        assert sides == pytest.approx(size_m * 1000 * PX_PER_MM, abs=1.0)
        # Top-left to top-right is the tag's image-right, the robot's front: printed
        # pointing right, along the page's arrow.
        right = corners[1] - corners[0]
        assert right[0] > 0 and abs(right[1]) < 1.0


def test_a_group_config_prints_one_tag_per_robot(tmp_path: Path) -> None:
    config = tmp_path / "lab.yaml"
    config.write_text(yaml.safe_dump({"robots": [{"marker_id": 4}, {"marker_id": 9},
                                                 {"marker_id": 2}]}))
    code, out = _print("tags", "--config", str(config), "--dpi", str(DPI), "--out",
                       str(tmp_path / "lab.png"))
    assert code == 0, out
    found: dict[int, np.ndarray] = {}
    for page in sorted(tmp_path.glob("lab*.png")):
        found |= _detect(page, "apriltag_36h11")  # the simulated bench's marker
    assert sorted(found) == [2, 4, 9]
    assert [t.robot for t in robot_tags([4, 9, 2], robots=True)] == ["robot 1", "robot 2",
                                                                     "robot 3"]


def test_a_pdf_holds_every_page_at_paper_size(tmp_path: Path) -> None:
    out = tmp_path / "tags.pdf"
    pages = tag_pages("apriltag_36h11", robot_tags(range(5), robots=False), 0.10,
                      PAPERS["a4"])
    assert len(pages) == 3  # two 10 cm tags to an A4 page
    assert save_pages(pages, out, DPI) == [out]
    pdf = out.read_bytes().decode("latin-1")
    boxes = re.findall(r"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", pdf)
    assert len(boxes) == 3
    for w, h in boxes:
        assert (float(w), float(h)) == pytest.approx((595.28, 841.89), abs=0.01)  # points


def test_letter_paper_is_letter_sized(tmp_path: Path) -> None:
    out = tmp_path / "tags.pdf"
    save_pages(tag_pages("4x4_50", robot_tags([3], robots=False), 0.08, PAPERS["letter"]),
               out, DPI)
    box = re.search(r"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]",
                    out.read_bytes().decode("latin-1"))
    assert box is not None
    assert (float(box[1]), float(box[2])) == pytest.approx((612.0, 792.0), abs=0.01)


def test_the_board_is_the_pattern_calibrate_camera_looks_for(tmp_path: Path) -> None:
    code, out = _print("board", "--board", "7x5", "--square", "0.02", "--dpi", str(DPI),
                       "--out", str(tmp_path / "b.png"))
    assert code == 0, out
    gray = cv2.imread(str(tmp_path / "b.png"), cv2.IMREAD_GRAYSCALE)
    ok, corners = cv2.findChessboardCorners(gray, (7, 5))
    assert ok
    grid = corners.reshape(5, 7, 2)
    steps = np.concatenate([np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel(),
                            np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel()])
    assert np.median(steps) == pytest.approx(20 * PX_PER_MM, abs=0.5)


@pytest.mark.parametrize(("args", "message"), [
    (["tags", "--size-m", "0.3"], "a 300 mm tag does not fit on A4 paper"),
    (["tags", "--ids", "0-3,99", "--dictionary", "4x4_50"], "marker id 99 is not in "
                                                             "dictionary '4x4_50'"),
    (["tags", "--ids", "3-1"], "'3-1' is not a range of ids"),
    (["tags", "--ids", "a"], "'a' is not an id"),
    (["tags", "--dictionary", "5x5_7"], "unknown fiducial dictionary '5x5_7'"),
    (["board", "--square", "0.04"], "a 9x6 board of 40 mm squares does not fit on A4"),
    (["board", "--board", "9"], "expected inner corners as COLSxROWS"),
])
def test_bad_requests_are_one_line_naming_the_value(tmp_path: Path, args: list[str],
                                                    message: str) -> None:
    code, out = _print(*args, "--out", str(tmp_path / "x.pdf"))
    assert code == 2
    assert message in out and "Traceback" not in out
    assert not (tmp_path / "x.pdf").exists()


def test_a_format_matplotlib_cannot_write_is_refused_first(tmp_path: Path) -> None:
    code, out = _print("tags", "--out", str(tmp_path / "tags.docx"))
    assert code == 2 and ".docx is not a figure format" in out


def test_the_largest_tag_named_in_the_error_fits() -> None:
    with pytest.raises(GpibotError, match=r"about (\d+) mm") as err:
        tag_pages("apriltag_36h11", robot_tags([0], robots=False), 0.5, PAPERS["a4"])
    largest = int(re.search(r"about (\d+) mm", str(err.value)).group(1))  # type: ignore[union-attr]
    assert len(tag_pages("apriltag_36h11", robot_tags([0], robots=False), largest / 1000,
                         PAPERS["a4"])) == 1


def test_ids_parse_in_order_each_once() -> None:
    assert parse_ids("0-3,8") == [0, 1, 2, 3, 8]
    assert parse_ids("5, 2,5,1-2") == [5, 2, 1]
