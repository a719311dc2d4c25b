"""`gpibot replay LOG --plant FILE`: the logged session's closed loop re-simulated on an
identified plant, with the logged settings and with the `--set` ones, side by side.

An open-loop replay feeds the logged measurements to a re-tuned controller: the
measurements were produced by the logged controller, so the re-tuned commands are never
applied and the tracking error cannot change. Here the plant of a calibration fragment
(`gpibot calibrate servos` or `gpibot identify`) closes the loop instead: the reference,
arena, duration and camera rate come from the log, the camera's latency is the median age
of the logged measurements, and the loop is `gpibot sim boebot`'s (`gpibot.sims.boebot`),
in simulated time, its camera the noise model rather than rendered frames.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gpibot.calibrate.identify import plant_from_fragment
from gpibot.log import schemas as topics
from gpibot.log.reader import Session
from gpibot.loop.config import apply_overrides, check
from gpibot.plants.boebot import CameraParams
from gpibot.replay.rerun import session_config
from gpibot.sims.boebot import BoeBotScenario, simulate


def resimulate(session: Session, plant_path: Path, overrides: tuple[str, ...],
               seed: int = 0) -> dict[str, Any]:
    """Closed-loop figures (`BoeBotRun.metrics`) with the logged and the overridden
    settings, on the plant of `plant_path`; one seed for both, so they differ only by the
    settings."""
    logged = session_config(session)
    tuned = check(apply_overrides(logged, overrides), "--set")
    ages = [m["age"] for m in session.topic(topics.CONTROL_INPUT) if m.get("age") is not None]
    camera = CameraParams(fps=logged.camera.fps,
                          latency_s=float(np.median(ages)) if ages else CameraParams().latency_s)
    base = BoeBotScenario(controller=logged.controller, robot=plant_from_fragment(plant_path),
                          camera=camera, trajectory=logged.trajectory, arena_m=logged.arena_m,
                          duration_s=logged.duration_s, settle_s=logged.settle_s)
    return {"plant": str(plant_path), "camera_latency_s": camera.latency_s,
            "overrides": list(overrides),
            "logged_settings": simulate(base, seed).metrics(),
            "with_overrides": simulate(replace(base, controller=tuned.controller), seed).metrics()}


def describe(r: dict[str, Any]) -> str:
    """The side-by-side text report."""
    a, b = r["logged_settings"], r["with_overrides"]
    lines = [f"plant            {r['plant']} (closed loop, simulated; camera latency "
             f"{1e3 * r['camera_latency_s']:.0f} ms)",
             f"{'':17}{'logged settings':>18}{'with --set':>14}"]
    rows = [("mean error mm", a["tracking_error_mm"]["mean"], b["tracking_error_mm"]["mean"]),
            ("max error mm", a["tracking_error_mm"]["max"], b["tracking_error_mm"]["max"]),
            ("roughness", a["control_roughness"], b["control_roughness"]),
            ("saturated", a["saturation_fraction"], b["saturation_fraction"])]
    lines += [f"{name:<17}{x:>18.3f}{y:>14.3f}" for name, x, y in rows]
    lines.append(f"overrides        {', '.join(r['overrides']) or 'none'}")
    return "\n".join(lines)
