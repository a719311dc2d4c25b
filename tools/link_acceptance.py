"""The link's acceptance benchmark (issue: no dead band from 0 to 100 ms each way).

    python tools/link_acceptance.py [--delays 0,0.01,...,0.1] [--jitters 0,0.005,0.01]
                                    [--duration 15] [--json]

For every one-way delay D and jitter J, on the simulated bench (fake robot, real byte
protocol, real time):

    gpibot run --duration 15 --log '' --json -q --set sim.faults.delay_s=D \\
        --set sim.faults.jitter_s=J

must start, acknowledge at least 25 frames/s and track with a mean error of 3 mm or less;
and for every D, ``gpibot link check 'fakebot://?delay_ms=D'`` must be ok. Each run takes
its duration in real time (33 runs of 15 s: about 13 minutes). Prints one row per run.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GPIBOT = [sys.executable, "-m", "gpibot.cli"]
MIN_FPS = 25.0
MAX_MEAN_MM = 3.0


def numbers(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def run_once(delay: float, jitter: float, duration: float) -> dict:
    cmd = [*GPIBOT, "run", "--duration", str(duration), "--log", "", "--json", "-q",
           "--set", f"sim.faults.delay_s={delay}", "--set", f"sim.faults.jitter_s={jitter}"]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    row: dict = {"delay_s": delay, "jitter_s": jitter, "exit": run.returncode}
    if not run.stdout.strip():  # did not start: the reason is the last line of stderr
        row.update(ok=False, error=(run.stderr.strip().splitlines() or ["?"])[-1])
        return row
    out = json.loads(run.stdout)
    fps = out["link"]["frames_acked"] / out["duration_s"]
    mean = out["tracking_error_mm"]["mean"]  # None: the run ended before its settle time
    row.update(frames_per_s=fps, mean_mm=math.inf if mean is None else mean,
               command_delay_ms=1e3 * out["gains"]["conditions"].get("command_delay_s", 0.0),
               rtt_p50_ms=out["link"]["rtt_ms"]["p50"],
               capture_to_ack_p50_ms=out["latency_ms"]["p50"],
               robot_timeouts=out["link"]["robot_timeouts"], ended=out["ended"],
               ok=out["ended"].startswith("finished") and fps >= MIN_FPS
               and mean <= MAX_MEAN_MM)
    return row


def check_once(delay: float) -> dict:
    url = f"fakebot://?delay_ms={1000 * delay:g}"
    run = subprocess.run([*GPIBOT, "link", "check", url, "--json"], cwd=ROOT,
                         capture_output=True, text=True, check=False)
    if not run.stdout.strip():
        return {"delay_s": delay, "ok": False, "error": run.stderr.strip()}
    out = json.loads(run.stdout)
    return {"delay_s": delay, "ok": out["ok"], "loop_period_ms": out["loop_period_ms"],
            "one_way_latency_ms": out["one_way_latency_ms"], "rtt_ms": out["rtt_ms"],
            "frames_per_s": out["frames_per_s"], "problems": out["problems"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delays", type=numbers, default=[round(0.01 * k, 2) for k in range(11)])
    parser.add_argument("--jitters", type=numbers, default=[0.0, 0.005, 0.01])
    parser.add_argument("--duration", type=float, default=15.0)
    parser.add_argument("--no-check", action="store_true", help="skip the link checks")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    for jitter in args.jitters:
        for delay in args.delays:
            row = run_once(delay, jitter, args.duration)
            rows.append(row)
            if not args.json:
                print(f"D {delay:5.3f} s  J {jitter:5.3f} s  "
                      + (f"{row['frames_per_s']:5.1f} frames/s  mean {row['mean_mm']:4.2f} mm  "
                         f"rtt p50 {row['rtt_p50_ms']:5.1f} ms  "
                         f"command delay {row['command_delay_ms']:5.1f} ms  "
                         f"capture-to-ack p50 {row['capture_to_ack_p50_ms']:5.1f} ms  "
                         f"{row['ended']}  " if "mean_mm" in row
                         else f"exit {row['exit']}: {row.get('error')}  ")
                      + ("ok" if row["ok"] else "FAIL"), flush=True)
    checks = [] if args.no_check else [check_once(d) for d in args.delays]
    for c in checks:
        if not args.json:
            print(f"link check D {c['delay_s']:5.3f} s: "
                  + (f"loop {c['loop_period_ms']:.1f} ms, latency ~{c['one_way_latency_ms']:.0f}"
                     f" ms, rtt p50 {c['rtt_ms']['p50']:.1f} ms, "
                     f"{c['frames_per_s']:.1f} frames/s " if c.get("rtt_ms") else "")
                  + ("ok" if c["ok"] else f"FAIL {c.get('problems') or c.get('error')}"),
                  flush=True)
    if args.json:
        print(json.dumps({"runs": rows, "checks": checks}, indent=1))
    sys.exit(0 if all(r["ok"] for r in rows + checks) else 1)


if __name__ == "__main__":
    main()
