"""The fiducial detector against published reference corners (no synthetic data here)."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest

from gpibot.vision.marker import MarkerConfig
from gpibot.vision.tracker import FiducialSettings, Tracker, TrackerConfig

# OpenCV's test_aruco_tutorial uses default DetectorParameters: no corner refinement, 4 px per
# cell, and a minimum perimeter of 0.03 of the image's longer side (640 px).
OPENCV_DEFAULTS = FiducialSettings(corner_refinement="none", pixels_per_cell=4,
                                   error_correction_rate=0.6, min_perimeter_px=0.03 * 640)


@pytest.mark.parametrize("image", ["singlemarkersoriginal.jpg", "choriginal.jpg",
                                   "gboriginal.jpg"])
def test_aruco_matches_opencv_gold_corners(data_dir, image):
    gold = json.loads((data_dir / "aruco_opencv" / "gold_corners.json").read_text())[image]
    dictionary = ("6x6_250" if gold["dictionary"] == "DICT_6X6_250"
                  else str(data_dir / "aruco_opencv" / "tutorial_dict.yml"))
    tracker = Tracker(TrackerConfig(
        marker=MarkerConfig(kind="aruco", dictionary=dictionary, marker_id=-1),
        fiducial=OPENCV_DEFAULTS))
    corners, ids = tracker.detect_all(cv2.imread(str(data_dir / "aruco_opencv" / image)))
    expected = gold["corners_by_id"]
    assert sorted(ids) == sorted(int(i) for i in expected)
    for c, i in zip(corners, ids, strict=True):
        assert np.abs(c - np.array(expected[str(i)])).max() <= gold["tolerance_px"]


def _apriltag_reference(path):
    tags = []
    for line in path.read_text().splitlines():
        nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line)]
        tags.append((int(nums[0]), np.array(nums[1:]).reshape(4, 2)))
    return tags


@pytest.mark.parametrize(("settings", "floor"), [
    # AprilTag 3 itself, as upstream ran it: quad_decimate 1, no edge refinement.
    (FiducialSettings(corner_refinement="none"), 46),
    # OpenCV's AprilTag quad fitter with the same settings; its bit reader gives up on the
    # smallest tags.
    (FiducialSettings(decoder="opencv", corner_refinement="apriltag", quad_decimate=1.0,
                      pixels_per_cell=8, error_correction_rate=1.0), 38),
], ids=["apriltag3", "opencv"])
def test_apriltag_36h11_matches_upstream_corners(data_dir, settings, floor):
    """Every tag we report must be one of upstream's, within 0.2 px, and we must find at
    least `floor` of the 47."""
    tracker = Tracker(TrackerConfig(
        marker=MarkerConfig(kind="aruco", dictionary="apriltag_36h11", marker_id=-1),
        fiducial=settings))
    found = expected = 0
    for jpg in sorted((data_dir / "apriltag_swarmathon").glob("*.jpg")):
        reference = _apriltag_reference(jpg.with_suffix(".txt"))
        expected += len(reference)
        corners, ids = tracker.detect_all(cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE))
        for c, marker_id in zip(corners, ids, strict=True):
            # Back to the AprilTag library's conventions: pixel centres at +0.5, and corners
            # listed from OpenCV's top-right, anticlockwise as seen in the image.
            theirs = (c + 0.5)[[1, 0, 3, 2]]
            errors = [np.abs(theirs - ref).max() for i, ref in reference if i == marker_id]
            assert errors, f"{jpg.name}: id {marker_id} is not in the reference"
            assert min(errors) <= 0.2, f"{jpg.name}: id {marker_id} off by {min(errors):.3f} px"
            found += 1
    assert expected == 47
    assert found >= floor


def test_default_settings_find_46_of_the_47_swarmathon_tags_none_false(data_dir):
    """The tracker's defaults (AprilTag 3, template refinement) scored as the benchmark
    scores them: an id of upstream's within 3 px, else false. Regression: one partly
    shadowed tag's template fit slid 3.1 px off before a fit was limited to 0.35 of a cell."""
    tracker = Tracker(TrackerConfig(
        marker=MarkerConfig(kind="aruco", dictionary="apriltag_36h11", marker_id=-1)))
    found = false = 0
    for jpg in sorted((data_dir / "apriltag_swarmathon").glob("*.jpg")):
        reference = _apriltag_reference(jpg.with_suffix(".txt"))
        corners, ids = tracker.detect_all(cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE))
        for c, marker_id in zip(corners, ids, strict=True):
            theirs = (c + 0.5)[[1, 0, 3, 2]]
            ok = any(i == marker_id and np.abs(theirs - ref).max() <= 3.0
                     for i, ref in reference)
            found += ok
            false += not ok
    assert found >= 46 and false == 0
