"""`gpibot doctor` passes on the simulated bench, and each fault of the fake robot, each
changed firmware constant and each missing or mismatched calibration file fails exactly its
own step, with its fix. Simulated time, except the port steps (a pseudo-terminal)."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner
from testkit import openpty

from gpibot.bringup.doctor import (
    Step,
    floor_step,
    port_step,
    run_doctor,
    run_group_doctor,
    servos_step,
)
from gpibot.cli import cli
from gpibot.link.fakebot import FakeBot, Faults
from gpibot.loop.config import load_run_config, with_robots
from gpibot.loop.session import open_bench, references
from gpibot.loop.simulated_bench import SimTimeBench
from gpibot.vision.calibration import FloorCalibration, save_floor
from gpibot.vision.render import RenderConfig, SyntheticCamera

FAST = ("sim.calibration=exact",)
NAMES = ["port", "status_pin", "firmware", "receive", "watchdog", "resets", "camera", "floor",
         "servos"]


def doctor(*overrides: str) -> dict[str, Step]:
    steps = run_doctor(load_run_config(None, FAST + overrides), frames=60)
    assert [s.name for s in steps] == NAMES
    return {s.name: s for s in steps}


def failed(steps: dict[str, Step]) -> list[str]:
    return [name for name, s in steps.items() if s.ok is False]


def test_the_simulated_bench_passes_and_the_json_says_so() -> None:
    run = CliRunner().invoke(cli, ["doctor", "--json", "--frames", "60", "--set",
                                   "sim.calibration=exact"])
    assert run.exit_code == 0, run.output
    out = json.loads(run.output)
    assert out["ok"] is True and [s["name"] for s in out["steps"]] == NAMES
    assert all(s["ok"] is True and {"name", "ok", "detail", "fix"} <= s.keys()
               for s in out["steps"])
    (watchdog,) = [s for s in out["steps"] if s["name"] == "watchdog"]
    assert 0.25 < watchdog["stop_after_s"] < 0.47
    receive = next(s for s in out["steps"] if s["name"] == "receive")
    assert "keeps up at 9600 baud" in receive["detail"]


@pytest.mark.parametrize(("override", "step", "words"), [
    ("sim.faults.corrupt=0.02", "receive", "does NOT keep up"),
    ("sim.faults.drop=0.02", "receive", "does NOT keep up"),
    ("sim.low_light_fps=10", "camera", "frames/s, configured 30"),
    ("sim.faults.delay_s=0.2", "receive", "the link is slow"),
    ("sim.faults.connect_after_s=5", "status_pin", "sent nothing"),
    ("sim.faults.brownout_at_s=0.3", "resets", "reset 1 time"),
    ("sim.firmware.overrides=[WatchdogLoops=24]", "watchdog", "expects ~0.32 s"),
    ("sim.firmware.overrides=[Version=9]", "firmware", "version 9"),
    ("sim.firmware.overrides=[SerinMs=12]", "firmware", "SerinMs = 12 ms lets a servo go 26 ms"),
    ("sim.faults.disconnect_every_s=0.5", "receive", "the link dropped"),
])
def test_each_fault_fails_its_own_step_with_a_fix(override: str, step: str, words: str) -> None:
    steps = doctor(override)
    assert failed(steps) == [step]
    assert words in steps[step].detail and steps[step].fix


def test_a_jittery_link_does_not_fail_the_watchdog() -> None:
    """Frames still on their way when the host falls silent reach the robot after it; the
    watchdog's time counts from the last one the robot acknowledged."""
    steps = doctor("sim.faults.jitter_s=0.03")
    assert not failed(steps)
    assert steps["watchdog"].extra["stop_after_s"] < 0.45


def test_firmware_flashed_for_the_other_wiring_fails_the_firmware_step() -> None:
    """The fake robot runs the firmware built for a cable; the config is Bluetooth."""
    steps = doctor("sim.firmware.overrides=[Eb500=0, RxPin=16, TxPin=16]",
                   "link.wiring=bluetooth")
    assert failed(steps) == ["firmware"]
    assert "the robot was flashed for a cable (Eb500 = 0), this config is Bluetooth" in \
        steps["firmware"].detail
    assert "run gpibot firmware flash" in steps["firmware"].fix
    assert [n for n, s in steps.items() if s.ok is None] == ["receive", "watchdog", "camera"]
    assert "the firmware step failed" in steps["receive"].detail
    watchdog = doctor("link.watchdog_loops=10")  # the fake robot's firmware has 12
    assert failed(watchdog) == ["firmware"]
    assert "WatchdogLoops = 12, this config expects 10" in watchdog["firmware"].detail
    matching = doctor("link.wiring=bluetooth", "link.watchdog_loops=12")
    assert "flashed for Bluetooth (Eb500 1, RxPin 0, TxPin 1, WatchdogLoops 12" in \
        matching["firmware"].detail and not failed(matching)


def test_steps_that_need_the_robot_are_not_run_without_it() -> None:
    steps = doctor("sim.faults.connect_after_s=5")
    assert [n for n, s in steps.items() if s.ok is None] == ["firmware", "receive", "watchdog",
                                                            "camera"]


def test_a_missing_or_stale_servo_calibration_fails_the_servo_step(tmp_path: Path) -> None:
    missing = CliRunner().invoke(cli, ["doctor", "--json", "--frames", "60", "--set",
                                       "sim.calibration=exact", "--servos",
                                       str(tmp_path / "servos.yaml")])
    assert missing.exit_code == 1
    out = {s["name"]: s for s in json.loads(missing.output)["steps"]}
    assert [n for n, s in out.items() if s["ok"] is False] == ["servos"]
    assert "calibrate servos" in out["servos"]["fix"]
    assert servos_step((2, -1), (0, 0), "servos.yaml").ok is False
    assert "trimmed or reflashed" in servos_step((2, -1), (0, 0), "servos.yaml").detail
    assert servos_step((2, -1), (2, -1), "servos.yaml").ok is True
    assert servos_step((), (0, 0), "the config").ok is False
    steps = doctor("link.trims=[3, 3]")  # the simulated robot holds 0/0
    assert failed(steps) == ["servos"]


@pytest.fixture(scope="module")
def floor_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, tuple[int, int]]:
    camera = SyntheticCamera(RenderConfig(supersample=1, clutter=0))
    path = tmp_path_factory.mktemp("floor") / "floor.yaml"
    save_floor(path, FloorCalibration(camera.intrinsics, camera.pose))
    return path, (camera.intrinsics.width, camera.intrinsics.height)


def test_the_floor_step(floor_file: tuple[Path, tuple[int, int]], tmp_path: Path) -> None:
    path, size = floor_file
    assert floor_step(str(path), size).ok is True
    wrong = floor_step(str(path), (size[0] * 2, size[1] * 2))
    assert wrong.ok is False and "was made at" in wrong.detail and "calibrate floor" in wrong.fix
    gone = floor_step(str(tmp_path / "none.yaml"), size)
    assert gone.ok is False and "calibrate floor" in gone.fix
    assert floor_step("", size).ok is False


def test_the_port_step_on_a_pseudo_terminal(tmp_path: Path) -> None:
    import serial

    controller, device = openpty()
    try:
        path = os.ttyname(device)
        assert port_step(path, listed=lambda: [path]).ok is True
        held = serial.Serial(path, exclusive=True)
        try:
            step = port_step(path, listed=lambda: [path])
            assert step.ok is False and "close the program" in step.fix
        finally:
            held.close()
        absent = port_step(str(tmp_path / "ttyNONE"), listed=lambda: [path])
        assert absent.ok is False and path in absent.detail
    finally:
        os.close(controller)
        os.close(device)


def test_a_step_as_json() -> None:
    step = Step("watchdog", True, "fine", extra={"stop_after_s": 0.3})
    assert step.as_dict() == {"name": "watchdog", "ok": True, "detail": "fine", "fix": "",
                              "stop_after_s": 0.3}
    assert dataclasses.replace(step, ok=None).as_dict()["ok"] is None


GROUP = ("sim.calibration=exact", "group.kind=phase")


def test_a_group_on_the_simulated_bench_passes_each_step_named_with_its_robot() -> None:
    run = CliRunner().invoke(cli, ["doctor", "--json", "--frames", "50", "--robots", "3",
                                   *(a for s in GROUP for a in ("--set", s))])
    assert run.exit_code == 0, run.output
    out = json.loads(run.output)
    assert out["ok"] is True and all(s["ok"] is True for s in out["steps"])
    link_steps = ["port", "status_pin", "firmware", "receive"]
    assert [(s["robot"], s["name"]) for s in out["steps"]] == [
        *((k, name) for k in (1, 2, 3) for name in link_steps),
        (None, "camera"), (None, "floor"), (None, "roll_call"),
        *((k, name) for k in (1, 2, 3) for name in ("resets", "servos"))]
    camera = next(s for s in out["steps"] if s["name"] == "camera")
    assert "marker 2 (robot 3) found in" in camera["detail"]


def _group_doctor(prepare: Callable[[SimTimeBench], None], *settings: str
                  ) -> list[Step]:
    cfg = with_robots(load_run_config(None, GROUP + settings), 3)
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    prepare(bench)
    return run_group_doctor(cfg, frames=50, bench=bench)


def test_a_group_fails_the_step_of_the_robot_at_fault() -> None:
    def noisy_robot_2(bench: SimTimeBench) -> None:
        robot = bench.robots[1]
        robot.bot = FakeBot(firmware=robot.bot.firmware, faults=Faults(corrupt=0.02),
                            plant=robot, start=robot.t0)

    steps = _group_doctor(noisy_robot_2)
    assert [(s.robot, s.name) for s in steps if s.ok is False] == [(2, "receive")]
    (bad,) = [s for s in steps if s.ok is False]
    assert bad.label.startswith("robot 2 (marker 1, fakebot://") and bad.fix
    crossed = _group_doctor(lambda bench: None, "sim.port_drives=[1, 3, 2]")
    assert [(s.robot, s.name) for s in crossed if s.ok is False] == [(None, "roll_call")]
    (roll,) = [s for s in crossed if s.name == "roll_call"]
    assert "robots[1].port and robots[2].port are crossed" in roll.detail


def test_a_group_robot_whose_fragment_is_for_other_trims_is_told_its_own_fix(
        tmp_path: Path) -> None:
    fragment = tmp_path / "robot2.yaml"
    fragment.write_text("link:\n  trims: [2, -2]\n")
    cfg = with_robots(load_run_config(None, GROUP), 3)
    robots = list(cfg.robots)
    robots[1] = dataclasses.replace(robots[1], servo=str(fragment))
    cfg = dataclasses.replace(cfg, robots=tuple(robots))
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    url = bench.urls[1]
    steps = run_group_doctor(cfg, frames=50, bench=bench)
    (bad,) = [s for s in steps if s.ok is False]
    assert (bad.robot, bad.name) == (2, "servos")
    assert f"{fragment} is for trims +2/-2, the robot holds +0/+0" in bad.detail
    assert f"gpibot calibrate servos --port {url} --out {fragment}" in bad.fix
    assert bad.fix.endswith(f"`gpibot link trim {url} --from {fragment}`")
