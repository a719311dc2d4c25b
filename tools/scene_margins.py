"""Why the simulated bench's scene is as it is: for each `sim.field_of_view_m` and
`sim.marker_size_m` given, the synthetic camera films a robot that follows the whole
reference exactly (the default rose), and the bench's own tracker (`sim_tracker`, the
renderer's exact floor calibration) reads every frame. Prints the marker's side in pixels,
the frames tracked, and how close the marker came to the image edge.

Usage: python tools/scene_margins.py [--fov 1.9 2.05] [--marker 0.08 0.1] [--step 1]

Deterministic (seeded renderer, no clock), so one run is the figure; docs/run.md quotes it.
`--step K` reads every K-th frame of the 30 fps session (faster, coarser).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from gpibot.benchmark.timing import reference_poses
from gpibot.loop.config import RunConfig
from gpibot.loop.simulated_bench import scene_url, sim_tracker
from gpibot.vision.calibration import FloorCalibration
from gpibot.vision.camera import Frame, SimSource
from gpibot.vision.pipeline import VisionMeasurer


def margins(cfg: RunConfig, step: int) -> dict[str, float]:
    """Tracked fraction and nearest approach (px) of the marker to the image edge."""
    camera = SimSource.from_url(scene_url(cfg)).camera
    scene = camera.config
    measurer = VisionMeasurer(FloorCalibration(camera.intrinsics, camera.pose),
                              sim_tracker(cfg, scene.marker, scene.width))
    horizon = cfg.trajectory.build().horizon
    times = np.arange(0.0, horizon, step / cfg.camera.fps)
    poses = reference_poses(cfg, times)
    found, edge, last = 0, np.inf, None
    for k, (t, pose) in enumerate(zip(times, poses, strict=True)):
        shot = camera.render(tuple(pose), float(t), frame_index=k)
        m = measurer.measure(Frame(shot.image, float(t), k, tuple(pose)), predict_xy=last)
        if m.found and m.pixel is not None:
            found += 1
            last = m.xy_m
            u, v = m.pixel
            edge = min(edge, u, v, scene.width - 1 - u, scene.height - 1 - v)
    return {"frames": len(times), "tracked_pct": 100.0 * found / len(times),
            "marker_px": scene.marker.size_m * scene.width / scene.field_of_view_m,
            "nearest_edge_px": float(edge)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fov", type=float, nargs="+", default=[1.9, 2.05])
    ap.add_argument("--marker", type=float, nargs="+", default=[0.08, 0.1])
    ap.add_argument("--step", type=int, default=1)
    args = ap.parse_args()
    base = RunConfig()
    print(f"{'field_of_view_m':>15} {'marker_size_m':>13} {'marker px':>9} {'frames':>6} "
          f"{'tracked %':>9} {'nearest edge px':>15}")
    for fov in args.fov:
        for size in args.marker:
            cfg = replace(base, sim=replace(base.sim, field_of_view_m=fov, marker_size_m=size))
            r = margins(cfg, args.step)
            print(f"{fov:>15g} {size:>13g} {r['marker_px']:>9.1f} {r['frames']:>6d} "
                  f"{r['tracked_pct']:>9.2f} {r['nearest_edge_px']:>15.1f}")


if __name__ == "__main__":
    main()
