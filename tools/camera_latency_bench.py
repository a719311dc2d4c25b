"""The camera latency's acceptance on the simulated bench: measured by the robot step, not
told.

    python tools/camera_latency_bench.py [--delays 0.08,0.12,0.16] [--duration 20]
                                         [--seeds 1] [--time real|simulated] [--json]

For each `sim.frame_delay_s` D (the simulated webcam's delay from exposure to arrival, which
the loop is not told: frames are stamped on arrival), `gpibot run` on the simulated bench is
run three times on the same seed: with ``camera.latency_s: auto`` (the robot step of the
start sequence measures it), told the true value D, and told 0 (the behaviour before the
measurement existed). Prints, per D, the latency the step measured with its spread, the
true median age of the frames at their stamps, and the mean tracking error (mm, truth
against the reference after `settle_s`) of the three runs. `gpibot run` runs in real time:
on a loaded machine the figures move with the load.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from gpibot.loop.config import load_run_config
from gpibot.loop.session import open_bench, run_session


def numbers(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def one_run(delay: float, told: str, duration: float, seed: int,
            simulated_time: bool) -> dict[str, Any]:
    """The --json summary of one `gpibot run` with frame delay `delay` (s) and camera.latency_s
    `told` ("auto" or a number), in real or simulated time."""
    cfg = load_run_config(None, (f"sim.frame_delay_s={delay}", f"camera.latency_s={told}",
                                 f"duration_s={duration}", f"sim.seed={seed}", "log.path=''"))
    bench = (open_bench(cfg, cfg.trajectory.build(), simulated_time=True)
             if simulated_time else None)
    return run_session(cfg, bench=bench).summary.to_json()


def ms(value: float | None, digits: int = 1) -> str:
    """`value` (s) in ms, or "--" for a figure the run did not reach."""
    return "--" if value is None else f"{1e3 * value:.{digits}f} ms"


def mm(value: float | None) -> str:
    """`value` (mm), or "--"."""
    return "--" if value is None else f"{value:.2f} mm"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delays", type=numbers, default=[0.08, 0.12, 0.16])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--time", choices=("real", "simulated"), default="real")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    for delay in args.delays:
        for seed in range(args.seeds):
            runs = {told: one_run(delay, told, args.duration, seed, args.time == "simulated")
                    for told in ("auto", repr(delay), "0")}
            cam = runs["auto"]["camera"]
            rows.append({
                "frame_delay_s": delay, "seed": seed,
                "measured_s": cam["latency_s"], "spread_s": cam["latency_spread_s"],
                "true_age_s": cam["true_latency_s"],
                "error_mm": {k: r["tracking_error_mm"]["mean"] for k, r in runs.items()},
                "stale": {k: r["camera"]["stale_frames"] for k, r in runs.items()},
                "ended": {k: r["ended"] for k, r in runs.items()},
            })
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| delay D | measured (spread) | true age | error auto | told D | told 0 | "
          "auto / told D |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        e = r["error_mm"]
        told = e[repr(r["frame_delay_s"])]
        ratio = f"{e['auto'] / told:.3f}" if e["auto"] and told else "--"
        print(f"| {ms(r['frame_delay_s'], 0)} | {ms(r['measured_s'])} "
              f"({ms(r['spread_s'])}) | {ms(r['true_age_s'])} | {mm(e['auto'])} | "
              f"{mm(told)} | {mm(e['0'])} | {ratio} |")
    for r in rows:
        for told, ended in r["ended"].items():
            if not ended.startswith("finished"):
                print(f"note: D {ms(r['frame_delay_s'], 0)}, told {told}: {ended}")


if __name__ == "__main__":
    main()
