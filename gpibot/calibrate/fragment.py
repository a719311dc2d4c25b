"""What a calibration writes: the config fragment, the JSON report, the text summary.

The fragment holds the controller's keys the fit determines: per-wheel servo tables and
lags (`controller.servo`), the effective wheelbase (`controller.wheelbase_m`), and, when the
slower wheel cannot reach it, `controller.wheel_speed_limit_rad_s` lowered to what it reaches
(the controller refuses a limit beyond its tables). `gpibot run
--config FRAGMENT` loads it as it is (every other key keeps its default).

`radius_ratio` is the right wheel's effective forward top speed over the left's. A camera
sees ground speed only, so a wheel's radius and its servo's speed scale are one factor to
it: the ratio is the radius ratio when the two servos are equally fast, and either way it is
the factor the controller's tables already carry (docs/calibration.md).
"""

from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gpibot.calibrate.fit import PlantFit, wheel
from gpibot.calibrate.model import WHEEL_NAMES
from gpibot.loop.config import RunConfig


def fragment(fit: PlantFit, cfg: RunConfig) -> dict[str, Any]:
    """The config fragment as a mapping (see the module docstring)."""
    servo: dict[str, Any] = {}
    for side in ("left", "right"):
        pulses, speeds = wheel(fit, side).table()
        servo[f"{side}_pulses"] = list(pulses)
        servo[f"{side}_speeds_rad_s"] = list(speeds)
    for side in ("left", "right"):
        servo[f"{side}_lag_s"] = round(wheel(fit, side).lag_s, 4)
    controller: dict[str, Any] = {"wheelbase_m": round(fit.plant.wheelbase_m, 5), "servo": servo}
    reach = reach_rad_s(fit)
    limit = cfg.controller.wheel_speed_limit_rad_s  # None: the servo map's range
    if limit is None or limit > reach:
        controller["wheel_speed_limit_rad_s"] = math.floor(100 * reach) / 100
    return {"controller": controller}


def reach_rad_s(fit: PlantFit) -> float:
    """The largest speed both wheels reach both ways within 650..850 (effective rad/s)."""
    out = math.inf
    for side in ("left", "right"):
        w = wheel(fit, side)
        ends = w.speed(np.array([650.0, 850.0]))
        out = min(out, float(abs(ends).min()))
    return out


def write_fragment(path: Path, fit: PlantFit, cfg: RunConfig, source: str) -> None:
    """Write the fragment as YAML with a header saying where it came from."""
    head = (f"# {source}, {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}: "
            f"{fit.duration_s:.0f} s, {fit.poses} poses, residuals {fit.position_rms_mm:.2f} "
            f"mm / {fit.heading_rms_deg:.2f} deg rms.\n"
            f"# Stop pulses {fit.plant.left.stop_pulse:.1f} (left) and "
            f"{fit.plant.right.stop_pulse:.1f} (right). Use: gpibot run --config {path.name}\n")
    body = yaml.safe_dump(fragment(fit, cfg), sort_keys=False, default_flow_style=None,
                          width=100)
    path.write_text(head + body, encoding="utf-8")


def report(fit: PlantFit, robot_s: float | None = None) -> dict[str, Any]:
    """The --json object: per wheel its numbers and table, the robot's, quality."""
    out: dict[str, Any] = {}
    intervals: dict[str, Any] = {}
    for side in ("left", "right"):
        w = wheel(fit, side)
        pulses, speeds = w.table()
        out[side] = {"stop_pulse": round(w.stop_pulse, 2),
                     "deadband_units": round(w.deadband_units, 2),
                     "top_forward_rad_s": round(w.top_forward_rad_s, 4),
                     "top_reverse_rad_s": round(w.top_reverse_rad_s, 4),
                     "softness_units": round(w.softness_units, 2),
                     "lag_s": round(w.lag_s, 4), "pulses": list(pulses),
                     "speeds_rad_s": list(speeds)}
        for n in WHEEL_NAMES:
            lo, hi = fit.interval(f"{side}.{n}")
            name = f"{side}.{n}"
            intervals[name] = None if name in fit.assumed else [round(lo, 4), round(hi, 4)]
    lo, hi = fit.interval("wheelbase_m")
    intervals["wheelbase_m"] = [round(lo, 5), round(hi, 5)]
    k_l = fit.names.index("left.top_forward_rad_s")
    k_r = fit.names.index("right.top_forward_rad_s")
    rel = math.hypot(fit.half_width[k_l] / fit.plant.left.top_forward_rad_s,
                     fit.half_width[k_r] / fit.plant.right.top_forward_rad_s)
    intervals["radius_ratio"] = [round(fit.radius_ratio * (1 - rel), 5),
                                 round(fit.radius_ratio * (1 + rel), 5)]
    out.update({
        "firmware_trims": trims(fit),
        "wheelbase_m": round(fit.plant.wheelbase_m, 5),
        "radius_ratio": round(fit.radius_ratio, 5),
        "wheel_radius_m": fit.plant.radius_m,
        "duration_s": round(robot_s if robot_s is not None else fit.duration_s, 2),
        "quality": {"position_rms_mm": round(fit.position_rms_mm, 3),
                    "heading_rms_deg": round(fit.heading_rms_deg, 3),
                    "poses": fit.poses, "commands": fit.commands,
                    "confidence": 0.95, "intervals": intervals,
                    "assumed": list(fit.assumed)},
    })
    return out


def trims(fit: PlantFit) -> dict[str, int]:
    """The firmware's TrimL and TrimR (PULSOUT units) that would put each stop at 750: the
    Stamp adds the trim to every pulse, so the trim is the stop pulse less 750."""
    return {"TrimL": round(fit.plant.left.stop_pulse - 750),
            "TrimR": round(fit.plant.right.stop_pulse - 750)}


def describe(r: dict[str, Any]) -> str:
    """The human-readable summary of a calibration report."""
    lines = []
    for side in ("left", "right"):
        w = r[side]
        lines.append(f"{side:<6} stop {w['stop_pulse']:.1f}, deadband +-{w['deadband_units']:.1f}"
                     f", top {w['top_forward_rad_s']:.2f} forward / "
                     f"{w['top_reverse_rad_s']:.2f} back rad/s, lag {1e3 * w['lag_s']:.0f} ms")
    q = r["quality"]
    lines += [f"robot  wheelbase {1e3 * r['wheelbase_m']:.1f} mm, radius ratio "
              f"{r['radius_ratio']:.4f} (right/left effective)",
              f"fit    {q['poses']} poses, residuals {q['position_rms_mm']:.2f} mm and "
              f"{q['heading_rms_deg']:.2f} deg rms, {r['duration_s']:.1f} s"]
    if q["assumed"]:
        lines.append(f"held   {', '.join(q['assumed'])} (not seen: see docs/calibration.md)")
    t = r["firmware_trims"]
    lines.append(f"trims  to stop at 750 without tables: TrimL CON {t['TrimL']}, TrimR CON "
                 f"{t['TrimR']} in firmware/gpibot.bs2 (reflash, then calibrate again)")
    for key in ("out", "plot"):
        if key in r:
            lines.append(f"{key:<7}{r[key]}")
    return "\n".join(lines)
