"""References for a group of robots under one camera, and the check that they start apart.

Three kinds (the `group` section of a run configuration, `group.kind`):

- ``phase``: each robot on its own copy of the base curve (the `trajectory` section), scaled
  into its own cell of the arena (a grid of ``ceil(sqrt(N))`` columns, robot 1 bottom left,
  row by row), robot k started (k - 1) / N of a loop further along its curve. Two curves in
  neighbouring cells stay `phase.spacing_m` apart, so that the safety layer need never act.
- ``formation``: robot k at a fixed offset from a virtual centre that moves on the base curve;
  the offsets put the robots on a regular polygon with neighbours `formation.spacing_m`
  apart, and the base curve is scaled down about its centre (never up) until the whole
  formation stays in the arena.
- ``swap``: the robots evenly on a circle about the arena's centre, each moving rest to rest
  to the opposite point, all on the same schedule. `swap.path` roundabout (the default):
  each goes half-way round the centre counter-clockwise, dipping to `swap.inner_radius_m`
  at mid-move, so that all bend to the same side and, on schedule, stay rotations of one
  another; straight: each on the line through the centre, all reaching it at the same
  moment, for the safety layer to resolve.

Every reference is an ordinary `Trajectory` (a `HarmonicCurve`, a `Line` or a
`Roundabout`), so the feasibility check, the controller and replay treat it as a single
robot's. Positions in m, times in s, the arena ``(x_min, x_max, y_min, y_max)`` in m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.distance import pdist

from gpibot.config import bounds
from gpibot.control.barrier import BarrierConfig
from gpibot.control.trajectory import (
    Feasibility,
    HarmonicCurve,
    Limits,
    Line,
    Roundabout,
    Trajectory,
    TrajectoryError,
    check_feasible,
)
from gpibot.control.trajectory_config import TrajectoryConfig
from gpibot.errors import GpibotError

GROUP_KINDS = ("none", "phase", "formation", "swap")
ON_FAULT = ("hold", "stop-all")
SWAP_PATHS = ("roundabout", "straight")

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class PhaseConfig:
    """Each robot on its own curve, in its own cell of the arena (m)."""

    spacing_m: float | None = field(default=None, metadata=bounds(
        gt=0, doc="smallest gap between the curves of two neighbouring cells (m); each curve "
                  "keeps half of it from its cell's sides; null: the group's clearance"))


@dataclass(frozen=True)
class FormationConfig:
    """A regular polygon of robots about a virtual centre moving on the base curve (m)."""

    spacing_m: float | None = field(default=None, metadata=bounds(
        gt=0, doc="distance between neighbouring robots of the polygon (m); null: the "
                  "group's clearance"))


@dataclass(frozen=True)
class SwapConfig:
    """Robots on a circle exchanging places with the opposite one (m, s)."""

    radius_m: float | None = field(default=None, metadata=bounds(
        gt=0, doc="radius of the circle about the arena's centre (m); null: the largest "
                  "that keeps the group's edge margin from the arena's edge"))
    start_s: float = field(default=2.0, metadata=bounds(
        ge=0, doc="time at which every robot leaves its place (s)"))
    move_s: float = field(default=40.0, metadata=bounds(
        gt=0, doc="time each rest-to-rest move to the opposite point takes (s)"))
    path: str = field(default="roundabout", metadata=bounds(
        choices=SWAP_PATHS,
        doc="roundabout: each robot goes half-way round the centre counter-clockwise, "
            "passing it at inner_radius_m, so that all give way to the same side; "
            "straight: each robot through the centre, all meeting there at once"))
    inner_radius_m: float | None = field(default=None, metadata=bounds(
        gt=0, doc="roundabout: closest a robot's path comes to the centre, at mid-move (m); "
                  "null: the smallest at which neighbours on schedule stay the safety "
                  "layer's pair distance (safety distance plus two projection distances) "
                  "apart (one robot: as if two), at most radius_m"))


@dataclass(frozen=True)
class GroupConfig:
    """How N robots share the arena: their references and what a fault does to the others."""

    kind: str = field(default="none", metadata=bounds(
        choices=GROUP_KINDS,
        doc="none: every robot on the trajectory section's reference (or its own); phase, "
            "formation, swap: the group references (docs/group_references.md)"))
    edge_margin_m: float | None = field(default=None, metadata=bounds(
        ge=0, doc="room every group reference keeps from the arena's edge (m); null: the "
                  "safety layer's edge distance plus its projection distance"))
    phase: PhaseConfig = field(default_factory=PhaseConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    swap: SwapConfig = field(default_factory=SwapConfig)
    safety: BarrierConfig = field(default_factory=BarrierConfig)
    on_fault: str = field(default="hold", metadata=bounds(
        choices=ON_FAULT,
        doc="hold: a robot that faults stops and the others keep clear of it; stop-all: "
            "every robot stops"))
    roll_call: bool = field(default=True, metadata=bounds(
        doc="before go, each port turns its robot a few degrees and back, and the camera "
            "must see that robot's tag turn and no other: crossed cables or tags are found "
            "before anything drives (docs/group.md); false: skip it (saves about 0.75 s "
            "a robot)"))

    @property
    def clearance_m(self) -> float:
        """The default spacing of phase curves and formation robots (m): safety distance
        plus four projection distances. Two robot centres this far apart keep their barrier
        points (each within one projection distance of its centre) beyond the pair
        barrier's distance (safety distance plus two projection distances), whatever their
        headings, so the safety layer has nothing to do between them."""
        s = self.safety
        return s.safety_distance_m + 4 * s.projection_distance_m

    @property
    def edge_m(self) -> float:
        """The edge margin in force (m): `edge_margin_m`, or the safety layer's edge
        distance plus its projection distance, so that a reference turning along the edge
        does not make the edge barrier brake."""
        if self.edge_margin_m is not None:
            return self.edge_margin_m
        return self.safety.edge_m + self.safety.projection_distance_m


def group_trajectories(config: GroupConfig, base: TrajectoryConfig, n: int,
                       arena_m: Box, own: Sequence[TrajectoryConfig | None] = ()
                       ) -> list[Trajectory]:
    """N references, robot 1 first, as `config.kind` says (kind ``none``: N times the base).

    `own[k]`, where given and not None, is robot k + 1's own reference (`robots[k].trajectory`)
    in place of its group reference. Raises `GpibotError` naming the key when the group cannot
    be laid out in the arena (a line cannot be phase-shifted, a formation or swap circle too
    large for the arena).
    """
    if n < 1:
        raise GpibotError(f"group: needs at least one robot, got {n}")
    if len(own) > n:
        raise GpibotError(f"group: {len(own)} robots' own references for {n} robots")
    if config.kind == "none":
        refs = [base.build() for _ in range(n)]
    elif config.kind == "swap":
        refs = _swap(config, n, arena_m)
    elif config.kind == "phase":
        refs = _phase(config, base.build(), n, arena_m)
    else:
        refs = _formation(config, base.build(), n, arena_m)
    return [r if mine is None else mine.build()
            for r, mine in zip(refs, [*own, *[None] * (n - len(own))], strict=True)]


def check_references(config: GroupConfig, trajectories: Sequence[Trajectory],
                     limits: Sequence[Limits], names: Sequence[str]) -> list[Feasibility]:
    """`check_feasible` for each robot's reference with its own limits (its controller's
    wheels and the arena); the error names the robot (``robot 2 (marker 7): trajectory
    ...``) and, for a group reference scaled to fit, how to give it room. Returns each
    robot's `Feasibility`, robot 1 first."""
    if not len(trajectories) == len(limits) == len(names):
        raise GpibotError(f"group: {len(trajectories)} references, {len(limits)} limits and "
                          f"{len(names)} names: expected one of each per robot")
    out = []
    for traj, lim, name in zip(trajectories, limits, names, strict=True):
        try:
            out.append(check_feasible(traj, lim))
        except TrajectoryError as exc:
            raise TrajectoryError(f"{name}: {exc}{_ROOM_HINTS.get(config.kind, '')}") from None
    return out


_ROOM_HINTS = {
    "phase": "; each robot's curve is the base curve scaled into its own cell: fewer robots, "
             "a smaller group.phase.spacing_m or a larger arena give it room",
    "formation": "; the formation's curve is the base curve scaled to keep the formation in "
                 "the arena: a smaller group.formation.spacing_m or a larger arena give it "
                 "room",
    "swap": "; a longer group.swap.move_s, a smaller group.swap.radius_m or (roundabout) a "
            "smaller group.swap.inner_radius_m is slower",
}
"""How to make a group reference that the feasibility check refused fit, by kind."""


def check_separation(starts: Sequence[tuple[float, float]], safety_distance_m: float,
                     names: Sequence[str]) -> None:
    """Raise `GpibotError` naming both robots of the closest pair when two start positions
    (x, y in m, robot 1 first) are closer than `safety_distance_m` (m, centre to centre):
    no safety layer can keep such references apart, not even at rest. `names` are the
    robots as the user knows them (``robot 2 (marker 7)``)."""
    if len(starts) != len(names):
        raise GpibotError(f"group: {len(starts)} start positions for {len(names)} robots")
    if len(starts) < 2:
        return
    d = pdist(np.asarray(starts, dtype=float))
    k = int(np.argmin(d))
    if d[k] >= safety_distance_m:
        return
    i, j = _pair(k, len(starts))
    raise GpibotError(
        f"{names[i]} and {names[j]} start {d[k]:.3f} m apart, closer than "
        f"group.safety.safety_distance_m {safety_distance_m:g} m: give them references that "
        f"start further apart (a larger spacing, fewer robots or a larger arena)")


def _pair(k: int, n: int) -> tuple[int, int]:
    """The indices (i, j), i < j, of entry k of a condensed distance matrix of n points."""
    i, j = np.triu_indices(n, 1)
    return int(i[k]), int(j[k])


def _path_box(traj: Trajectory) -> Box:
    """(x_min, x_max, y_min, y_max) of the path over the feasibility horizon (m)."""
    t = np.linspace(0.0, traj.horizon, 4001)
    pos = traj.derivatives(t, 0)[..., 0]
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _fit_scale(path: Box, centre: tuple[float, float], offsets: Box, room: Box,
               margin: float, what: str) -> float:
    """The largest scale (at most 1) of a path about the centre of its box, placed at
    `centre`, such that the path plus `offsets` (the formation's extent about the centre)
    keeps `margin` inside `room`. Raises `GpibotError` (`what` names the keys) when even a
    point does not fit."""
    scale = 1.0
    for axis in (0, 1):
        lo, hi = path[2 * axis], path[2 * axis + 1]
        r0, r1 = room[2 * axis] + margin, room[2 * axis + 1] - margin
        c = centre[axis]
        free = min(c + offsets[2 * axis] - r0, r1 - c - offsets[2 * axis + 1])
        if free < 0:
            raise GpibotError(f"{what}: the robots do not fit in the arena even at rest")
        half = (hi - lo) / 2
        if half > 0:
            scale = min(scale, free / half)
    return scale


def _moved(traj: Trajectory, scale: float, centre: tuple[float, float],
           turns: float = 0.0) -> Trajectory:
    """`traj` scaled by `scale` about the centre of its path's box, that point moved to
    `centre` (m), and (a closed curve) started `turns` of a loop further along its path."""
    box = _path_box(traj)
    mid = ((box[0] + box[1]) / 2, (box[2] + box[3]) / 2)
    if isinstance(traj, HarmonicCurve):
        shift = turns * traj.period * traj.omega  # the loop's phase span (rad) times turns
        terms = tuple(replace(h, amplitude=h.amplitude * scale, phase=h.phase + h.k * shift)
                      for h in traj.terms)
        # The box's centre need not be the curve's own centre: move the latter with it.
        own = (centre[0] + scale * (traj.centre[0] - mid[0]),
               centre[1] + scale * (traj.centre[1] - mid[1]))
        return HarmonicCurve(traj.name, terms, own, traj.omega, traj.period * traj.omega,
                             traj.start_s, traj.ramp_s)
    if isinstance(traj, Line):
        def place(p: tuple[float, float]) -> tuple[float, float]:
            return (centre[0] + scale * (p[0] - mid[0]), centre[1] + scale * (p[1] - mid[1]))
        return Line(place(traj.start), place(traj.end), traj.t1, traj.t2)
    raise GpibotError(f"group: cannot place a {type(traj).__name__} reference")


def _phase(config: GroupConfig, curve: Trajectory, n: int, arena: Box) -> list[Trajectory]:
    if not isinstance(curve, HarmonicCurve):
        raise GpibotError(f"group.kind phase: needs a closed curve to shift along "
                          f"(trajectory.kind rose, lemniscate or circle), got {curve.name}")
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    w, h = (arena[1] - arena[0]) / cols, (arena[3] - arena[2]) / rows
    spacing = config.phase.spacing_m or config.clearance_m
    margin = max(spacing / 2, config.edge_m)
    path = _path_box(curve)
    cell = (0.0, w, 0.0, h)
    scale = _fit_scale(path, (w / 2, h / 2), (0.0, 0.0, 0.0, 0.0), cell, margin,
                       "group.phase.spacing_m, group.edge_margin_m")
    out = []
    for k in range(n):
        row, col = divmod(k, cols)
        centre = (arena[0] + (col + 0.5) * w, arena[2] + (row + 0.5) * h)
        out.append(_moved(curve, scale, centre, k / n))
    return out


def _polygon(n: int, spacing: float) -> np.ndarray:
    """Offsets (n, 2) in m of a regular n-gon with neighbours `spacing` apart, robot 1 on
    the +x axis, counter-clockwise; one robot: no offset."""
    if n == 1:
        return np.zeros((1, 2))
    radius = spacing / (2 * math.sin(math.pi / n))
    angle = 2 * np.pi * np.arange(n) / n
    return radius * np.stack((np.cos(angle), np.sin(angle)), axis=1)


def _formation(config: GroupConfig, curve: Trajectory, n: int,
               arena: Box) -> list[Trajectory]:
    offsets = _polygon(n, config.formation.spacing_m or config.clearance_m)
    path = _path_box(curve)
    centre = ((path[0] + path[1]) / 2, (path[2] + path[3]) / 2)
    extent = (float(offsets[:, 0].min()), float(offsets[:, 0].max()),
              float(offsets[:, 1].min()), float(offsets[:, 1].max()))
    scale = _fit_scale(path, centre, extent, arena, config.edge_m,
                       "group.formation.spacing_m, group.edge_margin_m")
    return [_moved(curve, scale, (centre[0] + dx, centre[1] + dy)) for dx, dy in offsets]


def _swap(config: GroupConfig, n: int, arena: Box) -> list[Trajectory]:
    s = config.swap
    cx, cy = (arena[0] + arena[1]) / 2, (arena[2] + arena[3]) / 2
    largest = min(arena[1] - arena[0], arena[3] - arena[2]) / 2 - config.edge_m
    radius = largest if s.radius_m is None else s.radius_m
    if radius <= 0 or radius > largest + 1e-12:
        raise GpibotError(f"group.swap.radius_m: {radius:g} m does not fit in the arena "
                          f"with an edge margin of {config.edge_m:g} m (at most "
                          f"{max(largest, 0.0):.3g} m)")
    angles = [-np.pi / 2 + 2 * np.pi * k / n for k in range(n)]
    t1, t2 = s.start_s, s.start_s + s.move_s
    if s.path == "straight":
        out: list[Trajectory] = []
        for a in angles:
            dx, dy = radius * math.cos(a), radius * math.sin(a)
            out.append(Line((cx + dx, cy + dy), (cx - dx, cy - dy), t1, t2))
        return out
    inner = s.inner_radius_m
    if inner is None:
        # On schedule the robots are rotations of one another, neighbours a chord
        # 2 r sin(pi / N) apart: keep that beyond the pair barrier's distance. One robot
        # takes the path it would with a partner opposite.
        pair = config.safety.safety_distance_m + 2 * config.safety.projection_distance_m
        inner = min(radius, pair / (2 * math.sin(math.pi / max(n, 2))))
    elif inner > radius:
        raise GpibotError(f"group.swap.inner_radius_m: {inner:g} m is larger than the "
                          f"swap circle's radius of {radius:g} m")
    return [Roundabout((cx, cy), radius, inner, a, t1, t2) for a in angles]
