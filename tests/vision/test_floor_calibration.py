"""Floor calibration on synthetic floors whose true camera pose is known."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.vision.calibration import (
    Board,
    calibrate_floor,
    floor_points_from_chessboard,
    load_floor,
    save_floor,
)
from gpibot.vision.geometry import plane_to_pixels
from gpibot.vision.render import FloorBoard, RenderConfig, SyntheticCamera

BOARD = Board(9, 6, 0.1)


def _scene(**board) -> SyntheticCamera:
    return SyntheticCamera(RenderConfig(board=FloorBoard(9, 6, 0.1, **board), clutter=0))


def _check_mapping(cal, cam, tol_mm):
    """Floor points across the view map to the pixels the true camera sees them at."""
    rng = np.random.default_rng(7)
    xy = np.column_stack([rng.uniform(-0.6, 0.6, 50), rng.uniform(-0.45, 0.45, 50)])
    px = plane_to_pixels(xy, cam.intrinsics, cam.pose)
    err = np.linalg.norm(cal.to_floor(px) - xy, axis=1) * 1e3
    assert err.max() < tol_mm


@pytest.mark.parametrize("origin,yaw", [((-0.4, -0.25), 0.0), ((0.4, 0.25), 180.0),
                                        ((-0.3, 0.35), -90.0)])
def test_chessboard_gives_the_true_pose(origin, yaw):
    """Whichever way the board lies, its origin is the corner by the black corner square,
    and the recovered mapping matches the true camera to well under a millimetre."""
    cam = _scene(origin_m=origin, yaw_deg=yaw)
    shot = cam.render((5.0, 5.0, 0.0))  # robot out of view
    pix, flo = floor_points_from_chessboard(shot.image, BOARD, cam.intrinsics,
                                            (origin[0], origin[1], yaw))
    cal = calibrate_floor(pix, flo, cam.intrinsics)
    assert cal.points == 54
    assert cal.residual_rms_mm < 0.5
    assert np.allclose(cal.pose.camera_centre, cam.pose.camera_centre, atol=0.005)
    _check_mapping(cal, cam, tol_mm=1.0)


def test_floor_file_round_trip(tmp_path):
    cam = _scene(origin_m=(-0.4, -0.25))
    pix, flo = floor_points_from_chessboard(cam.render((5.0, 5.0, 0.0)).image, BOARD,
                                            cam.intrinsics, (-0.4, -0.25, 0.0))
    cal = calibrate_floor(pix, flo, cam.intrinsics)
    save_floor(tmp_path / "floor.yaml", cal, "test")
    back = load_floor(tmp_path / "floor.yaml")
    assert back.camera == cal.camera and back.pose == cal.pose
    assert back.residual_rms_mm == pytest.approx(cal.residual_rms_mm)


def _write_intrinsics(path, k):
    path.write_text(f"camera: {{width: {k.width}, height: {k.height}, fx: {k.fx}, fy: {k.fy}, "
                    f"cx: {k.cx}, cy: {k.cy}, dist: {list(k.dist)}}}\n")


def test_cli_floor_from_a_simulated_chessboard(tmp_path):
    cam = SyntheticCamera(RenderConfig())
    _write_intrinsics(tmp_path / "cam.yaml", cam.intrinsics)
    url = ("sim://?board.cols=9&board.rows=6&board.square_m=0.1&board.origin_m=[-0.4,-0.25]"
           "&robot=none")
    result = CliRunner().invoke(cli, [
        "calibrate", "floor", "--camera-cal", str(tmp_path / "cam.yaml"), "--camera", url,
        "--average", "4", "--board", "9x6", "--square", "0.1", "--origin", "-0.4,-0.25,0",
        "--out", str(tmp_path / "floor.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    got = json.loads(result.stdout)
    assert got["points"] == 54 and got["residual_rms_mm"] < 0.5
    assert got["camera_position_m"][2] == pytest.approx(1.3, abs=0.005)
    _check_mapping(load_floor(tmp_path / "floor.yaml"), cam, tol_mm=1.0)


def test_cli_floor_from_markers(tmp_path):
    layout = tmp_path / "layout.yaml"
    layout.write_text("dictionary: 4x4_50\nsize_m: 0.1\nmarkers:\n"
                      "  10: [-0.5, -0.35]\n  11: [0.5, -0.35, 90]\n"
                      "  12: [0.5, 0.35, 180]\n  13: [-0.5, 0.35, 0, 0.12]\n")
    cam = SyntheticCamera(RenderConfig(floor_markers=str(layout), clutter=0))
    _write_intrinsics(tmp_path / "cam.yaml", cam.intrinsics)
    url = f"sim://?floor_markers={layout}&clutter=0&robot=none"
    result = CliRunner().invoke(cli, [
        "calibrate", "floor", "--camera-cal", str(tmp_path / "cam.yaml"), "--camera", url,
        "--average", "4", "--markers", str(layout), "--out", str(tmp_path / "floor.yaml")])
    assert result.exit_code == 0, result.output
    assert "16 floor points (markers 10, 11, 12, 13" in result.stdout
    cal = load_floor(tmp_path / "floor.yaml")
    assert cal.residual_rms_mm < 1.0
    _check_mapping(cal, cam, tol_mm=2.0)


def test_floor_errors_name_the_problem(tmp_path):
    cam = SyntheticCamera(RenderConfig(clutter=0))
    empty = cam.render((5.0, 5.0, 0.0)).image
    with pytest.raises(GpibotError, match="no 9x6 chessboard"):
        floor_points_from_chessboard(empty, BOARD, cam.intrinsics)
    with pytest.raises(GpibotError, match="looks the same turned round"):
        floor_points_from_chessboard(empty, Board(8, 6, 0.1), cam.intrinsics)
    with pytest.raises(GpibotError, match="at least 4 points"):
        calibrate_floor(np.zeros((3, 2)), np.zeros((3, 2)), cam.intrinsics)
    line = np.column_stack([np.linspace(0, 1, 6), np.zeros(6)])
    with pytest.raises(GpibotError, match="one line"):
        calibrate_floor(plane_to_pixels(line, cam.intrinsics, cam.pose), line, cam.intrinsics)
    # Mirrored floor points (y flipped) put the camera under the floor.
    sq = np.array([[0, 0], [0.3, 0], [0.3, 0.2], [0, 0.2], [0.15, 0.1]])
    px = plane_to_pixels(sq, cam.intrinsics, cam.pose)
    with pytest.raises(GpibotError, match="mirrored"):
        calibrate_floor(px, sq * [1, -1], cam.intrinsics)
    (tmp_path / "cam.yaml").write_text("camera: {width: 352, height: 288, fx: 300}\n")
    result = CliRunner().invoke(cli, ["calibrate", "floor", "--camera-cal",
                                      str(tmp_path / "cam.yaml"), "--camera", "sim://",
                                      "--board", "9x6", "--square", "0.1", "--out", "x.yaml"])
    assert result.exit_code != 0 and "camera: fy: required key is missing" in result.output
