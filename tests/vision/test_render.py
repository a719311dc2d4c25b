"""The synthetic camera itself: its geometry against OpenCV's forward projection, and its
determinism."""

from __future__ import annotations

import numpy as np

from gpibot.vision.marker import MarkerConfig
from gpibot.vision.render import RenderConfig, SyntheticCamera
from gpibot.vision.tracker import FiducialSettings, Tracker, TrackerConfig


def test_rendered_corners_sit_where_opencv_projects_them():
    """Render by inverse ray casting, detect, and compare with cv2.projectPoints of the true
    corners: an independent check that the renderer's undistortion and ray casting are right
    (a large noise-free marker, so the detector's own error is small)."""
    marker = MarkerConfig(kind="aruco", size_m=0.3, height_m=0.05)
    cam = SyntheticCamera(RenderConfig(marker=marker, noise_sigma=0, clutter=0,
                                       light_gradient=0, light_change=0, flicker=0,
                                       dist=(-0.25, 0.08, 0.001, -0.001, 0.0)))
    tracker = Tracker(TrackerConfig(marker=marker,
                                    fiducial=FiducialSettings(corner_refinement="edge")),
                      cam.intrinsics)
    errors = []
    for pose in [(0.0, 0.0, 0.3), (-0.35, 0.2, 2.0), (0.4, -0.25, -1.0)]:
        found = tracker.track(cam.render(pose).image)
        errors.append(found.corners_px - cam.marker_corners_px(pose))
    errors = np.abs(np.array(errors))
    assert errors.mean() < 0.02 and errors.max() < 0.06


def test_frames_are_reproducible_and_noise_varies_by_frame():
    cam = SyntheticCamera(RenderConfig(seed=5))
    a = cam.render((0.1, 0.1, 0.0), 0.5, frame_index=3).image
    b = SyntheticCamera(RenderConfig(seed=5)).render((0.1, 0.1, 0.0), 0.5, frame_index=3).image
    c = cam.render((0.1, 0.1, 0.0), 0.5, frame_index=4).image
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_truth_is_the_projected_marker_centre():
    cam = SyntheticCamera(RenderConfig(marker=MarkerConfig(offset_m=(0.03, -0.01))))
    shot = cam.render((0.2, -0.1, 1.0))
    assert shot.pose == (0.2, -0.1, 1.0)
    corners = cam.marker_corners_px(shot.pose)
    # Near the image centre the projected centre is close to the mean of the corners.
    assert np.hypot(*(corners.mean(axis=0) - shot.marker_px)) < 0.05


def test_lighting_changes_the_whole_image():
    cam = SyntheticCamera(RenderConfig(light_change=0.3, flicker=0, noise_sigma=0))
    dim = cam.render((0.0, 0.0, 0.0), t=-cam.config.light_period_s / 4).image.mean()
    bright = cam.render((0.0, 0.0, 0.0), t=cam.config.light_period_s / 4).image.mean()
    assert bright / dim > 1.5
