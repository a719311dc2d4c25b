"""Mean tracking error of the Boe-Bot loop against frame rate and latency (docs/boebot.md).

    python tools/boebot_table.py                       # the default design, one full rose
    python tools/boebot_table.py --paper               # the paper's structure
    python tools/boebot_table.py --paper --noise-px 0.2 --set controller.min_speed_m_s=0.03

Each cell is one seeded `gpibot sim boebot` run (same seed in every cell) and shows the mean
error after the settling time in mm; "!" marks a run that was not bounded (it left 25 cm of
the reference and was stopped). The roughness table (--roughness) shows the mean frame-to-frame
change of the wheel commands in rad/s.
"""

from __future__ import annotations

import argparse
import itertools
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

from threadpoolctl import threadpool_limits

from gpibot import config
from gpibot.control.unicycle import paper_design
from gpibot.sims.boebot import BoeBotScenario, simulate, with_bench

FPS = (10.0, 15.0, 30.0)
LATENCY_S = (0.0, 0.05, 0.10, 0.15)


def cell(args: tuple[BoeBotScenario, int]) -> dict:
    scenario, seed = args
    with threadpool_limits(limits=1):
        return simulate(scenario, seed).metrics()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paper", action="store_true", help="the paper's structure (--paper)")
    ap.add_argument("--noise-px", type=float, help="pixel noise (default: the config's)")
    ap.add_argument("--duration", type=float, help="simulated time per cell (s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="scenario override, as for gpibot sim boebot")
    ap.add_argument("--roughness", action="store_true", help="also print the roughness table")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    a = ap.parse_args()
    base = BoeBotScenario()
    for item in a.overrides:
        key, _, value = item.partition("=")
        base = config.replace_path(base, key.strip(), value.strip())
    if a.paper:
        base = replace(base, controller=paper_design(base.controller))
    cells = list(itertools.product(FPS, LATENCY_S))
    jobs = [(with_bench(base, fps, lat, a.noise_px, a.duration), a.seed) for fps, lat in cells]
    with ProcessPoolExecutor(a.jobs) as pool:
        results = dict(zip(cells, pool.map(cell, jobs), strict=True))
    noise = base.camera.noise_px if a.noise_px is None else a.noise_px
    print(f"design: {'paper' if a.paper else 'default'}, noise {noise:g} px, seed {a.seed}"
          + (f", overrides: {' '.join(a.overrides)}" if a.overrides else ""))
    tables = [("mean error (mm)", lambda m: f"{m['tracking_error_mm']['mean']:.2f}")]
    if a.roughness:
        tables.append(("roughness (rad/s per frame)", lambda m: f"{m['control_roughness']:.3f}"))
    for title, fmt in tables:
        print(f"\n| {title} | " + " | ".join(f"{1e3 * lat:g} ms" for lat in LATENCY_S) + " |")
        print("|---|" + "---:|" * len(LATENCY_S))
        for fps in FPS:
            row = [fmt(results[fps, lat]) + ("" if results[fps, lat]["bounded"] else " !")
                   for lat in LATENCY_S]
            print(f"| {fps:g} fps | " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
