"""A group's start sequence on the simulated bench in simulated time: each robot's link
step stores the trims its own servo fragment's tables assume; one robot's link dropping
after its handshake stops the start before go, whatever `group.on_fault` says, with one
line naming the robot, its port, the step and what failed, and the fix."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from gpibot.errors import GpibotError
from gpibot.link.fakebot import FakeBot, Faults
from gpibot.loop.config import load_run_config, with_robots
from gpibot.loop.session import open_bench, references, run_session
from gpibot.loop.simulated_bench import SimTimeBench

SHORT = ("sim.calibration=exact", "camera.fps=15", "duration_s=0.3", "settle_s=0",
         "safety.clutch_s=0.2", "camera.latency_s=0.04", "trajectory.kind=circle",
         "group.kind=phase", "log.path=''")


@pytest.mark.parametrize("on_fault", ["hold", "stop-all"])
def test_a_link_lost_during_the_roll_call_stops_the_start_naming_the_robot(on_fault) -> None:
    cfg = with_robots(load_run_config(None, (*SHORT, f"group.on_fault={on_fault}")), 3)
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    # Robot 2's eb500 drops 2 s after its port opened, and stays down: after its
    # handshake and the clutch, while the roll call turns robot 1.
    bench.robots[1].bot.faults = Faults(disconnect_every_s=2.0, disconnect_for_s=60.0)
    url = bench.urls[1]
    said: list[str] = []
    result = run_session(cfg, bench=bench, say=said.append)
    assert result.safety_stop
    assert not any(m.startswith("go:") for m in said)
    assert any(m.startswith("robot 3 (marker 2, ") and "held still" in m for m in said)
    reason = result.reason
    assert "\n" not in reason
    assert reason.startswith(f"robot 2 (marker 1, {url}): lost link: ")
    assert "during the start (roll call), before go: no robot goes" in reason
    assert f"gpibot link check {url}" in reason
    assert reason.endswith("or take robot 2 out of the robots: list to run without it")
    s = result.summary.to_json()
    assert s["group"]["faults"] == [] and all(r["fault"] is None for r in s["robots"])
    assert all(r["frames"] == 0 for r in s["robots"])


def _stored(bot: FakeBot) -> tuple[int, int]:
    """The trims the Stamp's EEPROM holds (its two stop bytes less 100)."""
    at = bot.stamp.constant("Trims")
    return bot.stamp.eeprom[at] - 100, bot.stamp.eeprom[at + 1] - 100


def test_each_robot_holds_the_trims_of_its_own_servo_fragment(tmp_path: Path) -> None:
    (tmp_path / "robot2.yaml").write_text("link:\n  trims: [3, -1]\n")
    lab = tmp_path / "lab.yaml"
    lab.write_text(yaml.safe_dump({"link": {"trims": [1, 2]}, "robots": [
        {"marker_id": 0, "port": "fakebot://"},
        {"marker_id": 1, "port": "fakebot://", "servo": str(tmp_path / "robot2.yaml")}]}))
    cfg = load_run_config(lab, SHORT)
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    result = run_session(cfg, bench=bench)
    assert result.reason == "finished: 0.3 s"
    # Robot 1 has no fragment: the config's trims; robot 2 its fragment's.
    assert [_stored(r.bot) for r in bench.robots] == [(1, 2), (3, -1)]


def test_a_robot_that_does_not_answer_its_handshake_is_named() -> None:
    cfg = with_robots(load_run_config(None, (*SHORT, "link.handshake_timeout_s=1")), 3)
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    robot = bench.robots[1]
    robot.bot = FakeBot(firmware=robot.bot.firmware, faults=Faults(drop=1.0), plant=robot,
                        start=robot.t0)  # every byte lost: it never answers
    with pytest.raises(GpibotError) as err:
        run_session(cfg, bench=bench)
    assert str(err.value) == (f"robot 2 (marker 1, {bench.urls[1]}): simulated robot: no "
                              "handshake reply within 1 s")
