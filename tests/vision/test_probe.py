"""`gpibot camera probe` describes the synthetic camera, a video file and an image folder."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.vision.probe import describe, probe

MODE = {"width": 352, "height": 288, "fps": 30.0}


def _image(k: int) -> np.ndarray:
    image = np.zeros((120, 160, 3), np.uint8)
    image[:, : 10 * (k + 1)] = 200
    return image


def test_an_image_folder_is_its_images(tmp_path: Path) -> None:
    for k in range(5):
        cv2.imwrite(str(tmp_path / f"shot{k}.png"), _image(k))
    report = probe(str(tmp_path), **MODE)
    assert report["kind"] == "image folder" and report["size"] == [160, 120]
    assert report["frames"] == 5 and report["format"] == "PNG"
    assert "modes" not in report
    assert "5 frames at 30 fps" in describe(report)


def test_a_video_file_is_its_container(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 15.0, (160, 120))
    for k in range(12):
        writer.write(_image(k % 5))
    writer.release()
    report = probe(str(path), **MODE)
    assert report["kind"] == "video file" and report["size"] == [160, 120]
    assert report["frames"] == 12 and report["format"] == "MJPG"
    assert report["nominal_fps"] == pytest.approx(15.0)
    assert "MJPG, 12 frames at 15 fps" in describe(report)


def test_the_synthetic_camera_is_endless_and_rendered() -> None:
    result = CliRunner().invoke(cli, ["camera", "probe", "sim://?noise_sigma=1", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["kind"] == "synthetic camera" and report["size"] == [352, 288]
    assert report["frames"] is None and report["nominal_fps"] == 30.0
    assert report["open_s"] > 0


def test_a_missing_source_is_one_line() -> None:
    result = CliRunner().invoke(cli, ["camera", "probe", "no-such-clip.avi"])
    assert result.exit_code == 2
    assert "no camera, file or folder called 'no-such-clip.avi'" in result.output
    assert "Traceback" not in result.output


def test_a_camera_index_that_does_not_exist_is_one_line() -> None:
    result = CliRunner().invoke(cli, ["camera", "probe", "57", "--seconds", "0.5"])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: camera '57': "), lines
    assert result.exception is None or isinstance(result.exception, SystemExit)
