"""The start sequence's robot step on untrimmed robots: its latency against the truth.

    python tools/latency_step_sweep.py [--robots] [--stops 740,745,750,755,760]
                                       [--set camera.fps=15 ...]

Runs the start sequence of `gpibot run` (``camera.latency_s: auto``, 0.2 s of loop after it)
on the simulated bench in simulated time, on the NOMINAL servo tables, and prints for each
robot its stop pulses (units), the true camera latency (`sim.frame_delay_s`, ms) and what
the step measured (ms), or the line that refused it. With `--robots`, the 16 hidden robots of
`tools/calibration_benchmark.py --robots 8 --edges --seed 13` (each with its own lags, top
speeds and wheel radii); else the simulator's robot with every pair of `--stops` as its
(left, right) stop pulses. Ends with the largest error over the robots measured.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from calibration_benchmark import robots

from gpibot.errors import GpibotError
from gpibot.loop.config import load_run_config
from gpibot.loop.session import open_bench, run_session
from gpibot.plants.boebot import BoeBotParams


def measure(robot: BoeBotParams, seed: int, overrides: tuple[str, ...]) -> tuple[float, str]:
    """The true latency (s) and what the step said: the measured latency (ms) or its
    refusal."""
    cfg = load_run_config(None, ("duration_s=0.2", "settle_s=0.1", "camera.latency_s=auto",
                                 "log.path=''", "safety.max_still_motion_m=0.05", *overrides))
    cfg = replace(cfg, sim=replace(cfg.sim, robot=robot, seed=seed))
    try:
        result = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(),
                                                    simulated_time=True))
    except GpibotError as exc:
        return cfg.sim.frame_delay_s, str(exc)
    measured = result.summary.camera.latency_s
    return cfg.sim.frame_delay_s, "none" if measured is None else f"{1e3 * measured:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", action="store_true",
                    help="the calibration benchmark's 16 robots instead of a stop grid")
    ap.add_argument("--stops", default="740,745,750,755,760",
                    help="stop pulses (units) for each wheel of the simulator's robot")
    ap.add_argument("--set", action="append", default=[], dest="overrides",
                    help="a gpibot run override, e.g. camera.fps=15 (repeatable)")
    args = ap.parse_args()
    if args.robots:
        cases = list(enumerate(robots(13, 8, True)))
    else:
        base = load_run_config(None, ()).sim.robot
        stops = [float(x) for x in args.stops.split(",")]
        cases = list(enumerate(replace(base, left=replace(base.left, stop_pulse=left),
                                       right=replace(base.right, stop_pulse=right))
                               for left in stops for right in stops))
    worst = 0.0
    print("robot  stop L  stop R  true ms  measured ms")
    for k, robot in cases:
        true_s, said = measure(robot, k, tuple(args.overrides))
        if said.isdigit():
            worst = max(worst, abs(float(said) - 1e3 * true_s))
        print(f"{k:5d}  {robot.left.stop_pulse:6.1f}  {robot.right.stop_pulse:6.1f}  "
              f"{1e3 * true_s:7.0f}  {said}", flush=True)
    print(f"largest error {worst:.0f} ms over the robots measured")


if __name__ == "__main__":
    main()
