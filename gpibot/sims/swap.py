"""A lean group simulation for the safety layer: N robots swap places through the centre.

Each robot is the real `UnicycleController` following a rest-to-rest `Line` to the opposite
point of a circle, the safety layer filters all the controllers' inputs once per frame and
each changed input is given back by `UnicycleController.override`; the robots are pure
unicycles (`gpibot.plants.unicycle`), measured at their centres with Gaussian noise. No
camera, servos or link: the geometry of the barriers is the point (tools/barrier_compare.py,
tests/control/test_barrier_swap.py; the full bench is `gpibot run --robots N --group swap`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from gpibot.clock import now
from gpibot.control.barrier import BarrierConfig, SafetyLayer
from gpibot.control.trajectory import Line
from gpibot.control.unicycle import UnicycleConfig, UnicycleController
from gpibot.plants.unicycle import unicycle_step


@dataclass(frozen=True)
class SwapSetup:
    """The swap: n robots evenly on a circle of radius_m about centre_m (m), each moving to
    the opposite point between t1_s and t2_s (s), simulated for duration_s at frame_s (s);
    noise_m is the measurement's standard deviation (m), goal_m how close to its goal a
    robot counts as there (m), arena_m (x_min, x_max, y_min, y_max) (m)."""

    n: int = 4
    radius_m: float = 0.5
    centre_m: tuple[float, float] = (0.75, 0.75)
    t1_s: float = 1.0
    t2_s: float = 31.0
    duration_s: float = 60.0
    frame_s: float = 1 / 30
    noise_m: float = 0.0005
    goal_m: float = 0.02
    arena_m: tuple[float, float, float, float] = (0.0, 1.5, 0.0, 1.5)
    seed: int = 0


@dataclass(frozen=True)
class SwapRun:
    """What a swap did: min_distance_m, the smallest true centre distance over the run (m);
    reached, robots within goal_m of their goal at the end; time_to_goal_s, from t1_s until
    every robot was within goal_m for good (s; nan if not all reached); solve_s, the safety
    layer's host time on every frame where it solved a QP (s); frames, frames simulated;
    interventions, robot-frames whose input the layer changed; distances (frames,), the
    smallest centre distance per frame (m)."""

    min_distance_m: float
    reached: int
    time_to_goal_s: float
    solve_s: np.ndarray
    frames: int
    interventions: int
    distances: np.ndarray


def swap_lines(setup: SwapSetup) -> list[Line]:
    """The robots' references, robot 1 first: from angle 2 pi k / n to the opposite point."""
    cx, cy = setup.centre_m
    lines = []
    for k in range(setup.n):
        a = 2 * math.pi * k / setup.n
        dx, dy = setup.radius_m * math.cos(a), setup.radius_m * math.sin(a)
        lines.append(Line((cx + dx, cy + dy), (cx - dx, cy - dy), setup.t1_s, setup.t2_s))
    return lines


def run_swap(setup: SwapSetup, safety: BarrierConfig,
             controller: UnicycleConfig | None = None) -> SwapRun:
    """Simulate the swap with the safety layer `safety`; deterministic for a given seed."""
    rng = np.random.default_rng(setup.seed)
    cfg = controller or UnicycleConfig()
    cfg = replace(cfg, conditions=replace(cfg.conditions, frame_interval_s=setup.frame_s))
    lines = swap_lines(setup)
    ctrls = [UnicycleController(cfg, line) for line in lines]
    layer = SafetyLayer(safety, setup.arena_m, cfg.wheel_radius_m, cfg.wheelbase_m,
                        ctrls[0].wheel_limit)
    poses = np.array([line.start_pose() for line in lines])
    goals = np.array([line.end for line in lines])
    frames = round(setup.duration_s / setup.frame_s)
    distances = np.empty(frames)
    at_goal = np.zeros(frames, bool)
    solve: list[float] = []
    interventions = 0
    for k in range(frames):
        t = k * setup.frame_s
        seen = poses[:, :2] + rng.normal(0.0, setup.noise_m, (setup.n, 2))
        cmds = [c.step(t, seen[i], 0.0) for i, c in enumerate(ctrls)]
        wanted = np.array([[c.u1, c.u2] for c in cmds])
        moving = np.array([c.mode == "run" for c in cmds])
        estimated = np.array([[*c.position, ctrl.heading_rad]
                              for c, ctrl in zip(cmds, ctrls, strict=True)])
        t0 = now()
        result = layer.filter(estimated, wanted, moving)
        if result.solved:
            solve.append(now() - t0)
        for i in np.flatnonzero(result.intervened):
            cmds[i] = ctrls[i].override(cmds[i], *result.inputs[i])
        interventions += int(result.intervened.sum())
        distances[k] = _closest(poses[:, :2])
        at_goal[k] = bool((np.hypot(*(poses[:, :2] - goals).T) < setup.goal_m).all())
        poses = unicycle_step(poses, np.array([[c.u1, c.u2] for c in cmds]), setup.frame_s)
    reached = int((np.hypot(*(poses[:, :2] - goals).T) < setup.goal_m).sum())
    return SwapRun(float(distances.min()), reached, _settled(at_goal, setup),
                   np.array(solve), frames, interventions, distances)


def _closest(xy: np.ndarray) -> float:
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    return float(d[np.triu_indices(len(xy), 1)].min())


def _settled(at_goal: np.ndarray, setup: SwapSetup) -> float:
    """Seconds from t1_s until every robot is at its goal for good; nan if never."""
    if not at_goal[-1]:
        return math.nan
    away = np.flatnonzero(~at_goal)
    first = 0 if away.size == 0 else int(away[-1]) + 1
    return first * setup.frame_s - setup.t1_s
