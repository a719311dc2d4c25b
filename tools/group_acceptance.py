"""The acceptance figures of several robots under one camera (docs/group.md), on the
simulated bench in SIMULATED time (`SimTimeBench`), so that every figure but the host cost
is independent of the machine's load:

    python tools/group_acceptance.py [--only phase,swap,host,methods,realtime] [--json]
        [--realtime-robots 1,4,8] [--realtime-s 20] [--set KEY=VALUE ...]

- phase: 4 robots on phase-shifted curves (`group.kind: phase`, the `circle` base curve):
  each robot's mean tracking error (truth, after settle_s) and the safety layer's
  interventions;
- swap: 4 and 8 robots swapping places (`group.kind: swap` on its default path, round the
  centre), 8 also on
  seeds 1 and 2 and on trimmed servos (`SWAP_RUNS`): the smallest distance between two
  robot centres at any frame (simulator truth) against the safety distance, the robots that
  reached their goal and when the last did (s after go);
- host: the host's cost per frame of the group's per-frame path (`GroupProcessor.process`:
  one tracker pass, N controllers, the safety layer, N sends; for N = 1 `FrameProcessor`,
  what a one-robot session runs) at N = 1, 2, 4, 8 on pre-rendered 30 fps frames of robots
  on straight swap references (`group.swap.path: straight`) as they close in on the centre,
  from 30 % of the move on (the safety layer at work; rendering excluded). Times are the
  control thread's CPU time (`time.thread_time`): on a loaded machine wall time would
  measure the other processes.
  Median and p99 (ms), and the cost per robot over N = 1's;
- methods: the 4-robot swap side by side with `group.safety.method` gpibot and robotarium
  (minimum distance, time to finish, the QP solver's time per solve);
- realtime: N = 1, 4, 8 robots (`--realtime-robots`) for 20 s each (`--realtime-s`) on the
  real-time simulated bench (`SimBench`: the N fake robots running the firmware in the
  interpreter in one child process, the renderer in another, the loop's threads): frames
  processed against the 30 fps the camera offers, skipped by the loop, dropped by the
  camera, the host's time per frame (wall time: it is the loop's, load included) and its
  p50 per robot over N = 1's, the CPU time the session took (the loop's threads: control,
  links, capture, log, other; the robots' process; the renderer's) over its wall time, and
  the load average before and after each run (the figures scale with it). 1 and 4 robots
  drive the phase-shifted circles, 8 swap places (the circles do not fit 8 in the arena).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import psutil

from gpibot.config import replace_path
from gpibot.control.barrier import SafetyLayer
from gpibot.control.unicycle import UnicycleController
from gpibot.loop.config import RunConfig, check, with_robots
from gpibot.loop.group_step import GroupProcessor
from gpibot.loop.metrics import percentiles_ms
from gpibot.loop.session import open_bench, references, run_session
from gpibot.loop.simulated_bench import SimBench, scene_url, sim_tracker
from gpibot.loop.step import FrameProcessor
from gpibot.process import one_blas_thread
from gpibot.vision.camera import Frame, SimSource
from gpibot.vision.group import GroupMeasurer
from gpibot.vision.pipeline import VisionMeasurer

BASE = ("sim.calibration=exact", "log.path=''")


def config(n: int, kind: str, *settings: str) -> RunConfig:
    """The simulated bench with `n` robots in group `kind`, `settings` as --set items."""
    cfg = RunConfig()
    for item in (*BASE, f"group.kind={kind}", *settings):
        key, _, value = item.partition("=")
        cfg = replace_path(cfg, key, value)
    return check(with_robots(cfg, n), "group_acceptance")


def session(cfg: RunConfig, simulated_time: bool = True) -> dict[str, Any]:
    """One session's --json summary, with the wall time it took (s); in real time also the
    CPU time its drive took by thread and by child process (`CpuWatch`, "cpu_s")."""
    t0 = time.perf_counter()
    bench = open_bench(cfg, references(cfg), simulated_time=simulated_time)
    watch = None if simulated_time else CpuWatch(bench)
    try:
        result = run_session(cfg, bench=bench)
    finally:
        cpu = None if watch is None else watch.stop(cfg.duration_s)
    out: dict[str, Any] = result.summary.to_json()
    out["wall_s"] = time.perf_counter() - t0
    if cpu is not None:
        out["cpu_s"] = cpu
    return out


class CpuWatch:
    """The CPU time (s) a real-time session takes: of this process's threads, grouped by
    name, and of the bench's child processes (`SimBench.child_pids`), sampled every
    `period_s` from now until `stop` (a thread or child that ends keeps its last sample;
    threads that are not Python's, BLAS's or OpenCV's workers, are "other")."""

    GROUPS = (("gpibot-link", "links"), ("MainThread", "control"),
              ("gpibot-capture", "capture"), ("gpibot-log", "log"))

    def __init__(self, bench: Any, period_s: float = 0.2) -> None:
        self._bench, self._period_s = bench, period_s
        self._me = psutil.Process()
        self._threads: dict[int, tuple[str, float]] = {}
        self._children: dict[str, float] = {}
        self._base: dict[int, float] = {}
        self._history: list[tuple[float, dict[str, float]]] = []
        self._sample()
        self._base = {tid: cpu for tid, (_, cpu) in self._threads.items()}
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cpu-watch", daemon=True)
        self._thread.start()

    def _group(self, name: str | None) -> str:
        if name is None:
            return "other"
        return next((g for prefix, g in self.GROUPS if name.startswith(prefix)), "other")

    def _sample(self) -> None:
        names = {t.native_id: t.name for t in threading.enumerate()}
        for t in self._me.threads():
            if names.get(t.id) != "cpu-watch":
                self._threads[t.id] = (self._group(names.get(t.id)), t.user_time + t.system_time)
        for role, pid in self._bench.child_pids.items():
            try:
                times = psutil.Process(pid).cpu_times()
            except psutil.Error:  # it has ended: its last sample stands
                continue
            self._children[role] = times.user + times.system
        totals = dict.fromkeys((g for _, g in self.GROUPS), 0.0)
        for tid, (group, cpu) in self._threads.items():
            totals[group] = totals.get(group, 0.0) + cpu - self._base.get(tid, 0.0)
        totals["loop"] = sum(totals.values())
        self._history.append((time.perf_counter(), {**totals, **self._children}))

    def _run(self) -> None:
        while not self._done.wait(self._period_s):
            self._sample()

    def stop(self, window_s: float) -> dict[str, Any]:
        """Stop sampling; the CPU time (s) of the last `window_s` (the drive, if the session
        ended when it did), of the loop's process ("loop", and its thread groups "control",
        "links", "capture", "log", "other") and of each child ("robots", "render"), with
        "window_s", the time they were taken over (s)."""
        self._done.set()
        self._thread.join()
        self._sample()
        t_end, last = self._history[-1]
        t0, first = next(((t, v) for t, v in reversed(self._history) if t <= t_end - window_s),
                         self._history[0])
        return {**{k: v - first.get(k, 0.0) for k, v in last.items()}, "window_s": t_end - t0}


def phase_row() -> dict[str, Any]:
    s = session(config(4, "phase", "trajectory.kind=circle", "duration_s=30"))
    means = [r["tracking_error_mm"]["mean"] for r in s["robots"]]
    return {"robots": 4, "mean_error_mm": means, "worst_mean_mm": max(means),
            "interventions": s["group"]["interventions"],
            "min_distance_m": s["group"]["min_distance_m"], "wall_s": s["wall_s"]}


TRIMMED = ("sim.robot.left.stop_pulse=750", "sim.robot.right.stop_pulse=750")
"""The simulated Boe-Bot's servos trimmed to the servo map's stop pulse: parked robots do not
creep (the default right servo stops at 747.5, configs/bench_sim.yaml)."""

SWAP_RUNS: tuple[tuple[int, tuple[str, ...]], ...] = (
    (4, ()), (8, ()), (8, ("sim.seed=1",)), (8, ("sim.seed=2",)), (8, TRIMMED))
"""The swaps of the acceptance: (robots, settings): 4 and 8 robots, 8 on two more seeds (the
slip noise and the placement) and on trimmed servos."""


def swap_row(n: int, method: str = "gpibot", settings: Sequence[str] = ()) -> dict[str, Any]:
    # 60 s: the references end at 42 s, and a robot the safety layer held back needs longer.
    s = session(config(n, "swap", "duration_s=60", f"group.safety.method={method}", *settings))
    g = s["group"]
    return {"robots": n, "method": method, "settings": list(settings),
            "min_distance_m": g["min_distance_m"],
            "safety_distance_m": g["safety_distance_m"], "reached": g["reached"],
            "time_to_goal_s": g["time_to_goal_s"], "interventions": g["interventions"],
            "solves": g["solves"], "solve_ms": g["solve_ms"], "ended": s["ended"],
            "wall_s": s["wall_s"]}


def _frames(cfg: RunConfig, n_frames: int, t0: float) -> tuple[list[Frame], SimSource]:
    """`n_frames` frames at the camera's rate from `t0` (s) of the robots on their
    references (heading along the reference's velocity), rendered in advance."""
    refs = references(cfg)
    ids = [r.marker_id for r in cfg.robots] or [0]

    def pose(traj: Any, t: float) -> tuple[float, float, float]:
        d = traj.derivatives(t, 1)
        heading = math.atan2(d[1, 1], d[0, 1]) if np.hypot(d[0, 1], d[1, 1]) > 1e-6 else 0.0
        return (float(d[0, 0]), float(d[1, 0]), heading)

    def poses(t: float) -> Any:
        if len(refs) == 1:
            return pose(refs[0], t)
        return [(i, pose(r, t)) for i, r in zip(ids, refs, strict=True)]

    source = SimSource.from_url(scene_url(cfg), width=cfg.camera.width,
                                height=cfg.camera.height, fps=cfg.camera.fps, poses=poses)
    frames = [source.shoot(t0 + k / cfg.camera.fps) for k in range(n_frames)]
    return frames, source


def host_row(n: int, n_frames: int) -> dict[str, Any]:
    # Straight through the centre: on the roundabout's references the layer would be idle.
    cfg = config(n, "swap" if n > 1 else "none", "camera.fps=30", "group.swap.path=straight")
    refs = references(cfg)
    closing = cfg.group.swap.start_s + 0.3 * cfg.group.swap.move_s if n > 1 else 5.0
    frames, source = _frames(cfg, n_frames, closing)
    floor = SimBench.floor(source, "exact")
    tracker = sim_tracker(cfg, source.camera.config.marker, source.size[0])
    sim_t = [0.0]

    def clock() -> float:
        return sim_t[0]

    def send(left: int, right: int, frame: int) -> None:
        """The link takes the command without waiting (its own thread sends it)."""

    processors = [FrameProcessor(VisionMeasurer(floor, tracker) if n == 1 else None,
                                 UnicycleController(cfg.controller, r), send, clock,
                                 quantum=cfg.time_quantum_s, camera_latency_s=0.03,
                                 max_age_s=cfg.camera.max_age_s) for r in refs]
    c = cfg.controller
    group = None if n == 1 else GroupProcessor(
        GroupMeasurer(floor, tracker, [r.marker_id for r in cfg.robots]), processors,
        SafetyLayer(cfg.group.safety, cfg.arena_m, c.wheel_radius_m, c.wheelbase_m,
                    c.wheel_limit()), clock)
    for p in processors:
        p.go(0.0)  # controller time is the references' time
    cost: list[float] = []
    interventions = found = 0
    for f in frames:
        sim_t[0] = f.t + 0.005
        c0 = time.thread_time()
        if group is None:
            found += processors[0].process(f, sim_t[0]).measurement.found
        else:
            g = group.process(f, sim_t[0], [True] * n)
            interventions += int(g.safety.intervened.sum()) if g.safety is not None else 0
            found += sum(m.found for m in g.measurements)
        cost.append(time.thread_time() - c0)
    return {"robots": n, "frames": len(frames), "host_ms": percentiles_ms(cost[5:]),
            "interventions": interventions, "found": found / (n * len(frames))}


REALTIME_KINDS = {1: ("phase", "trajectory.kind=circle"), 4: ("phase", "trajectory.kind=circle"),
                  8: ("swap",)}
"""The group each real-time row drives: the phase-shifted circles fit 1 and 4 robots in the
arena, not 8, which swap places instead."""


def realtime_row(n: int, duration_s: float = 20.0, settings: Sequence[str] = ()
                 ) -> dict[str, Any]:
    """One `n`-robot session of `duration_s` on the real-time simulated bench (`SimBench`),
    `settings` as --set items after the row's own: frames processed against those the
    camera offers, skipped by the loop, dropped by the camera, the host's time per frame
    (p50/p95/p99, ms), the CPU time (s) the session took (`CpuWatch`: the loop's threads
    by group, the robots' and the renderer's processes), and the load average before and
    after."""
    kind, *own = REALTIME_KINDS.get(n, ("swap",))
    cfg = config(n, kind, *own, f"duration_s={duration_s:g}", "camera.latency_s=0.04",
                 *settings)
    load_before = _load()
    s = session(cfg, simulated_time=False)
    return {"robots": n, "group": kind, "duration_s": duration_s, "frames": s["frames"],
            "expected_frames": round(duration_s * cfg.camera.fps),
            "skipped_by_loop": s["skipped_by_loop"], "dropped_by_camera": s["dropped_by_camera"],
            "measured_fps": s["camera"]["measured_fps"], "host_ms": s["host_ms"],
            "robot_process": cfg.sim.robot_process, "render_process": cfg.sim.render_process,
            "cpu_s": s["cpu_s"], "cores": {k: v / s["cpu_s"]["window_s"]
                                           for k, v in s["cpu_s"].items() if k != "window_s"},
            "faults": [r["fault"] for r in s["robots"] if r["fault"]],
            "ended": s["ended"], "wall_s": s["wall_s"], "load_before": load_before,
            "load_after": _load()}


def _load() -> tuple[float, float, float] | None:
    """The load average (1, 5, 15 min), where the platform has one."""
    return os.getloadavg() if hasattr(os, "getloadavg") else None


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="phase,swap,host,methods,realtime",
                    help="comma-separated parts to run")
    ap.add_argument("--host-frames", type=int, default=60, help="frames per N for host")
    ap.add_argument("--realtime-robots", default="1,4,8",
                    help="comma-separated robot counts for realtime")
    ap.add_argument("--realtime-s", type=float, default=20.0,
                    help="seconds each realtime run drives")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting for every realtime run (e.g. sim.robot_process=never)")
    ap.add_argument("--json", action="store_true",
                    help="print one JSON object at the end (default: one line per part)")
    args = ap.parse_args(argv)
    parts = set(args.only.split(","))
    out: dict[str, Any] = {}

    def done(name: str, value: Any) -> None:
        out[name] = value
        if not args.json:
            print(json.dumps({name: value}, default=float), flush=True)

    done("load_average", _load())

    if "phase" in parts:
        done("phase", phase_row())
    if "swap" in parts:
        done("swap", [swap_row(n, settings=extra) for n, extra in SWAP_RUNS])
    if "host" in parts:
        rows = [host_row(n, args.host_frames) for n in (1, 2, 4, 8)]
        one = rows[0]["host_ms"]["p50"]
        for r in rows:
            r["per_robot_over_one"] = r["host_ms"]["p50"] / (r["robots"] * one)
        done("host", rows)
    if "methods" in parts:  # the 4-robot gpibot swap is the swap part's, if it ran
        gpibot = out["swap"][0] if "swap" in out else swap_row(4, "gpibot")
        done("methods", [gpibot, swap_row(4, "robotarium")])
    if "realtime" in parts:
        rows = [realtime_row(int(n), args.realtime_s, args.set)
                for n in args.realtime_robots.split(",")]
        one = next((r["host_ms"]["p50"] for r in rows if r["robots"] == 1), None)
        for r in rows:
            r["per_robot_over_one"] = None if one is None else \
                r["host_ms"]["p50"] / (r["robots"] * one)
        done("realtime", rows)
    if args.json:
        print(json.dumps(out, default=float))

if __name__ == "__main__":
    with one_blas_thread():  # as every gpibot command runs (and its child processes)
        main()
