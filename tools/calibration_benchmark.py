"""Acceptance benchmark of the servo calibration (docs/calibration.md), on hidden robots.

    python tools/calibration_benchmark.py [--robots 8] [--edges] [--seed 13] [--run-s 60]
        [--seeds 4] [--json FILE] [--only 0,2,...] [--set KEY=VALUE ...]

For each of N seeded hidden robots, drawn within a real servo spread (stop pulses 740..760,
top speeds +-15 % with a reverse asymmetry of +-5 %, softness +-30 %, lags 40..100 ms, wheel
radii and wheelbase +-3 %), and with `--edges` for 8 more drawn likewise but untrimmed at
the spread's edges (`EDGE_STOPS`), on the simulated bench:

1. `gpibot calibrate servos` (the same code, in simulated time, rendered floor calibration):
   error of each stop pulse (units), of each curve (largest error over 650..850, % of that
   wheel's top speed), of each lag (%), of the radius ratio (%), and how many of the 95 %
   intervals hold the truth;
2. the loop of `gpibot run` for `--run-s` seconds on the nominal tables, logged, then
   `gpibot identify` on that log: stop and curve errors again, over 650..850 and inside
   the pulses the session supports (`PlantFit.supported`). The loop runs in simulated
   time (`gpibot.loop.simulated_bench.SimTimeBench`): on a shared 2-core machine a
   real-time run stalls;
3. the same loop with the calibration's fragment: mean tracking error (mm, truth against
   reference after settle_s) and command jitter (`roughness`), side by side with step 2.

Each arm runs `--seeds` times, each run with its own camera and slip seed (`run_seed`), the
same seeds in both arms; the arms are compared seed by seed, by the geometric mean of the
ratios calibrated over nominal with its 95 % interval (`paired`). One run per arm cannot
tell the tables' effect on the jitter from the seed's (docs/calibration.md).

Curves are compared as the calibration states them: effective wheel speeds (ground speed
over the controller's radius), against the true curve times true radius over that radius;
the radius ratio likewise, as `gpibot.calibrate.model.radius_ratio` of the true curves (a
camera cannot separate radius from servo speed; docs/calibration.md). Both runs allow 5 cm
of creep while held still (safety.max_still_motion_m), since an untrimmed servo creeps at
750. The last lines printed count what meets each acceptance line.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from scipy import stats

from gpibot.calibrate.fit import NotIdentifiableError, Observations, PlantFit, fit_plant
from gpibot.calibrate.fragment import fragment
from gpibot.calibrate.identify import observations_from_logs
from gpibot.calibrate.model import WheelCurve, radius_ratio
from gpibot.calibrate.servos import fit_recording, open_rig, record
from gpibot.clock import now
from gpibot.config import to_dict
from gpibot.control.servo_map import ServoMap
from gpibot.control.unicycle import UnicycleConfig
from gpibot.log import schemas as topics
from gpibot.log.reader import read_session
from gpibot.loop.config import RunConfig, load_run_config
from gpibot.loop.session import open_bench, run_session
from gpibot.loop.simulated_bench import SimTimeBench
from gpibot.plants.boebot import BoeBot, BoeBotParams, ServoParams
from gpibot.replay.rerun import session_config

NOMINAL_TOP = 5.03
GRID = np.arange(650, 851)


def hidden_robot(rng: np.random.Generator) -> BoeBotParams:
    """One robot drawn within the servo spread (module docstring)."""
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


EDGE_STOPS = ((740.0, 760.0), (760.0, 740.0), (756.0, 743.5), (743.5, 756.0),
              (740.0, 740.0), (760.0, 760.0), (745.0, 755.0), (755.0, 745.0))
"""Stop pulses (left, right) of the untrimmed robots that `--edges` adds: off in opposite
directions, so that the wheels creep together at 750 (back, then forward, at the spread's
edges, the pair an untrimmed robot first failed to home with and its mirror, and half-way),
and in the same direction (the robot creeps round, each way)."""


def robots(seed: int, drawn: int, edges: bool) -> list[BoeBotParams]:
    """The benchmark's hidden robots: `drawn` of them from `seed` (`hidden_robot`), then
    with `edges` one per `EDGE_STOPS` pair, each drawn likewise after them with its stops
    set to the pair."""
    rng = np.random.default_rng(seed)
    out = [hidden_robot(rng) for _ in range(drawn)]
    for left, right in EDGE_STOPS if edges else ():
        r = hidden_robot(rng)
        out.append(replace(r, left=replace(r.left, stop_pulse=left),
                           right=replace(r.right, stop_pulse=right)))
    return out


def true_speed(robot: BoeBotParams, side: str, pulses: np.ndarray,
               radius_m: float) -> np.ndarray:
    """The true steady speed of a wheel (effective rad/s at `radius_m`, forward +) at
    pulse widths `pulses` (units), same shape."""
    s: ServoParams = getattr(robot, side)
    r = robot.wheel_radius_left_m if side == "left" else robot.wheel_radius_right_m
    sign = 1 if side == "left" else -1
    return np.array([s.speed(sign * (q - s.stop_pulse)) for q in pulses]) * r / radius_m


def true_curve(robot: BoeBotParams, side: str, radius_m: float) -> np.ndarray:
    """The true effective speed (rad/s at the controller's radius) over GRID, forward +."""
    return true_speed(robot, side, GRID, radius_m)


def true_vector(robot: BoeBotParams, radius_m: float) -> np.ndarray:
    """The truth in the fit's 13 numbers (`PARAMETER_NAMES`; speeds effective)."""
    out = []
    for side, r in (("left", robot.wheel_radius_left_m), ("right", robot.wheel_radius_right_m)):
        s: ServoParams = getattr(robot, side)
        top = s.top_speed_rad_s * r / radius_m
        out += [s.stop_pulse, s.deadband_units, top, top * s.reverse_scale, s.softness_units,
                s.lag_s]
    return np.array([*out, robot.wheelbase_m])


def errors(fit: PlantFit, robot: BoeBotParams, radius_m: float,
           supported: bool = False) -> dict[str, float | str]:
    """Stop (units), curve (% of top), lag (%) per wheel; radius ratio (%); how many of the
    fitted numbers' 95 % intervals hold the truth (`covered` of `intervals`), and whether
    the ratio's does. With `supported`, also the curve error inside the pulses the
    observations support (`PlantFit.supported`)."""
    out: dict[str, float | str] = {}
    for side in ("left", "right"):
        w: WheelCurve = getattr(fit.plant, side)
        true = true_curve(robot, side, radius_m)
        out[f"{side}_stop"] = w.stop_pulse - getattr(robot, side).stop_pulse
        gap = np.abs(w.speed(GRID) - true) / np.max(np.abs(true))
        out[f"{side}_curve_pct"] = 100 * float(np.max(gap))
        if supported:
            lo, hi = fit.supported[side]
            inside = np.abs(GRID - (lo + hi) / 2) <= (hi - lo) / 2
            out[f"{side}_curve_used_pct"] = 100 * float(np.max(gap[inside]))
        out[f"{side}_lag_pct"] = 100 * (w.lag_s / getattr(robot, side).lag_s - 1)
    truth = radius_ratio(true_curve(robot, "left", radius_m), true_curve(robot, "right",
                                                                         radius_m))
    out["ratio_pct"] = 100 * (fit.radius_ratio / truth - 1)
    out["ratio_covered"] = float(abs(fit.radius_ratio - truth) <= fit.ratio_half_width)
    fitted = [k for k, n in enumerate(fit.names) if n not in fit.assumed]
    miss = np.abs(fit.plant.vector() - true_vector(robot, radius_m)) > fit.half_width
    out["intervals"] = float(len(fitted))
    out["covered"] = float(len(fitted) - int(miss[fitted].sum()))
    return out


RUN_METRICS = ("error_mm", "table_gain", "jitter_rad_s", "jitter_true_rad_s", "jitter_units",
               "roughness")
COMPARED = ("error_mm", "jitter_true_rad_s", "jitter_units", "jitter_rad_s")
"""What the two arms are compared by, seed by seed (`paired`)."""
ROUGHNESS = {"jitter_true_rad_s": "at the servos", "jitter_units": "in pulse units"}
"""How rough the commands sent are, each counted for "not rougher": not resolved higher."""


def run_seed(robot: int, j: int) -> int:
    """The camera and slip seed (`sim.seed`) of run `j` of robot `robot`; run 0 has the
    robot's own, which its calibration used."""
    return robot + 1000 * j


def paired(nominal: list[dict], calibrated: list[dict], key: str) -> tuple[float, float]:
    """Calibrated over nominal `key`, the runs paired by seed (the same camera noise and
    slip in both arms, so the ratio is the tables', not the seeds'): the mean of the log
    ratios and its 95 % half-width (Student t over the seeds). In logs, because the figures
    are positive and a lost run is many times worse, not a fixed amount worse."""
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.log([c[key] / n[key] for n, c in zip(nominal, calibrated, strict=True)])
    if not np.all(np.isfinite(d)):  # a run lost before settle_s has no figure
        return math.nan, math.inf
    if d.size < 2:
        return float(d.mean()), math.inf
    return float(d.mean()), float(stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1)
                                  / math.sqrt(d.size))


def slip_ratio_pct(mean_slip: tuple[float, float]) -> float:
    """The radius ratio's error (%) that a mean slip (left, right) makes: each wheel's ground
    speed off its servo's by it, which no camera can tell from the servo's own speed."""
    return 100 * ((1 + mean_slip[1]) / (1 + mean_slip[0]) - 1)


class SlipLog:
    """The true plant's slip totals (`BoeBot.slip_totals`) sampled through a drive: the
    progress callback of `record`, called once per frame."""

    def __init__(self, plant: BoeBot) -> None:
        self.plant = plant
        self.times: list[float] = []  # the plant's time (s)
        self.totals: list[np.ndarray] = []  # left, right slipped ground; left, right ground (m)

    def __call__(self, _fraction: float) -> None:
        self.times.append(self.plant.t)
        self.totals.append(np.concatenate(self.plant.slip_totals))

    def mean_slip(self, spans: list[tuple[str, float, float]]) -> tuple[float, float]:
        """(left, right) slip averaged over the ground each wheel covered inside `spans`
        ((label, start, end), s: `Recording.steps`), interpolated between the samples. On robot 9
        the steps' slip, not the whole drive's, is what the fit's ratio carried; over all
        the robots either average is the slip's effect to about 0.1 % rms
        (docs/calibration.md, "The slip's share")."""
        t, totals = np.array(self.times), np.array(self.totals).reshape(-1, 4)
        inside = np.zeros(4)
        for _, start, end in spans:
            inside += [np.interp(end, t, c) - np.interp(start, t, c) for c in totals.T]
        mean = np.divide(inside[:2], inside[2:], out=np.zeros(2), where=inside[2:] > 0)
        return float(mean[0]), float(mean[1])


def run(cfg: RunConfig, log: Path, robot: BoeBotParams) -> dict[str, float | None]:
    """One logged run of `gpibot run`'s session in simulated time; its mean tracking error,
    when a safety rule stopped it (s after go; None if it finished) and command jitter."""
    cfg = replace(cfg, log=replace(cfg.log, path=str(log)))
    r = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(), simulated_time=True))
    t = {e["kind"]: e["t"] for e in read_session(log, topics={topics.EVENT}).topic(topics.EVENT)}
    mean = r.summary.tracking_error_mm["mean"]
    return {"error_mm": math.inf if mean is None else mean,
            "diverged_at_s": t["stop"] - t.get("go", t["stop"]) if r.safety_stop else None,
            **roughness(log, cfg.settle_s, robot, cfg.controller)}


def roughness(log: Path, settle_s: float, robot: BoeBotParams,
              controller: UnicycleConfig) -> dict[str, float]:
    """Command jitter after `settle_s`: the rms of the second difference from frame to
    frame, both wheels, of the commanded wheel speeds (`jitter_rad_s`, rad/s, the
    controller's output), of the pulse widths (`jitter_units`), and of the speeds those
    pulses ask of the true servos (`jitter_true_rad_s`, rad/s at the controller's radius:
    what the wheels are really told, whatever tables made the pulses). A second difference
    leaves out the trajectory's own steady change of speed, which the mean |change| of the
    earlier benchmark mostly measured. Also that mean |change| of the pulses
    (`roughness`, units), for comparison, and `table_gain`: the median over the commands of
    the true servo's slope over the tables' (speed per unit, both wheels), how much more
    the robot does than the controller's tables say; 1 when the tables are right."""
    cmds = read_session(log, topics={topics.COMMAND}).topic(topics.COMMAND)
    after = [c for c in cmds if c["t_ctrl"] >= settle_s]
    p = np.array([[c["left_pulse"], c["right_pulse"]] for c in after], float).reshape(-1, 2)
    w = np.array([[c["left_rad_s"], c["right_rad_s"]] for c in after], float).reshape(-1, 2)
    if len(p) < 3:
        return dict.fromkeys(("roughness", "jitter_units", "jitter_rad_s",
                              "jitter_true_rad_s", "table_gain"), float("nan"))
    radius_m = controller.wheel_radius_m
    true = np.column_stack([true_speed(robot, "left", p[:, 0], radius_m),
                            true_speed(robot, "right", p[:, 1], radius_m)])
    tables = ServoMap(controller.servo)
    gains = []
    for side, wheel_map, q in (("left", tables.left, p[:, 0]), ("right", tables.right, p[:, 1])):
        slope = (true_speed(robot, side, q + 1, radius_m)
                 - true_speed(robot, side, q - 1, radius_m))
        table = np.array([wheel_map.speed(x + 1) - wheel_map.speed(x - 1) for x in q])
        ok = np.abs(table) > 1e-9
        gains.append(slope[ok] / table[ok])

    def jitter(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.diff(x, 2, axis=0) ** 2)))

    return {"roughness": float(np.mean(np.abs(np.diff(p, axis=0)))),
            "jitter_units": jitter(p), "jitter_rad_s": jitter(w),
            "jitter_true_rad_s": jitter(true),
            "table_gain": float(np.median(np.concatenate(gains)))}


def identify(log: Path, robot: BoeBotParams, cfg: RunConfig) -> dict[str, float | str]:
    """`gpibot identify` on one log: its errors against the truth, or why it refused."""
    obs, _ = observations_from_logs([log])
    try:
        return errors(fit_plant(obs, cfg.controller.wheel_radius_m, cfg.controller.wheelbase_m,
                                one_way_ok=True), robot, cfg.controller.wheel_radius_m, True)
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
                    help="only re-score what --logs kept (refit each calibration recording, "
                         "identify, roughness), for the robots of --json, and print the "
                         "tables again")
    ap.add_argument("--slip", type=float, default=BoeBotParams().slip_std,
                    help="the hidden robots' slip noise (std of the multiplicative "
                         "ground-speed noise; the simulator's default)")
    ap.add_argument("--seeds", type=int, default=4,
                    help="runs per arm and robot, each with its own camera and slip seed; "
                         "the arms are compared seed by seed (paired)")
    ap.add_argument("--calibration-only", action="store_true",
                    help="calibrate each robot and score it; no runs, no identify")
    ap.add_argument("--edges", action="store_true",
                    help="after the --robots drawn ones, the untrimmed robots of EDGE_STOPS "
                         "(stops at the spread's edges, each way)")
    ap.add_argument("--only", type=lambda text: [int(k) for k in text.split(",")],
                    help="run only these robots (comma-separated indices), e.g. to share "
                         "the robots between processes; their rows merge by index")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a run-config setting for every calibration and run, as gpibot "
                         "run's --set (repeat), e.g. camera.latency_s=0.03 to pin the latency "
                         "that the start sequence's robot step would measure")
    args = ap.parse_args()
    if args.seeds < 1 or args.robots < 1:
        ap.error(f"--seeds and --robots must be at least 1, got {args.seeds} and {args.robots}")
    if args.rescore:
        rows = json.loads(args.json.read_text())
        settle = RunConfig().settle_s
        hidden = robots(args.seed, args.robots, args.edges)
        for r in rows:
            robot = replace(hidden[r["robot"]], slip_std=r["truth"]["slip_std"])
            cfg = RunConfig()
            rec = json.loads((args.logs / f"recording{r['robot']}.json").read_text())
            obs = Observations.build([tuple(a) for a in rec["acks"]],
                                     [tuple(p) for p in rec["poses"]],
                                     rec.get("camera_latency_s", cfg.camera.told_latency_s))
            r["calibration"] = errors(fit_plant(obs, cfg.controller.wheel_radius_m,
                                                cfg.controller.wheelbase_m), robot,
                                      cfg.controller.wheel_radius_m)
            if "nominal_runs" not in r:
                continue
            r["identify"] = {name: identify(args.logs / f"{name}{r['robot']}_0.mcap", robot,
                                            RunConfig())
                             for name in ("nominal", "calibrated")}
            for name in ("nominal", "calibrated"):
                for j, one in enumerate(r[f"{name}_runs"]):
                    log = args.logs / f"{name}{r['robot']}_{j}.mcap"
                    logged = session_config(read_session(log, topics=set()))
                    one.update(roughness(log, settle, robot, logged.controller))
        args.json.write_text(json.dumps(rows, indent=1))
        print(table(rows))
        return
    hidden = robots(args.seed, args.robots, args.edges)
    rows = []
    base = load_run_config(None, (f"duration_s={args.run_s}", "safety.max_still_motion_m=0.05",
                                  *args.set))
    radius = base.controller.wheel_radius_m
    with tempfile.TemporaryDirectory() as scratch:
        tmp = str(args.logs or scratch)
        Path(tmp).mkdir(parents=True, exist_ok=True)
        for k in args.only or range(len(hidden)):
            robot = replace(hidden[k], slip_std=args.slip)
            cfg = replace(base, sim=replace(base.sim, robot=robot, seed=k))
            t0 = now()
            with ExitStack() as stack:
                rig, _ = open_rig(cfg, stack)
                assert isinstance(rig.bench, SimTimeBench)
                slips = SlipLog(rig.bench.plant)
                rec = record(cfg, rig, step_s=args.step_s, progress=slips)
            cal = fit_recording(cfg, rec)
            wall = now() - t0
            slip = slip_ratio_pct(slips.mean_slip(rec.steps))
            drive = slip_ratio_pct(slips.plant.mean_slip)
            (Path(tmp) / f"recording{k}.json").write_text(json.dumps(
                {"acks": rec.acks, "poses": rec.poses, "robot_s": rec.robot_s,
                 "camera_latency_s": rec.camera_latency_s, "steps": rec.steps,
                 "slip_ratio_pct": slip, "slip_ratio_drive_pct": drive}))
            row = {"robot": k, "truth": to_dict(robot), "calibration_robot_s": rec.robot_s,
                   "calibration_wall_s": wall, "calibration": errors(cal, robot, radius),
                   "slip_ratio_pct": slip, "slip_ratio_drive_pct": drive}
            rows.append(row)
            if args.calibration_only:
                print(json.dumps(row), flush=True)
                continue
            frag = Path(tmp) / f"robot{k}.yaml"
            frag.write_text(yaml.safe_dump(fragment(cal, cfg)))
            merged = yaml.safe_load(frag.read_text())
            data = to_dict(cfg)
            data["controller"].update({k2: v for k2, v in merged["controller"].items()
                                       if k2 != "servo"})
            data["controller"]["servo"].update(merged["controller"]["servo"])
            calibrated_cfg = load_run_config(_write(Path(tmp) / f"cfg{k}.yaml", data))
            for name, arm in (("nominal", cfg), ("calibrated", calibrated_cfg)):
                row[f"{name}_runs"] = [
                    run(replace(arm, sim=replace(arm.sim, seed=run_seed(k, j))),
                        Path(tmp) / f"{name}{k}_{j}.mcap", robot) for j in range(args.seeds)]
            row["identify"] = {name: identify(Path(tmp) / f"{name}{k}_0.mcap", robot, cfg)
                               for name in ("nominal", "calibrated")}
            print(json.dumps(row), flush=True)
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


def _slip(row: dict, key: str = "slip_ratio_pct") -> str:
    return f"{row[key]:+.2f}" if key in row else "n/a"


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _ident(i: dict) -> str:
    if "refused" in i:
        return "refused | | "
    return (f"{i['left_stop']:+.2f} / {i['right_stop']:+.2f} | "
            f"{i['left_curve_pct']:.1f} / {i['right_curve_pct']:.1f} | "
            f"{i['left_curve_used_pct']:.1f} / {i['right_curve_used_pct']:.1f}")


def _run(runs: list[dict]) -> str:
    lost = sum(r["diverged_at_s"] is not None for r in runs)
    note = f" (lost in {lost} of {len(runs)})" if lost else ""
    m = {key: float(np.mean([r[key] for r in runs])) for key in RUN_METRICS}
    return (f"{m['error_mm']:.2f}{note} | {m['table_gain']:.2f} | {m['jitter_rad_s']:.4f} | "
            f"{m['jitter_true_rad_s']:.4f} | {m['jitter_units']:.2f} | {m['roughness']:.2f}")


def _diff(r: dict, key: str) -> str:
    """The calibrated arm's `key` against the nominal's, % change (95 % interval)."""
    mean, half = paired(r["nominal_runs"], r["calibrated_runs"], key)
    if not math.isfinite(mean):
        return "n/a (a run lost before settle_s)"
    lo, mid, hi = (100 * math.expm1(x) for x in (mean - half, mean, mean + half))
    return f"{mid:+.1f} ({lo:+.1f} to {hi:+.1f})"


def table(rows: list[dict]) -> str:
    """The Markdown tables of docs/calibration.md, and a summary of the counts."""
    out = ["| robot | true stops L / R | stop error L / R | curve error L / R % | "
           "lag error L / R % | ratio error % | the slip's share % | over the whole drive % | "
           "ratio's interval holds the truth | intervals holding the truth |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c, t = r["calibration"], r["truth"]
        out.append(f"| {r['robot']} | {t['left']['stop_pulse']:.1f} / "
                   f"{t['right']['stop_pulse']:.1f} | {c['left_stop']:+.2f} / "
                   f"{c['right_stop']:+.2f} | {c['left_curve_pct']:.1f} / "
                   f"{c['right_curve_pct']:.1f} | {c['left_lag_pct']:+.0f} / "
                   f"{c['right_lag_pct']:+.0f} | {c['ratio_pct']:+.2f} | {_slip(r)} | "
                   f"{_slip(r, 'slip_ratio_drive_pct')} | "
                   f"{'yes' if c['ratio_covered'] else 'no'} | "
                   f"{c['covered']:.0f} of {c['intervals']:.0f} |")
    if any("nominal_runs" not in r for r in rows):
        return "\n".join([*out, "", summary(rows)])
    out += ["", "| robot | nominal-table run: stop error L / R | curve error L / R % | "
            "inside the supported pulses % | calibrated-table run: stop error L / R | curve "
            "error L / R % | inside the supported pulses % |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        i = r["identify"]
        out.append(f"| {r['robot']} | {_ident(i['nominal'])} | {_ident(i['calibrated'])} |")
    out += ["", "| robot | nominal tables: mean error mm | table gain | jitter rad/s | "
            "jitter at the servos rad/s | jitter units | mean change units | calibrated: mean "
            "error mm | table gain | jitter rad/s | jitter at the servos rad/s | jitter units "
            "| mean change units |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['robot']} | {_run(r['nominal_runs'])} | {_run(r['calibrated_runs'])} |")
    out += ["", "| robot | mean error, calibrated against nominal % | jitter at the servos % "
            "| jitter units % | jitter rad/s % |", "|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['robot']} | {_diff(r, 'error_mm')} | "
                   f"{_diff(r, 'jitter_true_rad_s')} | {_diff(r, 'jitter_units')} | "
                   f"{_diff(r, 'jitter_rad_s')} |")
    out += ["", summary(rows)]
    return "\n".join(out)


def summary(rows: list[dict]) -> str:
    """How many robots (wheels) meet each acceptance line, and the intervals' coverage."""
    cal = [r["calibration"] for r in rows]
    worst = {"stop": max(abs(c[f"{s}_stop"]) for c in cal for s in ("left", "right")),
             "curve": max(c[f"{s}_curve_pct"] for c in cal for s in ("left", "right")),
             "lag": max(abs(c[f"{s}_lag_pct"]) for c in cal for s in ("left", "right"))}
    n = len(rows)
    lines = [
        f"calibration: stops within {worst['stop']:.2f} units, curves within "
        f"{worst['curve']:.1f} %, lags within {worst['lag']:.0f} %; radius ratio within "
        f"0.5 % on {sum(abs(c['ratio_pct']) <= 0.5 for c in cal)} of {n} (largest "
        f"{max(abs(c['ratio_pct']) for c in cal):.2f} %)",
        f"95 % intervals holding the truth: {sum(c['covered'] for c in cal):.0f} of "
        f"{sum(c['intervals'] for c in cal):.0f} numbers, the ratio's on "
        f"{sum(c['ratio_covered'] for c in cal):.0f} of {n}",
    ]
    if all("slip_ratio_pct" in r for r in rows):
        slip = np.array([r["slip_ratio_pct"] for r in rows])
        ratio = np.array([c["ratio_pct"] for c in cal])
        lines.append(f"radius ratio error rms {np.sqrt(np.mean(ratio ** 2)):.2f} %; the slip's "
                     f"share alone rms {np.sqrt(np.mean(slip ** 2)):.2f} % (largest "
                     f"{np.max(np.abs(slip)):.2f} %), within 0.5 % on "
                     f"{int(np.sum(np.abs(slip) <= 0.5))} of {n}")
        held = (np.abs(ratio) <= 0.5) | (np.abs(ratio - slip) <= 0.2)
        lines.append(f"radius ratio within 0.5 %, or within 0.2 % of the slip's share: on "
                     f"{int(held.sum())} of {n} (largest beyond the slip's share "
                     f"{np.max(np.abs(ratio - slip)):.2f} %)")
        if all("slip_ratio_drive_pct" in r for r in rows):
            drive = np.array([r["slip_ratio_drive_pct"] for r in rows])
            held = (np.abs(ratio) <= 0.5) | (np.abs(ratio - drive) <= 0.2)
            lines.append(f"the same with the slip's share over the whole drive, homing included: "
                         f"on {int(held.sum())} of {n} (largest beyond it "
                         f"{np.max(np.abs(ratio - drive)):.2f} %; rms beyond it "
                         f"{np.sqrt(np.mean((ratio - drive) ** 2)):.2f} %, beyond the steps' "
                         f"{np.sqrt(np.mean((ratio - slip) ** 2)):.2f} %)")
    if any("nominal_runs" not in r for r in rows):
        return "\n".join(lines)
    ids = [i for r in rows for i in r["identify"].values() if "refused" not in i]
    lines.append(
        f"identify ({len(ids)} logs fitted): stops within "
        f"{max(abs(i[f'{s}_stop']) for i in ids for s in ('left', 'right')):.2f} units; "
        f"curves within {max(i[f'{s}_curve_used_pct'] for i in ids for s in ('left', 'right')):.1f}"
        f" % inside the supported pulses, "
        f"{max(i[f'{s}_curve_pct'] for i in ids for s in ('left', 'right')):.1f} % over 650..850")
    seeds = len(rows[0]["nominal_runs"])
    for key in COMPARED:
        verdicts = [paired(r["nominal_runs"], r["calibrated_runs"], key) for r in rows]
        lower = sum(m + h < 0 for m, h in verdicts)
        higher = sum(m - h > 0 for m, h in verdicts)
        lines.append(f"calibrated against nominal, {key} (paired over {seeds} seeds, 95 %): "
                     f"lower on {lower} of {n}, higher on {higher}, not resolved on "
                     f"{n - lower - higher}")
    for key, what in ROUGHNESS.items():
        rougher = []
        for r in rows:
            mean, half = paired(r["nominal_runs"], r["calibrated_runs"], key)
            if mean - half > 0:
                rougher.append(str(r["robot"]))
        lines.append(f"with the calibration, commands not rougher {what} (paired over {seeds} "
                     f"seeds, 95 %): on {n - len(rougher)} of {n}"
                     + (f"; rougher on robot {', '.join(rougher)}" if rougher else ""))
    return "\n".join(lines)


if __name__ == "__main__":
    main()
