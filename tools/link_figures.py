"""Measure the link figures quoted in docs/link.md, on the fake robot over a real pty.

    python tools/link_figures.py [--count 500] [--trials 10] [--json] [--robot-args '...']

1. Round trip and frames per second: ``gpibot link check`` against ``gpibot fake-robot
   --pty`` (both as subprocesses, as a user would run them).
2. The longest silence before a stop: a host process drives the robot full speed ahead and
   is killed (SIGKILL); the time from the last frame the robot applied to its first stop
   pulse is measured from the robot's own pulse record. Repeated `--trials` times.
3. The same figures in simulated time (`SimLink`, 1 ms latency), which are exact for the
   timing model and independent of the machine's load.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from gpibot.clock import now
from gpibot.link import protocol as p
from gpibot.link.fakebot import FakeBot
from gpibot.link.ptyserver import PtyServer
from gpibot.link.sim import SimLink

ROOT = Path(__file__).resolve().parents[1]

GPIBOT = [sys.executable, "-m", "gpibot.cli"]


def link_check(count: int, robot_args: list[str]) -> dict:
    robot = subprocess.Popen([*GPIBOT, "fake-robot", "--pty", *robot_args], cwd=ROOT, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        path = robot.stdout.readline().strip()
        run = subprocess.run([*GPIBOT, "link", "check", path, "-n", str(count), "--json"],
                             cwd=ROOT, capture_output=True, text=True, check=False)
        return json.loads(run.stdout)
    finally:
        robot.send_signal(signal.SIGTERM)
        robot.wait(timeout=5)


def silence_once() -> float:
    bot = FakeBot(start=now())
    server = PtyServer(bot)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    host = subprocess.Popen([sys.executable, "-m", "gpibot.testing.watchdog_probe", server.path,
                             "10"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        if host.stdout.readline().strip() != "driving":
            raise RuntimeError("host did not start")
        time.sleep(0.3)
        host.send_signal(signal.SIGKILL)
        host.wait(timeout=5)
        time.sleep(0.8)
    finally:
        host.kill()
        server.stop_event.set()
        thread.join(timeout=5)
        server.close()
    last = bot.applied[-1]
    stop = next(x for x in bot.pulses if x.t > last.t and x.left == p.PULSE_STOP)
    return stop.t - last.t


def simulated() -> dict:
    link = SimLink(FakeBot())
    link.handshake()
    link.core.reset_stats()
    t0 = link.now
    for _ in range(500):
        link.send(850, 650)
        link.advance(link.now + 0.01)
    fps = link.stats.frames_acked / (link.now - t0)
    rtt = link.stats.rtt_ms()
    last = link.bot.applied[-1].t
    link.silent = True
    link.advance(link.now + 1.0)
    stop = next(x.t for x in link.bot.pulses if x.t > last and x.left == p.PULSE_STOP)
    return {"rtt_ms_p50": rtt["p50"], "frames_per_s": fps, "silence_s": stop - last}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=500)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--robot-args", default="",
                        help="extra options for gpibot fake-robot, e.g. '--delay-ms 10'")
    args = parser.parse_args()
    check = link_check(args.count, shlex.split(args.robot_args))
    silences = [silence_once() for _ in range(args.trials)]
    out = {
        "pty": {"rtt_ms": check["rtt_ms"], "frames_per_s": check["frames_per_s"],
                "frames_sent": check["frames_sent"], "frames_acked": check["frames_acked"],
                "frames_lost": check["frames_lost"],
                "silence_s": {"median": statistics.median(silences), "max": max(silences),
                              "min": min(silences), "trials": len(silences)}},
        "simulated": simulated(),
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    pty, sim = out["pty"], out["simulated"]
    print(f"pty: rtt p50 {pty['rtt_ms']['p50']:.1f} ms, p95 {pty['rtt_ms']['p95']:.1f} ms, "
          f"max {pty['rtt_ms']['max']:.1f} ms; {pty['frames_per_s']:.1f} frames/s; "
          f"{pty['frames_acked']}/{pty['frames_sent']} acknowledged")
    s = pty["silence_s"]
    print(f"pty: silence before stop: median {1000 * s['median']:.0f} ms, "
          f"min {1000 * s['min']:.0f} ms, max {1000 * s['max']:.0f} ms ({s['trials']} trials)")
    print(f"simulated: rtt p50 {sim['rtt_ms_p50']:.1f} ms; {sim['frames_per_s']:.1f} frames/s; "
          f"silence before stop {1000 * sim['silence_s']:.0f} ms")


if __name__ == "__main__":
    main()
