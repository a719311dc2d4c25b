"""The link's acceptance benchmark: no dead band from 0 to 100 ms each way, in real or in
simulated time.

    python tools/link_acceptance.py [--time real|simulated] [--delays 0,0.01,...,0.1]
                                    [--jitters 0,0.005,0.01] [--duration 15]
                                    [--unpredicted] [--no-check] [--json]

For every one-way delay D and jitter J, `gpibot run`'s session runs on the simulated bench
(fake robot, real byte protocol) with ``sim.faults.delay_s`` D and ``sim.faults.jitter_s``
J. It must start, acknowledge at least 25 frames/s and track with a mean error of 3 mm or
less; and, in real time, ``gpibot link check 'fakebot://?delay_ms=D'`` must be ok for every
D. With ``--time real`` (the default) each run takes its duration in real time (33 runs of
15 s: about 13 minutes), and on a loaded machine its frames stall and its figures move with
the load; with ``--time simulated`` the same session runs in simulated time
(`gpibot.loop.simulated_bench.SimTimeBench`), so the figures do not depend on the machine.
The start sequence measures what it measures in real time: the round trip p50 and the
Stamp's loop period, hence the command delay (`gpibot.link.check.command_delay_s`).
``--unpredicted`` also drives each (D, J) on the same seed without the command delay's
prediction (``controller.predict_latency: false``) and prints its mean error beside (or that
the run refused the reference before go: with no prediction the latency the gains must
allow can leave no gains that follow it). Prints one row per run; exits 1 if any fails.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

from gpibot.control.trajectory import TrajectoryError
from gpibot.loop.config import load_run_config
from gpibot.loop.session import open_bench, run_session

ROOT = Path(__file__).resolve().parents[1]
GPIBOT = [sys.executable, "-m", "gpibot.cli"]
MIN_FPS = 25.0
MAX_MEAN_MM = 3.0


def numbers(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def run_once(delay: float, jitter: float, duration: float, simulated: bool,
             predict: bool = True) -> dict[str, Any]:
    """One session with link delay `delay` and jitter `jitter` (s): its figures and verdict."""
    cfg = load_run_config(None, (f"sim.faults.delay_s={delay}", f"sim.faults.jitter_s={jitter}",
                                 f"duration_s={duration}", "log.path=''",
                                 f"controller.predict_latency={str(predict).lower()}"))
    result = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(),
                                               simulated_time=simulated), say=lambda _: None)
    out = result.summary.to_json()
    fps = out["link"]["frames_acked"] / out["duration_s"] if out["duration_s"] else 0.0
    mean = out["tracking_error_mm"]["mean"]  # None: the run ended before its settle time
    conditions = out["gains"].get("conditions", {})
    return {"delay_s": delay, "jitter_s": jitter, "frames_per_s": fps,
            "mean_mm": math.inf if mean is None else mean,
            "command_delay_ms": 1e3 * (conditions.get("command_delay_s") or 0.0),
            "rtt_p50_ms": out["link"]["rtt_ms"]["p50"],
            "capture_to_ack_p50_ms": out["latency_ms"]["p50"],
            "robot_timeouts": out["link"]["robot_timeouts"], "ended": out["ended"],
            "ok": out["ended"].startswith("finished") and fps >= MIN_FPS
            and mean is not None and mean <= MAX_MEAN_MM}


def check_once(delay: float) -> dict[str, Any]:
    """`gpibot link check` against a fake robot whose link is `delay` (s) each way."""
    url = f"fakebot://?delay_ms={1000 * delay:g}"
    run = subprocess.run([*GPIBOT, "link", "check", url, "--json"], cwd=ROOT,
                         capture_output=True, text=True, check=False)
    if not run.stdout.strip():
        return {"delay_s": delay, "ok": False, "error": run.stderr.strip()}
    out = json.loads(run.stdout)
    return {"delay_s": delay, "ok": out["ok"], "loop_period_ms": out["loop_period_ms"],
            "one_way_latency_ms": out["one_way_latency_ms"], "rtt_ms": out["rtt_ms"],
            "frames_per_s": out["frames_per_s"], "problems": out["problems"]}


def _describe(row: dict[str, Any]) -> str:
    text = (f"D {row['delay_s']:5.3f} s  J {row['jitter_s']:5.3f} s  "
            f"{row['frames_per_s']:5.1f} frames/s  mean {row['mean_mm']:4.2f} mm  ")
    if "unpredicted_refused" in row:
        text += "(unpredicted: refused before go, the reference too fast for its gains)  "
    elif "unpredicted_mm" in row:
        text += f"(unpredicted {row['unpredicted_mm']:4.2f} mm)  "
    return (text + f"rtt p50 {row['rtt_p50_ms'] or 0:5.1f} ms  command delay "
            f"{row['command_delay_ms']:5.1f} ms  capture-to-ack p50 "
            f"{row['capture_to_ack_p50_ms'] or 0:5.1f} ms  {row['ended']}  "
            + ("ok" if row["ok"] else "FAIL"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time", choices=("real", "simulated"), default="real")
    parser.add_argument("--delays", type=numbers, default=[round(0.01 * k, 2) for k in range(11)])
    parser.add_argument("--jitters", type=numbers, default=[0.0, 0.005, 0.01])
    parser.add_argument("--duration", type=float, default=15.0)
    parser.add_argument("--unpredicted", action="store_true",
                        help="also run each without the command delay's prediction")
    parser.add_argument("--no-check", action="store_true", help="skip the link checks")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    simulated = args.time == "simulated"
    rows = []
    for jitter in args.jitters:
        for delay in args.delays:
            row = run_once(delay, jitter, args.duration, simulated)
            if args.unpredicted:
                try:
                    row["unpredicted_mm"] = run_once(delay, jitter, args.duration, simulated,
                                                     predict=False)["mean_mm"]
                except TrajectoryError as exc:  # the gains that fit cannot follow the rose
                    row["unpredicted_mm"], row["unpredicted_refused"] = None, str(exc)
            rows.append(row)
            if not args.json:
                print(_describe(row), flush=True)
    checks = [] if args.no_check or simulated else [check_once(d) for d in args.delays]
    for c in checks:
        if not args.json:
            print(f"link check D {c['delay_s']:5.3f} s: "
                  + (f"loop {c['loop_period_ms']:.1f} ms, latency ~{c['one_way_latency_ms']:.0f}"
                     f" ms, rtt p50 {c['rtt_ms']['p50']:.1f} ms, "
                     f"{c['frames_per_s']:.1f} frames/s " if c.get("rtt_ms") else "")
                  + ("ok" if c["ok"] else f"FAIL {c.get('problems') or c.get('error')}"),
                  flush=True)
    if args.json:
        print(json.dumps({"time": args.time, "runs": rows, "checks": checks}, indent=1))
    sys.exit(0 if all(r["ok"] for r in rows + checks) else 1)


if __name__ == "__main__":
    main()
