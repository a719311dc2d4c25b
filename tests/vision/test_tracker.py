"""The tracker on synthetic frames: bad frames, missing and ambiguous markers, the search
window, and clutter that must not be taken for the robot."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from gpibot.config import ConfigError
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.camera import Frame
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.pipeline import VisionMeasurer, load_tracker
from gpibot.vision.render import RenderConfig, SyntheticCamera
from gpibot.vision.tracker import Detection, FrameError, Missing, Tracker, TrackerConfig

ARUCO = MarkerConfig(kind="aruco", dictionary="4x4_50", marker_id=0, size_m=0.08)
DISC = MarkerConfig(kind="disc", size_m=0.06)
APRILTAG = MarkerConfig(kind="aruco", dictionary="apriltag_36h11", marker_id=3, size_m=0.08)
REPO = Path(__file__).resolve().parents[2]
POSE = (0.12, -0.08, 0.7)
AWAY = (50.0, 50.0, 0.0)


@pytest.fixture(scope="module", params=["aruco", "disc"])
def kind(request):
    return request.param


@pytest.fixture(scope="module")
def scene(kind, aruco_scene, disc_scene):
    return aruco_scene if kind == "aruco" else disc_scene


@pytest.fixture(scope="module")
def tracker(scene):
    return Tracker(TrackerConfig(marker=scene.config.marker), scene.intrinsics)


def test_finds_the_marker_where_it_was_drawn(scene, tracker):
    shot = scene.render(POSE)
    found = tracker.track(shot.image)
    assert isinstance(found, Detection) and found.searched == "frame"
    assert np.hypot(*np.subtract(found.centre_px, shot.marker_px)) < 0.3


def test_empty_frames_are_missing_measurements(tracker):
    assert tracker.track(None) == Missing("empty frame")
    assert tracker.track(np.zeros((0, 0, 3), np.uint8)) == Missing("empty frame")


def test_unusable_frames_raise(tracker):
    with pytest.raises(FrameError, match="8-bit"):
        tracker.track(np.zeros((288, 352, 3), np.float32))
    with pytest.raises(FrameError, match="shape"):
        tracker.track(np.zeros((288, 352, 4), np.uint8))


def test_greyscale_is_an_error_only_for_the_colour_disc(scene, tracker, kind):
    grey = cv2.cvtColor(scene.render(POSE).image, cv2.COLOR_BGR2GRAY)
    if kind == "disc":
        with pytest.raises(FrameError, match="needs colour frames, got a greyscale 352x288"):
            tracker.track(grey)
    else:
        assert isinstance(tracker.track(grey), Detection)
        assert isinstance(tracker.track(grey[:, :, None]), Detection)


def test_wrong_size_frames_raise_in_the_pipeline(scene):
    measurer = VisionMeasurer(FloorCalibration(scene.intrinsics, scene.pose),
                              TrackerConfig(marker=scene.config.marker))
    small = cv2.resize(scene.render(POSE).image, (320, 240))
    with pytest.raises(FrameError, match="is 320x240, but the calibration is for 352x288"):
        measurer.measure(Frame(small, 0.0, 0))


def test_no_marker_is_missing(scene, tracker, kind):
    found = tracker.track(scene.render(AWAY).image)
    assert isinstance(found, Missing)
    assert found.reason.startswith("no disc" if kind == "disc" else "no marker id 0")


def test_two_markers_are_ambiguous_not_averaged(scene, tracker):
    shot = scene.render(POSE, others=[(-0.3, 0.2, 2.0)])
    found = tracker.track(shot.image)
    assert isinstance(found, Missing) and found.ambiguous
    assert found.reason.startswith("ambiguous: 2")


def test_search_window_and_fall_back(scene, tracker):
    shot = scene.render(POSE)
    near = (shot.marker_px[0] + 6.0, shot.marker_px[1] - 4.0)
    in_roi = tracker.track(shot.image, near)
    whole = tracker.track(shot.image)
    assert isinstance(in_roi, Detection) and in_roi.searched == "roi"
    assert np.allclose(in_roi.centre_px, whole.centre_px, atol=1e-6)
    far = tracker.track(shot.image, (20.0, 20.0))
    assert isinstance(far, Detection) and far.searched == "frame"
    # A second marker outside the window does not make the predicted one ambiguous.
    two = scene.render(POSE, others=[(-0.5, 0.35, 0.0)]).image
    assert isinstance(tracker.track(two, near), Detection)
    assert isinstance(tracker.track(two), Missing)


def test_wrong_id_is_missing_and_names_what_was_seen(aruco_scene):
    other = Tracker(TrackerConfig(marker=APRILTAG))
    assert other.track(aruco_scene.render(POSE).image).reason.startswith("no marker id 3")
    wants_7 = Tracker(TrackerConfig(marker=MarkerConfig(marker_id=7)))
    found = wants_7.track(aruco_scene.render(POSE).image)
    assert isinstance(found, Missing) and found.reason == "no marker id 7 in the frame (saw ids 0)"


@pytest.mark.parametrize("seed", range(3))
def test_clutter_is_never_the_robot(seed):
    """Busy floors, no robot: nothing may be reported. (Coarse floor sampling keeps this
    quick; it does not change what is on the floor.)"""
    for marker in (ARUCO, DISC):
        cam = SyntheticCamera(RenderConfig(marker=marker, clutter=40, seed=seed, supersample=2))
        assert isinstance(Tracker(TrackerConfig(marker=marker)).track(
            cam.render(AWAY, frame_index=seed).image), Missing)



@pytest.mark.parametrize("name,kind", [("tracker_aruco.yaml", "aruco"),
                                       ("tracker_disc.yaml", "disc")])
def test_example_configs_load(name, kind):
    config = load_tracker(REPO / "configs" / name)
    assert config.marker.kind == kind


def test_bad_tracker_configs_name_the_file_and_key(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("tracker:\n  marker:\n    dictionary: 3x3_9\n")
    with pytest.raises(ConfigError, match=r"t.yaml: tracker: unknown fiducial dictionary"):
        load_tracker(path)
    path.write_text("tracker:\n  roi_half_px: -3\n")
    with pytest.raises(ConfigError, match=r"tracker: roi_half_px: expected a number >= 0"):
        load_tracker(path)


@pytest.mark.parametrize("hue", [3, 110, 176])
def test_disc_hues_across_the_wrap_of_the_hue_circle(hue):
    marker = MarkerConfig(kind="disc", size_m=0.06, disc_hsv=(hue, 210, 200))
    cam = SyntheticCamera(RenderConfig(marker=marker, clutter=0, supersample=2))
    shot = cam.render(POSE)
    found = Tracker(TrackerConfig(marker=marker)).track(shot.image)
    assert isinstance(found, Detection)
    assert np.hypot(*np.subtract(found.centre_px, shot.marker_px)) < 0.3
