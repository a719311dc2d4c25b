"""Homing between the calibration's steps, on the simulated bench in simulated time: an
untrimmed robot inside the servo spread comes home whichever way its stops are off."""

from __future__ import annotations

import math

import pytest

from gpibot.calibrate.programme import Step
from gpibot.calibrate.servos import Recording, Rig, record
from gpibot.loop.config import load_run_config
from gpibot.loop.safety import SafetyStopError
from gpibot.loop.simulated_bench import SimTimeBench

HOME = (0.75, 0.75)
OUT = [Step(850, 650, 1.6, "straight 100 out")]
"""A run out that leaves the robot well beyond the homing distance (about 25 cm)."""


def _drive(left_stop: float, right_stop: float, steps: list[Step]) -> Recording:
    cfg = load_run_config(None, ("sim.calibration=exact", "camera.fps=15",
                                 f"sim.robot.left.stop_pulse={left_stop}",
                                 f"sim.robot.right.stop_pulse={right_stop}"))
    sim = SimTimeBench(cfg, cfg.trajectory.build(), start=(*HOME, 0.0))
    return record(cfg, Rig(sim), steps=steps)


@pytest.mark.parametrize("stops", [(756, 743.5), (743.5, 756), (760, 740), (740, 760),
                                   (760, 760), (740, 740)])
def test_an_untrimmed_robot_in_the_spread_comes_home(stops):
    """Stops off in opposite directions (the wheels creep together: forward or back) and in
    the same direction (the robot creeps round), at the spread's edges and inside it."""
    rec = _drive(*stops, OUT)
    assert rec.events[-1] == "programme complete", rec.events
    homing = [e for e in rec.events if e.startswith("homing from")]
    assert homing and int(homing[0].split()[2]) > 200, rec.events
    found, last = rec.poses[0][1:3], rec.poses[-1][1:3]
    assert math.dist(found, last) < 0.05


def test_a_robot_beyond_what_homing_may_learn_is_a_safety_stop_saying_what_to_check():
    """Stops 25 units off, each way: the robot creeps backward faster than the homing's
    clamped offsets can make up near home, so it stalls short and the session stops."""
    with pytest.raises(SafetyStopError) as err:
        _drive(775, 725, OUT)
    message = str(err.value)
    assert "homing did not bring the robot back within 8 s" in message
    assert "+15 units forward" in message
    assert "each servo stops within 10 units of 750" in message
