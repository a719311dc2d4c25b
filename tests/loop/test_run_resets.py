"""A Stamp that resets while `gpibot run` drives (the simulated bench's brownout) is seen at
once: a warning with the time and the likely cause, an event in the log, and the count in
the run's summary (`link.robot_resets` of --json). Simulated time."""

from __future__ import annotations

from pathlib import Path

from gpibot.log import read_session
from gpibot.log import schemas as topics
from gpibot.loop.config import load_run_config
from gpibot.loop.session import open_bench, run_session

SHORT = ("sim.calibration=exact", "camera.fps=15", "duration_s=3", "settle_s=0.5",
         "safety.clutch_s=0.4")


def _run(log: Path, *settings: str) -> tuple[dict, list[dict], list[str]]:
    cfg = load_run_config(None, (*SHORT, f"log.path='{log}'", *settings))
    said: list[str] = []
    result = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(),
                                               simulated_time=True), say=said.append)
    events = read_session(log, topics={topics.EVENT}).topic(topics.EVENT)
    return result.summary.to_json(), events, said


def test_a_reset_while_driving_warns_at_once_and_is_counted(tmp_path: Path) -> None:
    summary, events, said = _run(tmp_path / "reset.mcap", "sim.faults.brownout_at_s=1.0")
    assert summary["link"]["robot_resets"] == 1
    (reset,) = [e for e in events if e["kind"] == "robot_reset"]
    go = next(e["t"] for e in events if e["kind"] == "go")
    # The fault counts from the robot's first drive (the start sequence's clutch and latency
    # step drive it before go), so the reset falls before go + 1 s, and within the run.
    assert go - 1.0 < reset["t"] < go + 1.0 and reset["data"]["robot_resets"] == 1
    warning = [s for s in said if "the robot reset at t" in s]
    assert len(warning) == 1 and "check the batteries" in warning[0]


def test_without_a_reset_nothing_warns(tmp_path: Path) -> None:
    summary, events, said = _run(tmp_path / "quiet.mcap")
    assert summary["link"]["robot_resets"] == 0
    assert not [e for e in events if e["kind"] == "robot_reset"]
    assert not [s for s in said if "reset" in s]
