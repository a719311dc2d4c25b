"""Detection and accuracy floors in the renderer's "hard" camera conditions (noise 6 DN,
1 px blur, light halving across the image and changing by 30 %, a full 1/30 s exposure of a
robot moving at 0.17 m/s and turning at up to 2 rad/s), on small seeded blocks of 352x288
frames, side by side with AprilTag 3 on the same frames. tools/tracker_bench.py measures the
same on 300-frame blocks."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from gpibot.testing.blocks import render_block, scene
from gpibot.vision.apriltag3 import AprilTag3
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.render import SyntheticCamera
from gpibot.vision.tracker import Detection, Motion, Tracker, TrackerConfig

TAG = MarkerConfig(kind="aruco", dictionary="apriltag_36h11", size_m=0.08)
FRAMES = 24


@pytest.fixture(scope="module")
def hard_tags():
    cfg = scene(352, 288, TAG, "hard", seed=5)
    return cfg, render_block(cfg, FRAMES, seed=5)


def _centre_error(d: Detection, shot) -> float:
    return math.dist(d.centre_px, shot.centre_px)


@pytest.mark.parametrize("searched", ["frame", "roi"])
def test_hard_block_apriltag_found_and_better_than_apriltag3(hard_tags, searched):
    cfg, shots = hard_tags
    tracker = Tracker(TrackerConfig(marker=TAG), cfg.intrinsics())
    reference = AprilTag3(TAG.dictionary)
    ours, theirs = [], []
    for shot in shots:
        hint = (shot.centre_px[0] + 2.5, shot.centre_px[1] - 1.5) if searched == "roi" else None
        d = tracker.track(shot.image, hint, 40)
        assert isinstance(d, Detection), d.reason
        assert d.searched == searched
        ours.append(_centre_error(d, shot))
        tag = [t for t in reference.detect(cv2.cvtColor(shot.image, cv2.COLOR_BGR2GRAY))
               if t.tag_id == 0]
        assert len(tag) == 1
        c = tag[0].corners_px
        theirs.append(float(np.linalg.norm(c.mean(axis=0) - shot.centre_px)))
    assert max(ours) < 1.0  # every detection is the marker, none a false one
    # Measured 0.023 px against AprilTag 3's 0.103 px on 300 frames (tools/tracker_bench.py).
    assert np.mean(ours) <= 0.05
    assert np.mean(ours) < 0.7 * np.mean(theirs)


def test_hard_block_disc_found_to_a_tenth_of_a_pixel():
    disc = MarkerConfig(kind="disc", size_m=0.06)
    cfg = scene(352, 288, disc, "hard", seed=6)
    tracker = Tracker(TrackerConfig(marker=disc), cfg.intrinsics())
    errors = []
    for shot in render_block(cfg, FRAMES, seed=6):
        d = tracker.track(shot.image)
        assert isinstance(d, Detection), d.reason
        errors.append(_centre_error(d, shot))
    assert np.mean(errors) <= 0.1 and max(errors) < 0.5


def test_hard_block_small_aruco_recognised_by_its_pattern():
    """A 17 px 4x4 marker in the loop's search window: OpenCV's bit reader reads about a
    fifth of these frames; the pattern match reads most of the quads it found but could not
    read (about 90 % found; OpenCV finds no quad in the rest)."""
    aruco = MarkerConfig(kind="aruco", dictionary="4x4_50", size_m=0.1)
    cfg = replace(scene(352, 288, aruco, "hard", seed=7), field_of_view_m=2.05)
    tracker = Tracker(TrackerConfig(marker=aruco), cfg.intrinsics())
    found = 0
    for shot in render_block(cfg, FRAMES, seed=7):
        d = tracker.track(shot.image, (shot.centre_px[0] + 2, shot.centre_px[1] - 1), 24)
        if isinstance(d, Detection):
            found += 1
            assert _centre_error(d, shot) < 1.0  # the marker, not something else
    assert found >= 0.8 * FRAMES


def test_hard_block_bench_marker_found_at_least_as_often_as_by_apriltag3():
    """The simulated bench's default marker (a 10 cm apriltag_36h11, 17 px at 352 px over
    2.05 m, 2.1 px a cell) at random poses in its 1.5 m arena, in its search window, with the
    loop's predicted smear. At this size the hard preset is at the limit of any reader: on
    100 such frames gpibot found 89, AprilTag 3 (d1, whole frame) 86."""
    tag = MarkerConfig(kind="aruco", dictionary="apriltag_36h11", size_m=0.1)
    cfg = replace(scene(352, 288, tag, "hard", seed=7), field_of_view_m=2.05)
    tracker = Tracker(TrackerConfig(marker=tag, exposure_s=cfg.exposure_s), cfg.intrinsics())
    reference = AprilTag3(tag.dictionary)
    px_per_m = cfg.intrinsics().fx / (cfg.camera_height_m - tag.height_m)
    motion = Motion(smear_px=0.17 * cfg.exposure_s * px_per_m)
    ours = theirs = 0
    for shot in render_block(cfg, FRAMES, seed=7, margin_m=0.27):
        d = tracker.track(shot.image, (shot.centre_px[0] + 2, shot.centre_px[1] - 1), 34, motion)
        if isinstance(d, Detection):
            assert _centre_error(d, shot) < 0.5  # the marker, not something else
            ours += 1
        grey = cv2.cvtColor(shot.image, cv2.COLOR_BGR2GRAY)
        theirs += any(t.tag_id == 0 for t in reference.detect(grey))
    assert ours >= theirs and ours >= 0.8 * FRAMES


def test_hard_block_bench_marker_on_the_dim_side_recognised_by_its_pattern():
    """The bench's marker at rest where the hard preset's floor is darkest (the image's
    right-hand side, 0.75 of the mean light) while the light dips, as robot 2 of a 4-robot
    group stood during a roll call: AprilTag 3 reads it in about half these frames (it
    decodes 2 px cells at this contrast only now and then), the tracker's pattern match on
    the quads proposed for it, and the alignment of its pattern from their rough corners, in
    nearly all; never as another id."""
    tag = MarkerConfig(kind="aruco", dictionary="apriltag_36h11", size_m=0.1)
    cfg = replace(scene(352, 288, tag, "hard", seed=0), field_of_view_m=2.05,
                  camera_xy_m=(0.75, 0.75), marker_supersample=2)
    camera = SyntheticCamera(cfg)
    tracker = Tracker(TrackerConfig(marker=tag), cfg.intrinsics())
    reference = AprilTag3(tag.dictionary)
    ours = theirs = 0
    for k in range(FRAMES):
        shot = camera.render((1.28, 0.369, 1.57), 3.0 + k / 15, frame_index=k, marker_id=1)
        d = tracker.track(shot.image, (shot.marker_px[0] + 2, shot.marker_px[1] - 1), 24,
                          marker_id=1)
        if isinstance(d, Detection):
            # The marker, aligned by its whole pattern: as close as a decoded one.
            assert math.dist(d.centre_px, shot.marker_px) < 0.2
            ours += 1
        assert not isinstance(tracker.track(shot.image, marker_id=0), Detection)
        grey = cv2.cvtColor(shot.image, cv2.COLOR_BGR2GRAY)
        theirs += any(t.tag_id == 1 for t in reference.detect(grey))
    assert theirs <= 0.75 * FRAMES
    assert ours >= 0.9 * FRAMES
