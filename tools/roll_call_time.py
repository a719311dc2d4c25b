"""What the roll call adds to a group's start, in simulated time (docs/group.md).

For each N, the same group session is started twice on the simulated bench in simulated
time (`SimTimeBench`, so the figures do not depend on the machine's load), with
`group.roll_call` true and false, and run for 0.1 s after go; the table gives the
simulated time from the first link to go for both, and their difference. Groups of up
to 4 robots are on phase curves, larger ones on the swap's circle (the phase curves do
not fit 8 in the arena). `--set KEY=VALUE` (repeatable) sets any config key for both,
e.g. the noisy camera:

    python tools/roll_call_time.py --robots 4 8
    python tools/roll_call_time.py --robots 4 8 --set sim.camera_preset=hard
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from gpibot.loop.config import check, load_run_config, with_robots
from gpibot.loop.session import open_bench, references, run_session

SETTINGS = ("sim.calibration=exact", "duration_s=0.1", "log.path=''", "trajectory.kind=circle")


def start_s(n: int, roll_call: bool, settings: Sequence[str] = ()) -> float:
    """Simulated time (s) from the first link to go for `n` robots, with the config keys
    `settings` (KEY=VALUE) on top of the tool's."""
    kind = "phase" if n <= 4 else "swap"
    cfg = check(with_robots(load_run_config(None, (*SETTINGS, f"group.kind={kind}",
                                                   f"group.roll_call={roll_call}",
                                                   *settings)), n),
                "roll_call_time")
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    went: list[float] = []

    def say(message: str) -> None:
        if message.startswith("go:"):
            went.append(bench.now())

    run_session(cfg, bench=bench, say=say)
    return went[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[4, 8])
    parser.add_argument("--set", dest="settings", action="append", default=[],
                        metavar="KEY=VALUE", help="a config key for every run (repeatable)")
    args = parser.parse_args()
    print("| robots | start to go, roll call on | off | added | per robot |")
    print("|---|---|---|---|---|")
    for n in args.robots:
        on, off = start_s(n, True, args.settings), start_s(n, False, args.settings)
        print(f"| {n} | {on:.2f} s | {off:.2f} s | {on - off:.2f} s | "
              f"{(on - off) / n:.2f} s |", flush=True)


if __name__ == "__main__":
    main()
