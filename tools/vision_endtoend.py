"""`gpibot sim boebot --vision` under a camera preset: the Boe-Bot scenario's closed loop,
measured from rendered frames through the real tracker and calibration, in the renderer's
"default" or "hard" camera conditions (`gpibot.vision.render.CAMERA_PRESETS`).

    python tools/vision_endtoend.py [--marker apriltag] [--preset hard] [--seed 0]
                                    [--duration S] [--json]

Prints the share of frames the tracker measured and the controller's tracking error, as
`gpibot sim boebot --vision MARKER --json` does for the default conditions.
"""

from __future__ import annotations

import argparse
import json

from gpibot.sims import boebot as bench
from gpibot.sims.boebot import BoeBotScenario
from gpibot.vision.render import CAMERA_PRESETS
from gpibot.vision.synthetic_calibration import MARKERS, RenderedTracker


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--marker", choices=sorted(MARKERS), default="apriltag")
    parser.add_argument("--preset", choices=sorted(CAMERA_PRESETS), default="hard")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated time (s); default: one loop of the rose after its ramp")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.duration is not None and not args.duration > 0:
        parser.error(f"--duration must be > 0 s, got {args.duration}")
    scenario = bench.with_bench(BoeBotScenario(), duration_s=args.duration)
    eyes = RenderedTracker(scenario.arena_m, args.marker, seed=args.seed, preset=args.preset)
    measured = 0
    calls = 0

    def counted(t, pose):
        nonlocal measured, calls
        z = eyes(t, pose)
        calls += 1
        measured += z is not None
        return z

    run = bench.simulate(scenario, args.seed, counted)
    m = run.metrics()
    report = {"marker": args.marker, "preset": args.preset, "seed": args.seed,
              "frames": calls, "frames_measured": measured,
              "measured_share": measured / calls if calls else None,
              "tracking_error_mm": m["tracking_error_mm"]}
    if args.json:
        print(json.dumps(report, indent=1))
        return
    e = m["tracking_error_mm"]
    print(f"{args.marker} marker, {args.preset} camera, seed {args.seed}: {measured} of {calls} "
          f"frames measured ({measured / calls:.1%}); tracking error mean {e['mean']:.2f} mm, "
          f"rms {e['rms']:.2f} mm, max {e['max']:.2f} mm")


if __name__ == "__main__":
    main()
