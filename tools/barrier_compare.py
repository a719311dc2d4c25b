"""The safety layer's two barrier-certificate methods side by side (docs/group_safety.md).

    python tools/barrier_compare.py [--part swap,lean,solvers] [--robots 4,8] [--json]

- swap: the real session on the simulated bench in SIMULATED time (`gpibot run --robots N
  --group swap --set group.safety.method=M`: N fake robots running the firmware, the
  synthetic camera, one tracker pass, the GPI controllers, the safety layer), 60 s: per
  method, the smallest distance between two robot centres (simulator truth), the robots at
  their goal, the time until the last got there (s after go) and the safety layer's time per
  solve (median, p99; wall time on the session clock).
- lean: the same swap on pure unicycle kinematics with the real controllers
  (`gpibot.sims.swap`, 0.5 mm measurement noise), the same figures; seconds instead of
  minutes.
- solvers: each QP solver on the layer's own problems for N = 2, 4, 8, 16 robots crowded on
  a jittered grid (every pair within reach, moving at random): time per solving frame (the
  layer's filter: building the QP and solving it) as the thread's CPU time (the machine is
  shared: wall time would measure the others), median and p99, and the largest difference
  from quadprog's wheel speeds (rad/s).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from gpibot.config import replace_path
from gpibot.control.barrier import SOLVERS, BarrierConfig, SafetyLayer
from gpibot.sims.swap import SwapSetup, run_swap

METHODS = ("gpibot", "robotarium")
SWAP_S = 60.0
"""Seconds driven after go: the swap's 40 s move from 2 s on, and time for late robots."""


def swap_row(n: int, method: str) -> dict[str, Any]:
    """One session of n robots swapping with the safety layer `method`, simulated time."""
    from gpibot.loop.config import RunConfig, check, with_robots
    from gpibot.loop.session import open_bench, references, run_session

    cfg = RunConfig()
    for item in ("sim.calibration=exact", "log.path=''", "group.kind=swap",
                 f"duration_s={SWAP_S:g}", f"group.safety.method={method}"):
        key, _, value = item.partition("=")
        cfg = replace_path(cfg, key, value)
    cfg = check(with_robots(cfg, n), "barrier_compare")
    t0 = time.perf_counter()
    result = run_session(cfg, bench=open_bench(cfg, references(cfg), simulated_time=True))
    s = result.summary.to_json()
    g = s["group"]
    return {"bench": "session", "robots": n, "method": method,
            "min_distance_m": g["min_distance_m"], "safety_distance_m": g["safety_distance_m"],
            "reached": g["reached"], "time_to_goal_s": g["time_to_goal_s"],
            "interventions": g["interventions"], "solves": g["solves"],
            "solve_ms": {"median": g["solve_ms"]["p50"], "p99": g["solve_ms"]["p99"]},
            "ended": s["ended"], "wall_s": time.perf_counter() - t0}


def lean_row(n: int, method: str, seed: int = 0) -> dict[str, Any]:
    """The swap of n robots on pure unicycles (the group's swap: radius 0.575 m, 40 s from
    2 s), the real controllers, the safety layer `method`."""
    setup = SwapSetup(n=n, radius_m=0.575, t1_s=2.0, t2_s=42.0, duration_s=SWAP_S, seed=seed)
    safety = BarrierConfig(method=method)
    t0 = time.perf_counter()
    run = run_swap(setup, safety)
    return {"bench": "lean", "robots": n, "method": method, "seed": seed,
            "min_distance_m": run.min_distance_m,
            "safety_distance_m": safety.safety_distance_m, "reached": run.reached,
            "time_to_goal_s": None if math.isnan(run.time_to_goal_s) else run.time_to_goal_s,
            "interventions": run.interventions, "solves": int(run.solve_s.size),
            "solve_ms": _ms(run.solve_s), "wall_s": time.perf_counter() - t0}


def solver_rows(ns: Sequence[int], scenes: int = 200, seed: int = 0) -> list[dict[str, Any]]:
    """Each solver on the same crowded scenes, per method and N (module docstring)."""
    R, L, W = 0.033, 0.105, 4.94
    rows = []
    for n in ns:
        side = math.ceil(math.sqrt(n))
        arena = (0.0, 0.4 * side + 0.3, 0.0, 0.4 * side + 0.3)
        rng = np.random.default_rng(seed)
        cases = []
        for _ in range(scenes):
            k = np.arange(n)
            poses = np.column_stack((0.35 + 0.4 * (k % side) + rng.uniform(-0.07, 0.07, n),
                                     0.35 + 0.4 * (k // side) + rng.uniform(-0.07, 0.07, n),
                                     rng.uniform(-math.pi, math.pi, n)))
            wanted = np.column_stack((rng.uniform(-0.05, 0.15, n), rng.uniform(-1, 1, n)))
            cases.append((poses, wanted))
        for method in METHODS:
            reference = None
            for solver in SOLVERS:
                layer = SafetyLayer(BarrierConfig(method=method, solver=solver), arena, R, L,
                                    W)
                out, times = [], []
                for poses, wanted in cases:
                    t0 = time.thread_time()
                    res = layer.filter(poses, wanted, np.ones(n, bool))
                    if res.solved:
                        times.append(time.thread_time() - t0)
                    out.append(res.inputs)
                wheels = np.array([_wheels(u, R, L) for u in out])
                if reference is None:
                    reference = wheels
                rows.append({"robots": n, "method": method, "solver": solver,
                             "solves": len(times), "solve_ms": _ms(np.array(times)),
                             "max_diff_rad_s": float(np.abs(wheels - reference).max())})
    return rows


def _wheels(u: np.ndarray, R: float, L: float) -> np.ndarray:
    return np.column_stack((u[:, 0] - L * u[:, 1] / 2, u[:, 0] + L * u[:, 1] / 2)) / R


def _ms(s: np.ndarray) -> dict[str, float | None]:
    if s.size == 0:
        return {"median": None, "p99": None}
    return {"median": float(np.median(s) * 1e3), "p99": float(np.percentile(s, 99) * 1e3)}


def _fmt(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", default="swap,lean,solvers",
                    help="comma-separated: swap (the session, minutes), lean, solvers")
    ap.add_argument("--robots", default="4,8", help="group sizes of the swaps")
    ap.add_argument("--solver-robots", default="2,4,8,16")
    ap.add_argument("--seeds", type=int, default=1, help="lean: seeds 0..K-1")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    parts = set(args.part.split(","))
    ns = [int(x) for x in args.robots.split(",")]
    out: dict[str, Any] = {"solver": "quadprog (Goldfarb-Idnani dual active set, exact)",
                           "config": {k: v for k, v in BarrierConfig().__dict__.items()}}
    rows: list[dict[str, Any]] = []
    if not args.json:
        print("bench    N  method      min dist (m)  reached  time to goal (s)  solves  "
              "solve median / p99 (ms)", flush=True)

    def done(row: dict[str, Any]) -> None:
        rows.append(row)
        if not args.json:
            r = row
            print(f"{r['bench']:8s} {r['robots']:2d}  {r['method']:10s}  "
                  f"{r['min_distance_m']:12.3f}  {r['reached']:3d}/{r['robots']:<3d}  "
                  f"{_fmt(r['time_to_goal_s'], '16.1f')}  {r['solves']:6d}  "
                  f"{_fmt(r['solve_ms']['median'])} / {_fmt(r['solve_ms']['p99'])}",
                  flush=True)

    if "lean" in parts:
        for n in ns:
            for m in METHODS:
                for s in range(args.seeds):
                    done(lean_row(n, m, s))
    if "swap" in parts:
        for n in ns:
            for m in METHODS:
                done(swap_row(n, m))
    out["swaps"] = rows
    if "solvers" in parts:
        out["solvers"] = solver_rows([int(x) for x in args.solver_robots.split(",")])
    if args.json:
        print(json.dumps(out))
        return
    for r in out.get("solvers", []):
        print(f"solver {r['solver']:8s} N={r['robots']:2d} {r['method']:10s} "
              f"{r['solves']:4d} solves  median {_fmt(r['solve_ms']['median'])} ms  "
              f"p99 {_fmt(r['solve_ms']['p99'])} ms  max diff {r['max_diff_rad_s']:.1e} rad/s")


if __name__ == "__main__":
    main()
