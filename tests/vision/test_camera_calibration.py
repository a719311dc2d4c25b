"""Camera calibration on OpenCV's sample chessboards, against OpenCV's own reference."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.vision.calibration import (
    Board,
    calibrate_camera,
    find_chessboard,
    grid_bend,
    load_camera,
    views_from_images,
)
from gpibot.vision.render import RenderConfig


@pytest.fixture(scope="module")
def left(data_dir):
    return sorted(str(p) for p in (data_dir / "opencv_chessboard").glob("left*.jpg"))


@pytest.fixture(scope="module")
def reference(data_dir):
    return load_camera(data_dir / "opencv_chessboard" / "left_intrinsics.yml")


REFERENCE_RMS_PX = 0.39259098975581364  # avg_reprojection_error in left_intrinsics.yml


def test_cli_reproduces_opencv_reference(left, reference, data_dir, tmp_path):
    """The target: OpenCV's recipe (11 px half-window, fx = fy) agrees with OpenCV's
    reference within 1 px on f, 0.5 px on c and 0.03 px on RMS."""
    out = tmp_path / "cam.yaml"
    result = CliRunner().invoke(cli, [
        "calibrate", "camera", "--images", str(data_dir / "opencv_chessboard" / "left*.jpg"),
        "--board", "9x6", "--square", "0.025", "--subpix-window", "11", "--out", str(out),
        "--json"])
    assert result.exit_code == 0, result.output
    got = json.loads(result.stdout)
    assert got["views_used"] == 13
    assert abs(got["fx"] - reference.fx) < 1.0 and abs(got["fy"] - reference.fy) < 1.0
    assert abs(got["cx"] - reference.cx) < 0.5 and abs(got["cy"] - reference.cy) < 0.5
    assert abs(got["rms_px"] - REFERENCE_RMS_PX) < 0.03
    assert len(got["dist"]) == 5
    assert got["outliers"] == ["left02.jpg"]  # as in the reference: 1.18 px
    written = load_camera(out)
    assert written.fx == pytest.approx(got["fx"]) and written.size == (640, 480)


def test_adapted_window_removes_the_left02_artefact(left, reference):
    """With the half-window kept short of the next corner, left02 is an ordinary view and
    the fit is tighter; the intrinsics stay within a few px of the reference."""
    board = Board.parse("9x6", 0.025)
    views, size = views_from_images(left, board)
    cal = calibrate_camera(views, board, size)
    assert cal.outliers == ()
    assert cal.view_errors["left02.jpg"] < 0.4
    assert cal.rms_px < 0.25
    assert abs(cal.intrinsics.fx - reference.fx) < 3.0
    assert abs(cal.intrinsics.cx - reference.cx) < 1.0
    assert abs(cal.intrinsics.cy - reference.cy) < 2.0


def test_drop_outliers_recalibrates_without_them(left):
    board = Board.parse("9x6", 0.025)
    views, size = views_from_images(left, board, subpix_half=11)
    cal = calibrate_camera(views, board, size, drop_outliers=True)
    assert cal.rejected == ("left02.jpg",)
    assert "left02.jpg" not in cal.view_errors and len(cal.view_errors) == 12
    assert cal.rms_px < 0.3


def test_live_mode_collects_views_from_a_source(data_dir, tmp_path):
    """Live mode reads a frame source (an image folder stands in for a camera), keeps frames
    where the board has moved enough, reports progress, and stops at --views."""
    out = tmp_path / "live.yaml"
    args = ["calibrate", "camera", "--camera", str(data_dir / "opencv_chessboard" / "left*.jpg"),
            "--board", "9x6", "--square", "0.025", "--out", str(out)]
    result = CliRunner().invoke(cli, [*args, "--views", "6"])
    assert result.exit_code == 0, result.output
    assert "view 6/6: frame 5, board moved" in result.stderr
    assert "6 views of a 9x6 board, 640x480 px" in result.stdout
    assert out.exists()
    # Frames too like an earlier view are skipped: the 13 images give fewer than 13 views.
    strict = CliRunner().invoke(cli, [*args, "--views", "13", "--min-motion", "0.1"])
    assert strict.exit_code == 0, strict.output
    kept = strict.stderr.count("view ")
    assert 3 <= kept < 13
    assert f"{kept} views of a 9x6 board" in strict.stdout


def test_too_few_views_and_bad_boards_are_clear_errors(left):
    with pytest.raises(GpibotError, match="COLSxROWS"):
        Board.parse("9by6", 0.025)
    with pytest.raises(GpibotError, match="> 0"):
        Board.parse("9x6", 0.0)
    board = Board.parse("9x6", 0.025)
    views, size = views_from_images(left[:2], board)
    with pytest.raises(GpibotError, match="at least 3 views"):
        calibrate_camera(views, board, size)
    wrong = Board.parse("7x5", 0.025)
    result = CliRunner().invoke(cli, ["calibrate", "camera", "--images", left[0], "--board",
                                      "7x5", "--square", "0.025", "--out", "/dev/null"])
    assert result.exit_code != 0 and "at least 3 views" in result.output
    assert views_from_images(left[:1], wrong)[0] == []


def test_a_corner_off_the_grid_is_caught(left):
    board = Board.parse("9x6", 0.025)
    corners = find_chessboard(cv2.imread(left[0], cv2.IMREAD_GRAYSCALE), board)
    assert grid_bend(corners, board) < 0.15
    spacing = np.linalg.norm(corners[1] - corners[0])
    moved = corners.copy()
    moved[4] += (0.5 * spacing, spacing)  # one square down and half across, as OpenCV did
    assert grid_bend(moved, board) > 1.0


def test_live_calibration_of_the_synthetic_camera_finds_its_true_intrinsics(tmp_path):
    """A chessboard held at varied angles in front of the synthetic camera: the calibration
    must recover the renderer's true intrinsics (the check against ground truth that OpenCV's
    sample images cannot give)."""
    url = ("sim://?held_board.cols=9&held_board.rows=6&held_board.square_m=0.03"
           "&held_board.distance_m=0.6&robot=none&supersample=2&clutter=2")
    result = CliRunner().invoke(cli, ["calibrate", "camera", "--camera", url, "--board", "9x6",
                                      "--square", "0.03", "--views", "15", "--json",
                                      "--out", str(tmp_path / "sim.yaml")])
    assert result.exit_code == 0, result.output
    got = json.loads(result.stdout)
    true = RenderConfig().intrinsics()
    assert got["views_used"] == 15 and got["rms_px"] < 0.15
    assert abs(got["fx"] - true.fx) < 1.0
    assert abs(got["cx"] - true.cx) < 1.0 and abs(got["cy"] - true.cy) < 1.0
    assert abs(got["dist"][0] - true.dist[0]) < 0.01
