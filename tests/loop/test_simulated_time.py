"""`gpibot run`'s session on the simulated bench in simulated time: the same start sequence,
safety rules and records as in real time, with figures that do not depend on the machine."""

from __future__ import annotations

from pathlib import Path

import pytest

from gpibot.errors import GpibotError
from gpibot.log import read_session
from gpibot.log import schemas as topics
from gpibot.loop.config import load_run_config
from gpibot.loop.session import RunResult, open_bench, run_session

SHORT = ("sim.calibration=exact", "camera.fps=15", "duration_s=1.5", "settle_s=0.5",
         "safety.clutch_s=0.4", "log.path=''")


def _run(*settings: str) -> RunResult:
    cfg = load_run_config(None, (*SHORT, *settings))
    return run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(), simulated_time=True))


def test_the_session_runs_its_start_sequence_in_simulated_time(tmp_path: Path) -> None:
    log = tmp_path / "s.mcap"
    said: list[str] = []
    cfg = load_run_config(None, (*SHORT, f"log.path='{log}'"))
    result = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(),
                                               simulated_time=True), say=said.append)
    s = result.summary
    assert result.reason == "finished: 1.5 s" and not result.safety_stop
    assert s.scheduling == "normal (simulated time)" and s.tracking_error_source == "truth"
    # 1.5 s at 15 fps, every frame taken: nothing is dropped or skipped in simulated time,
    # and the host's work takes none of it.
    assert 22 <= s.frames <= 24 and s.dropped_frames == 0 and s.frames_tracked == s.frames
    assert s.host_ms["p99"] == 0.0
    assert s.link.frames_acked > s.frames and s.link.frames_lost == 0
    session = read_session(log)
    kinds = [e["kind"] for e in session.topic(topics.EVENT)]
    assert kinds == ["start", "camera", "scheduling", "link", "detect", "clutch",
                     "camera latency", "gains", "go", "stop"]
    # The webcam stamps its frames on arrival, sim.frame_delay_s after their exposure, and
    # the robot step measures that to within a frame interval.
    assert s.camera.latency_source == "robot step" and s.camera.latency_s is not None
    assert abs(s.camera.true_latency_s - cfg.sim.frame_delay_s) < 1e-9
    assert abs(s.camera.latency_s - cfg.sim.frame_delay_s) < 1 / 15
    assert said[0].startswith("gpibot ") and "simulated bench, simulated time" in said[0]
    go = next(e["t"] for e in session.topic(topics.EVENT) if e["kind"] == "go")
    stop = session.topic(topics.EVENT)[-1]["t"]
    assert 1.5 <= stop - go < 1.5 + 2 * cfg.link.close_timeout_s  # simulated seconds
    frames = [m["frame"] for m in session.topic(topics.FRAME)]
    assert len(frames) == s.frames and [m["frame"] for m in session.topic(topics.TRUTH)] == \
        frames


def test_a_seeded_run_in_simulated_time_repeats_exactly() -> None:
    first, again = _run(), _run()
    assert first.summary.to_json() == again.summary.to_json()
    other = _run("sim.seed=5")
    assert other.summary.tracking_error_mm != first.summary.tracking_error_mm


def test_a_latency_no_measurement_could_be_used_under_is_refused_before_go() -> None:
    # A measurement older than camera.max_age_s is not used: with a latency at or above
    # it the robot drove blind and stopped for lost tracking a second after go.
    with pytest.raises(GpibotError, match=r"camera latency 300 ms \(config\) is not below "
                                          r"camera.max_age_s 250 ms"):
        _run("camera.latency_s=0.3")
    assert _run("camera.latency_s=0.3", "camera.max_age_s=0.4").reason == "finished: 1.5 s"
