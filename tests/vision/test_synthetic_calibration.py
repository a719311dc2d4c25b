"""The simulated bench with vision in the loop: rendered frames through the real tracker."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.vision.geometry import plane_to_pixels
from gpibot.vision.marker import MarkerConfig
from gpibot.vision.synthetic_calibration import (
    MARKERS,
    RenderedTracker,
    arena_scene,
    calibrate_scene_camera,
    calibrate_scene_floor,
)


@pytest.mark.parametrize("marker", ["aruco", "disc"])
def test_rendered_tracker_measures_the_true_pose(marker):
    eyes = RenderedTracker((0.0, 1.5, 0.0, 1.5), marker)
    for k in range(10):
        pose = (0.75 + 0.6 * math.cos(k), 0.75 + 0.55 * math.sin(2 * k), 0.3 * k)
        xy = eyes(k / 30, pose)
        assert xy is not None, eyes.last.reason
        assert math.dist(xy, pose[:2]) < 0.003
    out = eyes(10 / 30, (5.0, 5.0, 0.0))
    assert out is None and eyes.last.reason.startswith("no ")


def test_the_whole_arena_is_in_view_and_the_floor_calibrates():
    scene = arena_scene((0.0, 1.5, 0.0, 1.5), MARKERS["aruco"])
    floor = calibrate_scene_floor(scene)
    assert floor.residual_rms_mm < 1.0
    corners = np.array([(0.0, 0.0), (1.5, 0.0), (1.5, 1.5), (0.0, 1.5)])
    px = plane_to_pixels(corners, floor.camera, floor.pose)
    assert (px > 0).all() and (px[:, 0] < 352).all() and (px[:, 1] < 288).all()


def test_sim_boebot_with_vision():
    result = CliRunner().invoke(cli, ["sim", "boebot", "--vision", "--duration", "2",
                                      "--set", "settle_s=0.5", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["vision"] == "aruco"
    assert report["frames"] > 50 and report["frames_dropped"] <= 2
    assert report["bounded"]
    assert math.isfinite(report["tracking_error_mm"]["mean"])


def test_scene_camera_calibration_is_close_to_the_truth():
    scene = arena_scene((0.0, 1.5, 0.0, 1.5), MARKERS["aruco"])
    got, true = calibrate_scene_camera(scene), scene.intrinsics()
    assert abs(got.fx - true.fx) < 1.5
    assert abs(got.cx - true.cx) < 1.5 and abs(got.cy - true.cy) < 1.5


def test_sim_boebot_with_vision_through_the_hard_camera():
    """The hard webcam loses at most one frame in 100 and tracks as well as the clean one."""
    reports = {}
    for preset in ("default", "hard"):
        result = CliRunner().invoke(cli, ["sim", "boebot", "--vision", "apriltag",
                                          "--camera-preset", preset, "--duration", "5",
                                          "--set", "settle_s=3", "--json"])
        assert result.exit_code == 0, result.output
        reports[preset] = json.loads(result.stdout)
    hard = reports["hard"]
    assert hard["camera_preset"] == "hard" and hard["bounded"]
    assert hard["frames"] > 140 and hard["frames_dropped"] <= hard["frames"] // 100
    clean = reports["default"]["tracking_error_mm"]["mean"]
    assert abs(hard["tracking_error_mm"]["mean"] - clean) < 0.2 * clean


def test_camera_preset_needs_the_rendered_camera():
    result = CliRunner().invoke(cli, ["sim", "boebot", "--camera-preset", "hard"])
    assert result.exit_code == 2
    assert "--camera-preset is for the rendered camera: add --vision" in result.output


def test_bench_default_marker_is_an_apriltag_read_by_apriltag3() -> None:
    from gpibot.loop.config import RunConfig
    from gpibot.loop.simulated_bench import scene_url, sim_tracker
    from gpibot.vision.tracker import Tracker

    cfg = RunConfig()
    assert "marker.dictionary=apriltag_36h11" in scene_url(cfg)
    tracker = Tracker(sim_tracker(cfg, MarkerConfig(kind="aruco", dictionary="apriltag_36h11",
                                                    size_m=0.1), 352))
    assert tracker._apriltag is not None and tracker._refinement == "template"


@pytest.mark.parametrize(("refinement", "decoder"), [
    ("auto", "auto"), ("template", "auto"), ("apriltag", "auto"), ("none", "auto"),
    ("contour", "opencv"), ("subpix", "opencv"), ("edge", "opencv")])
def test_every_bench_refinement_works_with_an_apriltag(refinement: str, decoder: str) -> None:
    """An old config's `sim.corner_refinement: contour` still runs with the new marker."""
    from gpibot.vision.tracker import Tracker, TrackerConfig, fiducial_settings

    settings = fiducial_settings(refinement)
    assert settings.decoder == decoder
    Tracker(TrackerConfig(marker=MarkerConfig(kind="aruco", dictionary="apriltag_36h11"),
                          fiducial=settings))


def test_a_bad_bench_marker_dictionary_names_the_key() -> None:
    from gpibot.config import ConfigError
    from gpibot.loop.config import RunConfig, apply_overrides, check

    cfg = apply_overrides(RunConfig(), ("sim.marker_dictionary=7x7_9",))
    with pytest.raises(ConfigError, match="sim.marker_dictionary: unknown fiducial dictionary"):
        check(cfg, "--set")


def test_a_log_from_before_the_apriltag_default_keeps_its_4x4_marker() -> None:
    import yaml

    from gpibot.config import to_dict
    from gpibot.loop.config import RunConfig
    from gpibot.replay.rerun import session_config

    class OldLog:  # what replay reads of a session log
        path = "old.mcap"

        def __init__(self, config: dict) -> None:
            self.text = yaml.safe_dump(config)

        def config_text(self) -> str:
            return self.text

        def topic(self, name: str) -> list:
            return []

    old = to_dict(RunConfig())
    del old["sim"]["marker_dictionary"]
    old["sim"]["corner_refinement"] = "contour"
    cfg = session_config(OldLog(old))
    assert cfg.sim.marker_dictionary == "4x4_50" and cfg.sim.corner_refinement == "contour"
    new = session_config(OldLog(to_dict(RunConfig())))
    assert new.sim.marker_dictionary == "apriltag_36h11"
