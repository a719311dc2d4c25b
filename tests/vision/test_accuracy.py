"""The accuracy target: on the synthetic 352x288 camera with a 1.5 m field of view, the mean
position error against ground truth is at most 2 mm, for both kinds of marker.

The chain is the real one: render (distortion, tilt, blur, noise, lighting, clutter) ->
track -> undistort -> map onto the marker's plane -> subtract the marker offset. The floor
calibration is not the renderer's truth but is itself measured from a rendered floor
chessboard, as a user would make it (the intrinsics are the true ones: a planar floor view
cannot calibrate focal length).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gpibot.vision.calibration import (
    Board,
    FloorCalibration,
    calibrate_floor,
    floor_points_from_chessboard,
)
from gpibot.vision.camera import SimSource, circle_poses
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.pipeline import VisionMeasurer
from gpibot.vision.render import FloorBoard, RenderConfig, SyntheticCamera
from gpibot.vision.tracker import TrackerConfig

MARKERS = {
    "disc": MarkerConfig(kind="disc", size_m=0.06),
    "aruco": MarkerConfig(kind="aruco", dictionary="4x4_50", size_m=0.08,
                          offset_m=(0.025, -0.01)),
    "apriltag": MarkerConfig(kind="aruco", dictionary="apriltag_36h11", marker_id=5,
                             size_m=0.08),
}
N_POSES = 40


@pytest.fixture(scope="module")
def floor():
    """The floor calibration a user would make: a 9x6 board of 10 cm squares on the floor."""
    cam = SyntheticCamera(RenderConfig(board=FloorBoard(9, 6, 0.1, (-0.4, -0.25)), clutter=0))
    image = cam.render((1e3, 1e3, 0.0)).image
    pix, flo = floor_points_from_chessboard(image, Board(9, 6, 0.1), cam.intrinsics,
                                            (-0.4, -0.25, 0.0))
    return calibrate_floor(pix, flo, cam.intrinsics)


def _poses(seed: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    # The whole view but a robot's half-length from the edges: +-0.62 m by +-0.47 m.
    return [(rng.uniform(-0.62, 0.62), rng.uniform(-0.47, 0.47), rng.uniform(-math.pi, math.pi))
            for _ in range(N_POSES)]


@pytest.mark.parametrize("kind", list(MARKERS))
def test_mean_position_error_within_2_mm(kind, floor):
    marker = MARKERS[kind]
    poses = _poses(seed=11)
    source = SimSource(RenderConfig(marker=marker, width=352, height=288, field_of_view_m=1.5),
                       poses=lambda t: poses[round(t * 30)])
    measurer = VisionMeasurer(floor, TrackerConfig(marker=marker))
    errors, headings = [], []
    for frame in source:
        measurer.reset()  # every pose is a new place: no search window
        m = measurer.measure(frame)
        assert m.found, f"frame {frame.index}: {m.reason}"
        errors.append(math.dist(m.xy_m, frame.truth[:2]) * 1e3)
        if m.theta_rad is not None:
            headings.append(abs(math.remainder(m.theta_rad - frame.truth[2], math.tau)))
        if frame.index == N_POSES - 1:
            break
    assert np.mean(errors) <= 2.0
    assert np.max(errors) <= 5.0
    if kind != "disc":
        assert math.degrees(np.mean(headings)) < 1.0


def test_tracking_a_moving_robot_uses_the_search_window(floor):
    """Consecutive frames of a driving robot are found in the window around the last fix."""
    marker = MARKERS["aruco"]
    source = SimSource(RenderConfig(marker=marker))
    measurer = VisionMeasurer(floor, TrackerConfig(marker=marker))
    searched = []
    for frame in source:
        m = measurer.measure(frame)
        assert m.found and math.dist(m.xy_m, frame.truth[:2]) < 0.003
        searched.append(m.searched)
        if frame.index == 14:
            break
    assert searched[0] == "frame" and set(searched[1:]) == {"roi"}


@pytest.mark.parametrize("kind", ["aruco", "disc"])
def test_motion_blur_at_top_speed(kind, floor):
    """A whole 1/30 s exposure at the Boe-Bot's top speed (0.17 m/s, 1.3 px of smear): the
    frame is stamped mid-exposure, and the blurred marker still measures to within 2 mm."""
    marker = MARKERS[kind]
    poses = circle_poses(0.35, 0.17)
    blurred = SimSource(RenderConfig(marker=marker, exposure_s=1 / 30), poses=poses)
    sharp = SimSource(RenderConfig(marker=marker), poses=poses)
    measurer = VisionMeasurer(floor, TrackerConfig(marker=marker))
    errors = []
    for frame, still in itertools.islice(zip(blurred, sharp, strict=True), 12):
        assert not np.array_equal(frame.image, still.image)
        m = measurer.measure(frame)
        assert m.found, m.reason
        errors.append(math.dist(m.xy_m, frame.truth[:2]) * 1e3)
    assert np.mean(errors) <= 2.0


def test_search_window_grows_with_the_marker_at_1280x720():
    """An 8 cm marker is 68 px wide at 1280x720: the configured 40 px window is widened to
    twice the marker's size, so tracking stays in the window."""
    source = SimSource(RenderConfig(width=1280, height=720, supersample=1))
    measurer = VisionMeasurer(FloorCalibration(source.camera.intrinsics, source.camera.pose))
    searched = [measurer.measure(frame).searched for frame in itertools.islice(source, 5)]
    assert searched == ["frame", "roi", "roi", "roi", "roi"]
