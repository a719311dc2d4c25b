"""The synthetic camera itself: its geometry against OpenCV's forward projection, its
determinism, and that its shortcuts (robots painted in small boxes, the box filter, the
noise bank) render what the plain computation would."""

from __future__ import annotations

import numpy as np
import pytest

from gpibot.vision import render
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


def _group_frames(cam: SyntheticCamera) -> list[np.ndarray]:
    poses = [(0.1, 0.1, 0.3), (-0.2, 0.15, 2.0), (0.25, -0.2, -1.2), (-0.05, -0.25, 0.9)]
    return [cam.render(poses[0], k / 30, frame_index=k, others=poses[1:],
                       other_ids=(1, 2, 3)).image for k in range(3)]


def test_robots_painted_in_small_boxes_are_the_whole_frame_cast(monkeypatch):
    """Each robot is painted over the tiles round its footprint only: with a tile as large
    as the image (every sample of the frame cast again) the frames are the same, bit for
    bit, noise and blur included."""
    config = RenderConfig(seed=3, marker=MarkerConfig(kind="apriltag", size_m=0.08),
                          marker_supersample=3)
    small = _group_frames(SyntheticCamera(config))
    monkeypatch.setattr(render, "_TILE", 1024)
    whole = _group_frames(SyntheticCamera(config))
    assert all(np.array_equal(a, b) for a, b in zip(small, whole, strict=True))
    assert not np.array_equal(small[0], small[1])


@pytest.mark.parametrize("s", [1, 2, 3, 4])
@pytest.mark.parametrize("channels", [1, 3])
def test_box_mean_is_the_mean_of_each_block(s, channels):
    h, w = 5, 7
    samples = np.random.default_rng(s).uniform(0, 255, (h * s * w * s, channels))
    want = samples.reshape(h, s, w, s, channels).mean(axis=(1, 3))
    # Exact for a power of two; otherwise OpenCV's single-precision weights, 1e-6 DN off.
    assert np.allclose(render._box_mean(samples, h, w, s), want, rtol=0, atol=1e-5)


def test_noise_is_normal_and_independent_between_frames():
    """The sensor noise is a window into a seeded bank at an offset drawn per frame: each
    frame's is N(0, noise_sigma^2), frames' noise does not correlate, and it is the same
    for the same frame index."""
    cam = SyntheticCamera(RenderConfig(seed=4, noise_sigma=3.0))
    n = cam.config.width * cam.config.height * 3
    frames = [cam._noise(np.random.default_rng([4, k]), n).copy() for k in range(6)]
    for f in frames:
        assert abs(f.std() - 3.0) < 0.03 and abs(f.mean()) < 0.03
    corr = np.corrcoef(frames)[np.triu_indices(len(frames), 1)]
    assert np.abs(corr).max() < 0.01
    assert np.array_equal(frames[2], cam._noise(np.random.default_rng([4, 2]), n))
