"""Several robots under one camera: the synthetic camera films each with its own tag, and
`GroupMeasurer` gives each robot only the marker whose id it carries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpibot.config import ConfigError
from gpibot.testing.blocks import render_group_block, scene
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.camera import Frame, SimSource, open_source
from gpibot.vision.group import GroupMeasurer, Prediction
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.render import OUT_OF_VIEW, RenderConfig, SyntheticCamera, unicycle_path
from gpibot.vision.sim_webcam import SimWebcam
from gpibot.vision.tracker import Tracker, TrackerConfig

APRILTAG = MarkerConfig(kind="aruco", dictionary="apriltag_36h11", size_m=0.08)
ARUCO = MarkerConfig(kind="aruco", dictionary="4x4_50", size_m=0.08)
THREE = [(3, (0.1, 0.1, 0.3)), (7, (-0.3, 0.0, 1.0)), (11, (0.3, -0.2, -2.0))]
# Two robots side by side, 13 cm apart centre to centre (their plates almost touch): each
# one's search window (40 px, 17 cm, either side) holds both tags.
LEFT, RIGHT = (0.0, 0.065, 0.0), (0.0, -0.065, 0.0)


@pytest.fixture(scope="module", params=[APRILTAG, ARUCO], ids=["apriltag3", "opencv"])
def marker(request) -> MarkerConfig:
    return request.param


@pytest.fixture(scope="module")
def camera(marker) -> SyntheticCamera:
    return SyntheticCamera(RenderConfig(marker=marker, supersample=2))


def _floor(camera: SyntheticCamera) -> FloorCalibration:
    return FloorCalibration(camera.intrinsics, camera.pose)


def _group(camera: SyntheticCamera, ids: list[int]) -> GroupMeasurer:
    return GroupMeasurer(_floor(camera), TrackerConfig(marker=camera.config.marker), ids)


def _frame(camera: SyntheticCamera, robots: list[tuple[int, tuple[float, float, float]]],
           k: int = 0) -> Frame:
    (first_id, first), *others = robots
    shot = camera.render(first, frame_index=k, marker_id=first_id,
                         others=[p for _, p in others], other_ids=[i for i, _ in others])
    return Frame(shot.image, k / 30, k, shot.pose, truths=tuple(p for _, p in robots))


def _error_mm(measured: tuple[float, float] | None, truth: tuple[float, ...]) -> float:
    assert measured is not None
    return 1e3 * math.dist(measured, truth[:2])


def test_the_camera_films_each_robot_with_its_own_tag():
    source = SimSource(RenderConfig(marker=APRILTAG, supersample=2), poses=lambda t: THREE)
    frame = source.read()
    assert frame is not None
    assert frame.truths == tuple(p for _, p in THREE) and frame.truth == THREE[0][1]
    corners, ids = Tracker(TrackerConfig(marker=APRILTAG)).detect_all(frame.image)
    assert sorted(ids) == [3, 7, 11]
    shot = source.camera.render(THREE[0][1], marker_id=3, others=[p for _, p in THREE[1:]],
                                other_ids=[7, 11])
    assert len(shot.markers_px) == 3 and shot.markers_px[0] == shot.marker_px
    for marker_id, centre in zip((3, 7, 11), shot.markers_px, strict=True):
        mine = corners[ids.index(marker_id)].mean(axis=0)
        assert np.hypot(*(mine - centre)) < 0.5


def test_one_robot_is_filmed_as_before():
    config = RenderConfig(marker=APRILTAG, supersample=2)
    single = SimSource(config, poses=lambda t: (0.1, 0.1, 0.3)).read()
    tagged = SimSource(config, poses=lambda t: [(0, (0.1, 0.1, 0.3))]).read()
    assert single is not None and tagged is not None
    assert single.truths == (single.truth,)
    # The configured marker is id 0: naming it gives the same frame.
    assert np.array_equal(single.image, tagged.image)


def test_the_live_simulated_webcam_keeps_every_robots_truth():
    now = [10.0]

    def wait_until(t: float) -> None:
        now[0] = max(now[0], t)

    # The scene of the other tests here (its floor rendered once).
    url = "sim://?frame_delay_s=0.05&supersample=2&marker.dictionary=apriltag_36h11"
    source = open_source(url, fps=30.0, clock=lambda: now[0], poses=lambda t: THREE)
    assert isinstance(source, SimWebcam)
    source._wait = wait_until
    with source:
        frame = source.read()
    assert frame is not None and frame.t_exposure is not None
    assert frame.truths == tuple(p for _, p in THREE) and frame.truth == THREE[0][1]


def test_motion_blur_moves_every_robot():
    config = RenderConfig(marker=APRILTAG, supersample=2, exposure_s=0.03, exposure_samples=3)

    def moving(t: float) -> list[tuple[int, tuple[float, float, float]]]:
        return [(1, (0.1 + t, 0.0, 0.0)), (2, (-0.2, 0.3 * t, 0.0))]

    blurred = SimSource(config, poses=moving).read()
    still = SimSource(config, poses=lambda t: moving(0.0)).read()
    assert blurred is not None and still is not None
    camera = SyntheticCamera(config)
    second = camera.render((-0.2, 0.0, 0.0), marker_id=2).marker_px
    u, v = round(second[0]), round(second[1])
    patch = (slice(v - 12, v + 13), slice(u - 12, u + 13))
    assert np.abs(blurred.image[patch].astype(int) - still.image[patch]).max() > 40


def test_every_robot_is_measured_and_a_missing_one_says_why(camera):
    group = _group(camera, [3, 7, 11, 5])
    frame = _frame(camera, THREE)
    first = group.measure_all(frame, [None] * 4)
    assert [m.marker_id for m in first] == [3, 7, 11, None]
    assert all(m.searched == "frame" for m in first)
    for m, (_, truth) in zip(first, THREE, strict=False):
        assert _error_mm(m.xy_m, truth) < 2
    assert not first[3].found and first[3].reason == "no marker id 5 in the frame (saw ids 3, " \
                                                     "7, 11)"
    # Next frame: each robot found in its own window around its prediction.
    predictions = [Prediction(p[:2], 0.0, p[2]) for _, p in THREE] + [None]
    second = group.measure_all(_frame(camera, THREE, 1), predictions)
    assert [m.searched for m in second] == ["roi", "roi", "roi", "frame"]
    for m, (_, truth) in zip(second, THREE, strict=False):
        assert _error_mm(m.xy_m, truth) < 2


def test_two_tags_side_by_side_go_to_their_own_robots(camera):
    frame = _frame(camera, [(4, LEFT), (9, RIGHT)])
    group = _group(camera, [4, 9])
    # Both predicted between the two robots: each window holds both tags.
    middle = Prediction((0.0, 0.0), 0.0, 0.0)
    left, right = group.measure_all(frame, [middle, middle])
    assert (left.marker_id, left.searched, right.marker_id, right.searched) == (4, "roi", 9, "roi")
    assert _error_mm(left.xy_m, LEFT) < 2 and _error_mm(right.xy_m, RIGHT) < 2
    # Each predicted where the other is: still each its own.
    left, right = group.measure_all(frame, [Prediction(RIGHT[:2]), Prediction(LEFT[:2])])
    assert _error_mm(left.xy_m, LEFT) < 2 and _error_mm(right.xy_m, RIGHT) < 2


def test_a_neighbours_tag_in_a_lost_robots_window_is_not_taken(camera):
    group = _group(camera, [4, 9])
    # Robot 1 has left the view; robot 2 stands where robot 1 was predicted.
    frame = _frame(camera, [(4, OUT_OF_VIEW), (9, RIGHT)])
    lost, there = group.measure_all(frame, [Prediction(RIGHT[:2], 0.0, 0.0), None])
    assert not lost.found and lost.searched == "frame"
    assert lost.reason == "no marker id 4 in the frame (saw ids 9)"
    assert there.marker_id == 9 and _error_mm(there.xy_m, RIGHT) < 2


def test_a_robot_found_elsewhere_when_its_window_holds_only_a_neighbour(camera):
    group = _group(camera, [4, 9])
    far = (-0.4, -0.25, 1.0)
    frame = _frame(camera, [(4, far), (9, RIGHT)])
    found, there = group.measure_all(frame, [Prediction(RIGHT[:2]), Prediction(RIGHT[:2])])
    assert found.searched == "frame" and _error_mm(found.xy_m, far) < 2
    assert there.searched == "roi" and _error_mm(there.xy_m, RIGHT) < 2


def test_eight_robots_are_each_measured_whole_and_in_windows():
    """The benchmark's frames (tools/tracker_bench.py --robots): eight robots at random
    poses, each within 3 px of its truth."""
    config = RenderConfig(marker=APRILTAG, supersample=2)
    m_per_px = config.field_of_view_m / config.width
    ids = list(range(8))
    group = _group(SyntheticCamera(config), ids)
    for k, shot in enumerate(render_group_block(config, 2, seed=1, ids=ids)):
        frame = Frame(shot.image, k / 30, k)
        group.reset()
        whole = group.measure_all(frame, [None] * 8)
        near = [Prediction((x + 2 * m_per_px, y), 0.17, theta) for x, y, theta in shot.poses]
        windows = group.measure_all(frame, near)
        assert [m.marker_id for m in whole] == ids and [m.marker_id for m in windows] == ids
        assert [m.searched for m in windows] == ["roi"] * 8
        for m in (*whole, *windows):
            assert _error_mm(m.xy_m, shot.poses[m.marker_id]) < 3e3 * m_per_px


def test_the_whole_frame_pass_looks_on_for_a_tag_after_reading_the_others():
    """Under the hard camera (test_hard_camera's scene, its floor cached), robot 3's quad
    is proposed only by OpenCV's full detector, the second round of a whole-frame search:
    reading the other robots' tags in the first round must not end the search."""
    config = scene(352, 288, APRILTAG, "hard", seed=5)
    camera = SyntheticCamera(config)
    poses = [(0.245, -0.16, 0.326), (0.537, 0.367, 2.676), (-0.348, -0.454, 0.816),
             (-0.378, 0.372, 0.346)]
    offsets = np.linspace(-0.5, 0.5, 3) * config.exposure_s  # 3 poses: quicker than 9
    paths = [unicycle_path(p, 0.17, turn, offsets)
             for p, turn in zip(poses, (0.2, -1.98, 0.99, 1.99), strict=True)]
    shot = camera.render(poses[0], path=paths[0], marker_id=0, others=poses[1:],
                         other_ids=[1, 2, 3], other_paths=paths[1:])
    measured = _group(camera, [0, 1, 2, 3]).measure_all(Frame(shot.image, 0.0, 0), [None] * 4)
    assert [m.marker_id for m in measured] == [0, 1, 2, 3]
    for m, truth in zip(measured, poses, strict=True):
        assert _error_mm(m.xy_m, truth) < 5


def test_an_empty_frame_is_missing_for_every_robot(camera):
    group = _group(camera, [4, 9])
    empty = Frame(np.zeros((0, 0, 3), np.uint8), 0.0, 0)
    assert [m.reason for m in group.measure_all(empty, [Prediction(LEFT[:2]), None])] == \
        ["empty frame", "empty frame"]


def test_duplicate_ids_and_discs_are_refused(camera):
    with pytest.raises(ConfigError, match=r"^marker_ids: robots 1 and 3 both have marker id 4; "
                                          r"each robot needs its own$"):
        _group(camera, [4, 9, 4])
    with pytest.raises(ConfigError, match="robot 2 has marker id -1"):
        _group(camera, [4, -1])
    disc = MarkerConfig(kind="disc", size_m=0.06)
    with pytest.raises(ConfigError, match="a disc carries no id"):
        GroupMeasurer(_floor(camera), TrackerConfig(marker=disc), [1, 2])
    with pytest.raises(ValueError, match="1 predictions for 2 robots"):
        _group(camera, [4, 9]).measure_all(_frame(camera, [(4, LEFT), (9, RIGHT)]), [None])


def test_the_render_process_films_several_robots_alike():
    """The simulated bench may render in a child process (`RemoteCamera`): the robots' ids
    and their motion blur must reach it."""
    from gpibot.loop.remote_render import RemoteCamera

    config = RenderConfig(marker=APRILTAG, supersample=1, marker_supersample=2,
                          exposure_s=0.02, exposure_samples=2)

    def two(t: float) -> list[tuple[int, tuple[float, float, float]]]:
        return [(2, (0.1 + t, 0.0, 0.0)), (5, (-0.2, 0.1, 1.0))]

    local, remote = SimSource(config, poses=two), SimSource(config, poses=two)
    child = RemoteCamera(local.camera)
    remote.camera = child
    try:
        for _ in range(2):
            a, b = local.read(), remote.read()
            assert a is not None and b is not None
            assert np.array_equal(a.image, b.image) and a.truths == b.truths
    finally:
        child.close()
