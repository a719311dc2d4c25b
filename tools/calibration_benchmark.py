"""Acceptance benchmark of the servo calibration (docs/calibration.md), on hidden robots.

    python tools/calibration_benchmark.py [--robots 8] [--seed 13] [--run-s 60] [--json FILE]

For each of N seeded hidden robots, drawn within a real servo spread (stop pulses 740..760,
top speeds +-15 % with a reverse asymmetry of +-5 %, softness +-30 %, lags 40..100 ms, wheel
radii and wheelbase +-3 %), on the simulated bench:

1. `gpibot calibrate servos` (the same code, in simulated time, rendered floor calibration):
   error of each stop pulse (units), of each curve (largest error over 650..850, % of that
   wheel's top speed), of each lag (%), of the radius ratio (%);
2. the loop of `gpibot run` for `--run-s` seconds on the nominal tables, logged, then
   `gpibot identify` on that log: stop and curve errors again. The loop runs in simulated
   time (`gpibot.calibrate.simrun`): on a shared 2-core machine a real-time run stalls;
3. the same loop with the calibration's fragment: mean tracking error (mm, truth against
   reference after settle_s) and command roughness (mean |change| from one frame to the
   next, both wheels, after settle_s, of the pulse widths and of the commanded wheel
   speeds), side by side with step 2.

Curves are compared as the calibration states them: effective wheel speeds (ground speed
over the controller's radius), against the true curve times true radius over that radius
(a camera cannot separate the two; docs/calibration.md). Both runs allow 5 cm of creep while
held still (safety.max_still_motion_m), since an untrimmed servo creeps at 750.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from gpibot.calibrate.benches import SimTimeBench
from gpibot.calibrate.fit import NotIdentifiableError, PlantFit, fit_plant
from gpibot.calibrate.fragment import fragment
from gpibot.calibrate.identify import observations_from_logs
from gpibot.calibrate.model import WheelCurve
from gpibot.calibrate.servos import fit_recording, record
from gpibot.calibrate.simrun import run_simulated
from gpibot.config import to_dict
from gpibot.log import schemas as topics
from gpibot.log.reader import read_session
from gpibot.loop.config import RunConfig, load_run_config
from gpibot.plants.boebot import BoeBotParams, ServoParams

NOMINAL_TOP = 5.03
GRID = np.arange(650, 851)


def hidden_robot(rng: np.random.Generator, skip: int = 0) -> BoeBotParams:
    """One robot drawn within the servo spread (module docstring), after `skip` others."""
    for _ in range(skip):
        hidden_robot(rng)
    def servo() -> ServoParams:
        return ServoParams(stop_pulse=float(rng.uniform(740, 760)),
                           top_speed_rad_s=NOMINAL_TOP * float(rng.uniform(0.85, 1.15)),
                           reverse_scale=float(rng.uniform(0.95, 1.05)),
                           softness_units=42.0 * float(rng.uniform(0.7, 1.3)),
                           lag_s=float(rng.uniform(0.04, 0.10)))
    return BoeBotParams(wheel_radius_left_m=0.033 * float(rng.uniform(0.97, 1.03)),
                        wheel_radius_right_m=0.033 * float(rng.uniform(0.97, 1.03)),
                        wheelbase_m=0.105 * float(rng.uniform(0.97, 1.03)),
                        left=servo(), right=servo())


def true_curve(robot: BoeBotParams, side: str, radius_m: float) -> np.ndarray:
    """The true effective speed (rad/s at the controller's radius) over GRID, forward +."""
    s: ServoParams = getattr(robot, side)
    r = robot.wheel_radius_left_m if side == "left" else robot.wheel_radius_right_m
    sign = 1 if side == "left" else -1
    return np.array([s.speed(sign * (p - s.stop_pulse)) for p in GRID]) * r / radius_m


def errors(fit: PlantFit, robot: BoeBotParams, radius_m: float,
           used: dict[str, tuple[float, float]] | None = None) -> dict[str, float | str]:
    """Stop (units), curve (% of top), lag (%) per wheel; radius ratio (%). With `used`
    (per wheel, the range of pulses a session held), also the curve error inside it."""
    out: dict[str, float | str] = {}
    tops = {}
    for side in ("left", "right"):
        w: WheelCurve = getattr(fit.plant, side)
        true = true_curve(robot, side, radius_m)
        servo: ServoParams = getattr(robot, side)
        radius = robot.wheel_radius_left_m if side == "left" else robot.wheel_radius_right_m
        tops[side] = servo.top_speed_rad_s * radius  # the asymptote, as radius_ratio's
        out[f"{side}_stop"] = w.stop_pulse - getattr(robot, side).stop_pulse
        gap = np.abs(w.speed(GRID) - true) / np.max(np.abs(true))
        out[f"{side}_curve_pct"] = 100 * float(np.max(gap))
        if used is not None:
            lo, hi = used[side]
            pulses = GRID
            inside = (pulses >= lo) & (pulses <= hi)
            out[f"{side}_curve_used_pct"] = 100 * float(np.max(gap[inside]))
        out[f"{side}_lag_pct"] = 100 * (w.lag_s / getattr(robot, side).lag_s - 1)
    out["ratio_pct"] = 100 * (fit.radius_ratio / (tops["right"] / tops["left"]) - 1)
    return out


def run(cfg: RunConfig, log: Path) -> dict[str, float | None]:
    """One logged run in simulated time; its mean tracking error and command roughness."""
    r = run_simulated(cfg, log)
    return {"error_mm": r.error_mm, "diverged_at_s": r.diverged_at_s,
            **roughness(log, cfg.settle_s)}


def roughness(log: Path, settle_s: float) -> dict[str, float]:
    """Mean |change| from one frame to the next, after `settle_s`, of both wheels' commands:
    the pulse widths (units, what the servos get) and the wheel speeds (rad/s, what the
    controller asks; each on its own tables)."""
    cmds = read_session(log, topics={topics.COMMAND}).topic(topics.COMMAND)
    after = [c for c in cmds if c["t_ctrl"] >= settle_s]
    p = np.array([[c["left_pulse"], c["right_pulse"]] for c in after], float).reshape(-1, 2)
    w = np.array([[c["left_rad_s"], c["right_rad_s"]] for c in after], float).reshape(-1, 2)
    if len(p) < 2:
        return {"roughness": float("nan"), "roughness_rad_s": float("nan")}
    return {"roughness": float(np.mean(np.abs(np.diff(p, axis=0)))),
            "roughness_rad_s": float(np.mean(np.abs(np.diff(w, axis=0))))}


def identify(log: Path, robot: BoeBotParams, cfg: RunConfig) -> dict[str, float | str]:
    """`gpibot identify` on one log: its errors against the truth, or why it refused."""
    obs, _ = observations_from_logs([log])
    used = {"left": (float(obs.left.min()), float(obs.left.max())),
            "right": (float(obs.right.min()), float(obs.right.max()))}
    try:
        return errors(fit_plant(obs, cfg.controller.wheel_radius_m, cfg.controller.wheelbase_m,
                                one_way_ok=True), robot, cfg.controller.wheel_radius_m, used)
    except NotIdentifiableError as exc:
        return {"refused": str(exc)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--run-s", type=float, default=60.0)
    ap.add_argument("--step-s", type=float, default=0.8)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--logs", type=Path, help="keep the run logs and fragments here")
    ap.add_argument("--rescore", action="store_true",
                    help="only re-score the logs kept in --logs (identify, roughness), for "
                         "the robots of --json, and print the tables again")
    args = ap.parse_args()
    if args.rescore:
        rows = json.loads(args.json.read_text())
        settle = RunConfig().settle_s
        for r in rows:
            robot = hidden_robot(np.random.default_rng(args.seed), skip=r["robot"])
            r["identify"] = {name: identify(args.logs / f"{name}{r['robot']}.mcap", robot,
                                            RunConfig())
                             for name in ("nominal", "calibrated")}
            for name in ("nominal", "calibrated"):
                r[f"{name}_run"].update(roughness(args.logs / f"{name}{r['robot']}.mcap",
                                                  settle))
        args.json.write_text(json.dumps(rows, indent=1))
        print(table(rows))
        return
    rng = np.random.default_rng(args.seed)
    rows = []
    base = load_run_config(None, (f"duration_s={args.run_s}", "safety.max_still_motion_m=0.05"))
    radius = base.controller.wheel_radius_m
    with tempfile.TemporaryDirectory() as scratch:
        tmp = str(args.logs or scratch)
        Path(tmp).mkdir(parents=True, exist_ok=True)
        for k in range(args.robots):
            robot = hidden_robot(rng)
            cfg = replace(base, sim=replace(base.sim, robot=robot, seed=k))
            a = cfg.arena_m
            t0 = time.perf_counter()
            rec = record(cfg, SimTimeBench(cfg, ((a[0] + a[1]) / 2, (a[2] + a[3]) / 2, 0.0)),
                         step_s=args.step_s)
            cal = fit_recording(cfg, rec)
            wall = time.perf_counter() - t0
            frag = Path(tmp) / f"robot{k}.yaml"
            frag.write_text(yaml.safe_dump(fragment(cal, cfg)))
            nominal = run(cfg, Path(tmp) / f"nominal{k}.mcap")
            merged = yaml.safe_load(frag.read_text())
            data = to_dict(cfg)
            data["controller"].update({k2: v for k2, v in merged["controller"].items()
                                       if k2 != "servo"})
            data["controller"]["servo"].update(merged["controller"]["servo"])
            calibrated_cfg = load_run_config(_write(Path(tmp) / f"cfg{k}.yaml", data))
            calibrated = run(calibrated_cfg, Path(tmp) / f"calibrated{k}.mcap")
            identified = {name: identify(Path(tmp) / f"{name}{k}.mcap", robot, cfg)
                          for name in ("nominal", "calibrated")}
            row = {"robot": k, "truth": to_dict(robot), "calibration_robot_s": rec.robot_s,
                   "calibration_wall_s": wall, "calibration": errors(cal, robot, radius),
                   "identify": identified, "nominal_run": nominal,
                   "calibrated_run": calibrated}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _ident(i: dict) -> str:
    if "refused" in i:
        return "refused | | "
    return (f"{i['left_stop']:+.2f} / {i['right_stop']:+.2f} | "
            f"{i['left_curve_pct']:.1f} / {i['right_curve_pct']:.1f} | "
            f"{i['left_curve_used_pct']:.1f} / {i['right_curve_used_pct']:.1f}")


def _run(r: dict) -> str:
    lost = f" (lost at {r['diverged_at_s']:.1f} s)" if r["diverged_at_s"] is not None else ""
    return f"{r['error_mm']:.2f}{lost} | {r['roughness']:.2f} | {r['roughness_rad_s']:.3f}"


def table(rows: list[dict]) -> str:
    """The Markdown tables of docs/calibration.md."""
    out = ["| robot | true stops L / R | stop error L / R | curve error L / R % | "
           "lag error L / R % | ratio error % |", "|---|---|---|---|---|---|"]
    for r in rows:
        c, t = r["calibration"], r["truth"]
        out.append(f"| {r['robot']} | {t['left']['stop_pulse']:.1f} / "
                   f"{t['right']['stop_pulse']:.1f} | {c['left_stop']:+.2f} / "
                   f"{c['right_stop']:+.2f} | {c['left_curve_pct']:.1f} / "
                   f"{c['right_curve_pct']:.1f} | {c['left_lag_pct']:+.0f} / "
                   f"{c['right_lag_pct']:+.0f} | {c['ratio_pct']:+.2f} |")
    out += ["", "| robot | nominal-table run: stop error L / R | curve error L / R % | "
            "inside the pulses used % | calibrated-table run: stop error L / R | curve error "
            "L / R % | inside the pulses used % |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        i = r["identify"]
        out.append(f"| {r['robot']} | {_ident(i['nominal'])} | {_ident(i['calibrated'])} |")
    out += ["", "| robot | nominal tables: mean error mm | roughness units/frame | rad/s "
            "per frame | calibrated: mean error mm | roughness units/frame | rad/s per frame |",
            "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['robot']} | {_run(r['nominal_run'])} | {_run(r['calibrated_run'])} |")
    return "\n".join(out)


if __name__ == "__main__":
    main()
