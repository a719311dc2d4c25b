"""The recording times each programme step, and the calibration benchmark takes the slip's
share of the radius ratio over those steps, not over the homing between them (the fit's
speeds come from the steps; docs/calibration.md, "Acceptance benchmark"). Simulated time."""

from __future__ import annotations

import importlib.util
from itertools import pairwise
from pathlib import Path

import pytest

from gpibot.calibrate.programme import Step
from gpibot.calibrate.servos import Rig, record
from gpibot.loop.config import load_run_config
from gpibot.loop.simulated_bench import SimTimeBench

TOOL = Path(__file__).resolve().parents[2] / "tools" / "calibration_benchmark.py"
STEPS = [Step(850, 650, 1.6, "straight 100 out"), Step(800, 800, 1.2, "spin +50")]
"""A run out far beyond the homing distance, so that homing drives back before the spin."""


def _benchmark():  # the tool is a script, not a package module
    spec = importlib.util.spec_from_file_location("calibration_benchmark", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def drive():
    tool = _benchmark()
    cfg = load_run_config(None, ("sim.calibration=exact", "camera.fps=15", "sim.seed=3",
                                 "sim.robot.slip_std=0.05"))
    bench = SimTimeBench(cfg, cfg.trajectory.build(), start=(0.75, 0.75, 0.0))
    slips = tool.SlipLog(bench.plant)
    rec = record(cfg, Rig(bench), steps=STEPS, progress=slips)
    return tool, rec, slips


def test_the_recording_times_each_step_and_the_homing_falls_between(drive):
    _, rec, _ = drive
    assert rec.events[-1] == "programme complete"
    assert [label for label, _, _ in rec.steps] == [s.label for s in STEPS]
    for (_, start, end), step in zip(rec.steps, STEPS, strict=True):
        assert step.seconds <= end - start < step.seconds + 2 / 15  # whole frames
    assert any(e.startswith("homing from") for e in rec.events)
    assert rec.steps[1][1] - rec.steps[0][2] > 1.0  # the homing drove back between them


def test_the_slip_over_the_steps_leaves_the_homing_out(drive):
    tool, rec, slips = drive
    whole = slips.mean_slip([("all", rec.steps[0][1], rec.steps[-1][2])])
    steps = slips.mean_slip(rec.steps)
    gaps = [("homing", a[2], b[1]) for a, b in pairwise(rec.steps)]
    homing = slips.mean_slip(gaps)
    # The homing's slip is its own: the three means differ, and the steps' and the homing's,
    # weighted by the ground each covered, make the whole drive's.
    assert abs(tool.slip_ratio_pct(steps) - tool.slip_ratio_pct(homing)) > 0.05
    assert min(steps[0], homing[0]) <= whole[0] <= max(steps[0], homing[0])
    assert min(steps[1], homing[1]) <= whole[1] <= max(steps[1], homing[1])
