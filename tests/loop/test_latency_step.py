"""The start sequence's robot step (`gpibot.loop.latency_step`), run by the session on the
simulated bench in simulated time, where the figures do not depend on the machine."""

from __future__ import annotations

from pathlib import Path

import pytest

from gpibot.log import read_session
from gpibot.log import schemas as topics
from gpibot.loop.config import load_run_config
from gpibot.loop.latency_step import _at_rest
from gpibot.loop.session import open_bench, run_session
from gpibot.vision.pipeline import Measurement


@pytest.mark.parametrize(("fps", "delay_s", "within_s"), [(30, 0.12, 0.010), (15, 0.16, 0.015)])
def test_the_step_measures_a_hidden_delay_in_about_a_second(
        tmp_path: Path, fps: int, delay_s: float, within_s: float) -> None:
    log = tmp_path / "s.mcap"
    cfg = load_run_config(None, ("sim.calibration=exact", f"camera.fps={fps}", "duration_s=0.2",
                                 "settle_s=0.1", f"sim.frame_delay_s={delay_s}",
                                 "camera.latency_s=auto", f"log.path='{log}'"))
    result = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(), simulated_time=True))
    cam = result.summary.camera
    assert cam.latency_source == "robot step" and cam.latency_s is not None
    # The nominal servo map's lag is the left wheel's; the simulated right wheel lags 10 ms
    # more, which the step can only take for the camera's: half of it shows.
    assert abs(cam.latency_s - delay_s) < within_s
    events = {e["kind"]: e for e in read_session(log).topic(topics.EVENT)}
    assert len(events["camera latency"]["data"]["samples_s"]) == 3
    robot_time = events["camera latency"]["t"] - events["clutch"]["t"]
    # Rest, forward, back, and the stop seen: it ends when the frames show the robot at rest,
    # not at a fixed time (in simulated seconds, so the figure does not move with load).
    assert robot_time < (1.2 if fps == 30 else 1.7)


@pytest.mark.parametrize(("left", "right"), [(755, 745), (740, 760)])
def test_the_step_measures_the_delay_of_an_untrimmed_robot_on_the_nominal_tables(
        left: int, right: int) -> None:
    # Stop pulses at the servo spread's edges, off in opposite directions: at the nominal
    # stop the robot creeps along the step's line (back, or forward) before it and after.
    cfg = load_run_config(None, ("duration_s=0.2", "settle_s=0.1", "camera.latency_s=auto",
                                 "safety.max_still_motion_m=0.05", "log.path=''",
                                 f"sim.robot.left.stop_pulse={left}",
                                 f"sim.robot.right.stop_pulse={right}"))
    result = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(), simulated_time=True))
    cam = result.summary.camera
    assert cam.latency_source == "robot step" and cam.latency_s is not None
    assert abs(cam.latency_s - cfg.sim.frame_delay_s) < 0.010


def _frames(*xs_mm: float) -> list[Measurement]:
    return [Measurement(0.1 * i, i, (x / 1e3, 0.0), None, None, 0) for i, x in enumerate(xs_mm)]


def test_the_robot_is_at_rest_once_seen_moving_and_then_still_for_three_frames() -> None:
    assert _at_rest(_frames(0, 3, 6, 8, 8.1, 8.2))
    assert not _at_rest(_frames(0, 3, 6, 8, 8.1))  # two still frames only
    assert not _at_rest(_frames(8, 8.1, 8.2, 8.1, 8.2))  # never seen moving
    assert not _at_rest(_frames(0, 3, 6, 8, 8.1, 9.0))
