"""What the simulated bench's synthetic camera costs in host time: one 352x288 frame by
`marker_supersample` and by the number of robots filmed, the static floor at 1280x720 by
`supersample` (rendered once per scene), and the "rendered" calibration `gpibot run` does
at start (`sim.calibration`).

Usage: python tools/render_cost.py [--frames N] [--repeats R] [--robots 1,8]

Medians of R repeats (frames: of N frames each) in the bench's own scene (`cfg.sim`);
docs/run.md quotes the figures. A frame's time is this process's CPU time (on a loaded
machine wall time would measure the other processes); the floor's and the calibration's
are wall time: run those on a quiet machine.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from gpibot.clock import now
from gpibot.loop.config import RunConfig
from gpibot.loop.simulated_bench import SimBench, scene_url
from gpibot.vision import render
from gpibot.vision.camera import SimSource


def frame_ms(url: str, frames: int, robots: int = 1) -> float:
    """Median CPU time (ms) to render one frame of `url` with `robots` robots, each with
    its own tag, driving at 0.12 m/s round a circle of 0.5 m about the arena's centre,
    evenly spaced."""
    camera = SimSource.from_url(url).camera
    cx, cy = RunConfig().sim.camera_xy_m

    def poses(t: float) -> list[tuple[float, float, float]]:
        out = []
        for k in range(robots):
            a = 0.24 * t + math.tau * k / robots
            out.append((cx + 0.5 * math.cos(a), cy + 0.5 * math.sin(a), a + math.pi / 2))
        return out

    def render(k: int) -> None:
        first, *others = poses(k / 30)
        camera.render(first, k / 30, frame_index=k, marker_id=0, others=others,
                      other_ids=list(range(1, robots)))

    render(0)  # warm the per-tile ray cache and the noise bank
    times = []
    for k in range(1, frames + 1):
        t0 = time.process_time()
        render(k)
        times.append(time.process_time() - t0)
    return 1e3 * statistics.median(times)


def floor_s(url: str) -> float:
    """Seconds to build the scene, most of it ray-casting its static floor (uncached)."""
    render._FLOORS.clear()
    t0 = now()
    SimSource.from_url(url, width=1280, height=720)
    return now() - t0


def calibration_s(url: str) -> float:
    """Seconds for the start-up calibration from rendered board views."""
    source = SimSource.from_url(url)
    t0 = now()
    SimBench.floor(source, "rendered")
    return now() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--robots", default="1,8",
                        help="robot counts to render at marker_supersample=2 (8: 1 robot)")
    args = parser.parse_args()
    url = scene_url(RunConfig())
    for ss, robots in [*((2, int(n)) for n in args.robots.split(",")), (8, 1)]:
        runs = [frame_ms(f"{url}&marker_supersample={ss}", args.frames, robots)
                for _ in range(args.repeats)]
        print(f"352x288 frame, marker_supersample={ss}, {robots} robot(s): median CPU "
              f"{statistics.median(runs):.1f} ms (runs: {', '.join(f'{r:.1f}' for r in runs)})",
              flush=True)
    for ss in (4, 1):
        runs = [floor_s(f"{url}&supersample={ss}") for _ in range(args.repeats)]
        print(f"1280x720 scene, floor supersample={ss}: median {statistics.median(runs):.2f} s"
              f" (runs: {', '.join(f'{r:.2f}' for r in runs)})")
    runs = [calibration_s(url) for _ in range(args.repeats)]
    print(f"rendered calibration at start: median {statistics.median(runs):.2f} s "
          f"(runs: {', '.join(f'{r:.2f}' for r in runs)})")


if __name__ == "__main__":
    main()
