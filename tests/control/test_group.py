"""Group references: every robot's reference feasible, apart from the others where it must
be, and the start-separation check naming both robots."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from gpibot.config import ConfigError, build
from gpibot.control.barrier import SafetyLayer
from gpibot.control.group import (
    GroupConfig,
    check_references,
    check_separation,
    group_trajectories,
)
from gpibot.control.trajectory import (
    HarmonicCurve,
    Line,
    Roundabout,
    Trajectory,
    TrajectoryError,
)
from gpibot.control.trajectory_config import TrajectoryConfig
from gpibot.control.unicycle import UnicycleConfig
from gpibot.errors import GpibotError

ARENA = (0.0, 1.5, 0.0, 1.5)
LIMITS = UnicycleConfig().limits(ARENA)


def names(n: int) -> list[str]:
    return [f"robot {k + 1}" for k in range(n)]


def positions(refs: list[Trajectory], step_s: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Times (T,) and positions (T, N, 2) of every reference over the longest horizon."""
    t = np.arange(0.0, max(r.horizon for r in refs) + step_s, step_s)
    return t, np.stack([r.derivatives(t, 0)[..., 0] for r in refs], axis=1)


def closest(pos: np.ndarray) -> float:
    """The smallest distance between two robots at any one time (m)."""
    return float(min(pdist(p).min() for p in pos))


def build_group(kind: str, n: int, base: str = "rose", **section: object) -> list[Trajectory]:
    cfg = build(GroupConfig, {"kind": kind, **section}, "test.yaml")
    return group_trajectories(cfg, TrajectoryConfig(kind=base), n, ARENA)


SPACED = {"phase": {"spacing_m": 0.3}, "formation": {"spacing_m": 0.3}}
"""Room for eight robots in the 1.5 m arena (the default clearance, 0.45 m, fits four)."""


def reference_inputs(refs: list[Trajectory], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (T, N, 3) and unicycle inputs (T, N, 2) of robots exactly on their references
    (flatness: heading along the velocity, u1 the speed, u2 the turn rate)."""
    d = np.stack([r.derivatives(t, 2) for r in refs], axis=1)
    v, a = d[..., 1], d[..., 2]
    u1 = np.hypot(v[..., 0], v[..., 1])
    moving = u1 > 1e-9
    start = np.array([r.start_pose()[2] for r in refs])
    theta = np.where(moving, np.arctan2(v[..., 1], v[..., 0]), start)
    u2 = np.where(moving, (v[..., 0] * a[..., 1] - v[..., 1] * a[..., 0])
                  / np.where(moving, u1 * u1, 1.0), 0.0)
    return np.concatenate((d[..., 0], theta[..., None]), axis=2), np.stack((u1, u2), axis=2)


@pytest.mark.parametrize("kind", ["phase", "formation", "swap"])
@pytest.mark.parametrize("n", range(2, 9))
def test_starts_are_distinct_and_separated(kind: str, n: int) -> None:
    refs = build_group(kind, n, "circle", **{kind: SPACED.get(kind, {})})
    starts = [r.start_pose()[:2] for r in refs]
    assert len(refs) == n
    assert pdist(np.array(starts)).min() >= 0.3 - 1e-9
    check_separation(starts, 0.25, names(n))


@pytest.mark.parametrize("n", range(2, 9))
def test_phase_curves_stay_apart_at_every_time(n: int) -> None:
    cfg = build(GroupConfig, {"kind": "phase", "phase": SPACED["phase"]}, "test.yaml")
    refs = group_trajectories(cfg, TrajectoryConfig(kind="circle"), n, ARENA)
    check_references(cfg, refs, [LIMITS] * n, names(n))
    _, pos = positions(refs)
    assert closest(pos) >= 0.3 - 1e-6
    # Inside the arena with the margin (spacing / 2 = 0.15 m from every cell side).
    assert pos.min() >= 0.15 - 1e-6 and pos.max() <= 1.35 + 1e-6


@pytest.mark.parametrize(("kind", "base"), [("phase", "circle"), ("formation", "rose")])
def test_four_robots_at_the_default_clearance_never_wake_the_safety_layer(
        kind: str, base: str) -> None:
    cfg = GroupConfig(kind=kind)
    assert cfg.clearance_m == pytest.approx(0.45) and cfg.edge_m == pytest.approx(0.175)
    refs = group_trajectories(cfg, TrajectoryConfig(kind=base), 4, ARENA)
    check_references(cfg, refs, [LIMITS] * 4, names(4))
    c = UnicycleConfig()
    layer = SafetyLayer(cfg.safety, ARENA, c.wheel_radius_m, c.wheelbase_m, c.wheel_limit())
    t = np.arange(0.0, max(r.horizon for r in refs), 0.1)
    poses, inputs = reference_inputs(refs, t)
    assert closest(poses[..., :2]) >= 0.45 - 1e-6
    for p, u in zip(poses, inputs, strict=True):
        result = layer.filter(p, u, np.ones(4, bool))
        assert not result.intervened.any() and not result.solved


def test_straight_swap_robots_on_their_references_make_the_safety_layer_act() -> None:
    cfg = build(GroupConfig, {"kind": "swap", "swap": {"path": "straight"}}, "test.yaml")
    refs = group_trajectories(cfg, TrajectoryConfig(), 4, ARENA)
    c = UnicycleConfig()
    layer = SafetyLayer(cfg.safety, ARENA, c.wheel_radius_m, c.wheelbase_m, c.wheel_limit())
    poses, inputs = reference_inputs(refs, np.arange(0.0, refs[0].horizon, 0.1))
    acted = np.array([layer.filter(p, u, np.ones(4, bool)).intervened
                      for p, u in zip(poses, inputs, strict=True)])
    assert acted.any(axis=0).all()  # every robot is steered at some point ...
    assert not acted[:10].any() and not acted[-10:].any()  # ... but not at its ends


def test_four_roses_are_the_base_curve_scaled_and_phase_shifted() -> None:
    cfg = build(GroupConfig, {"kind": "phase", "phase": {"spacing_m": 0.3},
                              "edge_margin_m": 0.15}, "test.yaml")
    refs = group_trajectories(cfg, TrajectoryConfig(), 4, ARENA)
    check_references(cfg, refs, [LIMITS] * 4, names(4))
    t, pos = positions(refs)
    assert closest(pos) >= 0.3 - 1e-6
    base = TrajectoryConfig().build().derivatives(t, 0)[..., 0]
    # Each rose is the base rose scaled by one factor about its cell's centre...
    cells = [(0.375, 0.375), (1.125, 0.375), (0.375, 1.125), (1.125, 1.125)]
    scale = np.ptp(pos[:, 0, 0]) / np.ptp(base[:, 0])
    assert 0.2 < scale < 1
    for k, c in enumerate(cells):
        assert np.allclose(pos[:, k].min(0) + pos[:, k].max(0), 2 * np.array(c), atol=1e-3)
        assert np.isclose(np.ptp(pos[:, k, 1]), scale * np.ptp(base[:, 1]), rtol=1e-3)
    # ... started a quarter of a loop further along for each robot.
    first = refs[0]
    assert isinstance(first, HarmonicCurve)
    loop = first.period
    t1 = first.start_s + first.ramp_s + 0.5
    for k in range(1, 4):
        ahead = first.derivatives(t1 + k * loop / 4, 0)[..., 0] - cells[0]
        assert np.allclose(refs[k].derivatives(t1, 0)[..., 0] - cells[k], ahead, atol=1e-9)
    assert len({r.start_pose()[:2] for r in refs}) == 4


def test_eight_roses_do_not_fit_and_the_error_names_the_robot_and_the_room() -> None:
    cfg = GroupConfig(kind="phase")
    refs = group_trajectories(cfg, TrajectoryConfig(), 8, ARENA)
    with pytest.raises(TrajectoryError, match=r"^robot 1 \(marker 3\): trajectory rose: "
                                              r"turns with a curvature.*group\.phase\.spacing_m"):
        check_references(cfg, refs, [LIMITS] * 8, [f"robot {k + 1} (marker {k + 3})"
                                                    for k in range(8)])


@pytest.mark.parametrize(("n", "base"), [(1, "rose"), (2, "rose"), (4, "rose"), (8, "circle")])
def test_formation_offsets_are_constant(n: int, base: str) -> None:
    cfg = build(GroupConfig, {"kind": "formation", "formation": SPACED["formation"]},
                "test.yaml")
    refs = group_trajectories(cfg, TrajectoryConfig(kind=base), n, ARENA)
    check_references(cfg, refs, [LIMITS] * n, names(n))
    _, pos = positions(refs)
    offsets = pos - pos.mean(axis=1, keepdims=True)
    assert np.allclose(offsets, offsets[0], atol=1e-9)
    if n > 1:
        neighbours = np.linalg.norm(offsets[0] - np.roll(offsets[0], 1, axis=0), axis=1)
        assert np.allclose(neighbours, 0.3)
    # The whole formation is scaled down, never out of the arena's margin.
    assert pos.min() >= cfg.edge_m - 1e-6 and pos.max() <= 1.5 - cfg.edge_m + 1e-6


def test_formation_of_one_keeps_the_base_curve() -> None:
    base = TrajectoryConfig(kind="circle")
    ref = group_trajectories(GroupConfig(kind="formation"), base, 1, ARENA)[0]
    t = np.linspace(0, ref.horizon, 500)
    assert np.allclose(ref.derivatives(t, 2), base.build().derivatives(t, 2), atol=1e-12)


@pytest.mark.parametrize("n", [2, 4, 8])
def test_straight_swap_ends_at_the_antipodes_through_the_centre_together(n: int) -> None:
    cfg = build(GroupConfig, {"kind": "swap", "swap": {"path": "straight"}}, "test.yaml")
    refs = group_trajectories(cfg, TrajectoryConfig(), n, ARENA)
    check_references(cfg, refs, [LIMITS] * n, names(n))
    assert all(isinstance(r, Line) for r in refs)
    starts = np.array([r.start_pose()[:2] for r in refs])
    ends = np.array([r.derivatives(r.horizon, 0)[..., 0] for r in refs])
    centre = np.array([0.75, 0.75])
    assert np.allclose(ends, 2 * centre - starts, atol=1e-12)
    assert np.allclose(np.linalg.norm(starts - centre, axis=1), 0.75 - cfg.edge_m)
    # One schedule for all: the same distance from the centre at every time, so that they
    # all meet there at once (the safety layer's to resolve).
    _, pos = positions(refs)
    radius = np.linalg.norm(pos - centre, axis=2)
    assert np.allclose(radius, radius[:, :1], atol=1e-12)
    assert radius[:, 0].min() < 0.005
    if n % 2 == 0:  # opposite robots exchange places exactly
        assert np.allclose(ends, np.roll(starts, n // 2, axis=0), atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 4, 8])
def test_roundabout_swap_goes_round_to_the_antipodes_keeping_the_chord(n: int) -> None:
    cfg = GroupConfig(kind="swap")
    refs = group_trajectories(cfg, TrajectoryConfig(), n, ARENA)
    check_references(cfg, refs, [LIMITS] * n, names(n))
    assert all(isinstance(r, Roundabout) for r in refs)
    straight = group_trajectories(replace(cfg, swap=replace(cfg.swap, path="straight")),
                                  TrajectoryConfig(), n, ARENA)
    for r, line in zip(refs, straight, strict=True):  # the same places and schedule
        assert np.allclose(r.start_pose()[:2], line.start_pose()[:2], atol=1e-12)
        assert np.allclose(r.derivatives(r.horizon, 3), line.derivatives(line.horizon, 3),
                           atol=1e-12)
        assert r.rest_after == line.rest_after and r.horizon == line.horizon
    _, pos = positions(refs)
    centre = np.array([0.75, 0.75])
    radius = np.linalg.norm(pos - centre, axis=2)
    inner = refs[0].inner_radius
    assert radius.min() == pytest.approx(inner, abs=1e-4)
    # (the Bezier profile's alternating sum overshoots 1 by rounding, some 1e-10)
    assert radius.max() == pytest.approx(0.75 - cfg.edge_m, abs=1e-9)
    if n > 1:
        # Rotations of one another at every instant: neighbours a chord apart, the pair
        # barrier's distance by default (inside the 0.575 m circle up to 8 robots).
        chord = 2 * inner * np.sin(np.pi / n)
        assert chord == pytest.approx(0.35) or inner == pytest.approx(0.575)
        assert closest(pos) >= chord - 1e-9
        assert np.allclose(radius, radius[:, :1], atol=1e-12)
    # Counter-clockwise, the side the safety layer's keep-right steers to.
    rel = pos - centre
    turned = np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=0)
    assert np.all(np.diff(turned, axis=0) >= -1e-9)
    assert np.allclose(turned[-1] - turned[0], np.pi, atol=1e-9)


def test_roundabout_derivatives_match_finite_differences() -> None:
    cfg = build(GroupConfig, {"kind": "swap", "swap": {"inner_radius_m": 0.3}}, "test.yaml")
    ref = group_trajectories(cfg, TrajectoryConfig(), 3, ARENA)[1]
    h = 1e-3
    t = np.arange(0.0, ref.horizon + 2, h)
    d = ref.derivatives(t, 3)
    for k in range(3):
        fd = np.gradient(d[..., k], h, axis=0)
        scale = np.abs(d[..., k + 1]).max()
        assert scale > 0
        assert np.abs(fd[2:-2] - d[2:-2, :, k + 1]).max() < 1e-5 * scale
    # One time as a float gives what the same time in an array does (the live loop and a
    # replay), and the departure heading is the first motion's.
    for one in (0.0, 7.3, ref.horizon):
        assert np.array_equal(ref.derivatives(one, 3), ref.derivatives(np.array([one]), 3)[0])
    v = ref.derivatives(ref.t1 + 0.5, 1)[:, 1]
    assert ref.start_pose()[2] == pytest.approx(np.arctan2(v[1], v[0]), abs=1e-3)


@pytest.mark.parametrize(("inner", "message"), [
    (0.6, r"^group\.swap\.inner_radius_m: 0\.6 m is larger than the swap circle's radius "
          r"of 0\.575 m$"),
    (0.0, r"^test\.yaml: swap\.inner_radius_m: "),
    (-0.1, r"^test\.yaml: swap\.inner_radius_m: "),
])
def test_bad_inner_radius_names_the_key(inner: float, message: str) -> None:
    with pytest.raises(GpibotError, match=message):
        build_group("swap", 4, swap={"inner_radius_m": inner})


def test_none_gives_every_robot_the_base_reference() -> None:
    refs = group_trajectories(GroupConfig(), TrajectoryConfig(kind="circle"), 3, ARENA)
    assert [r.start_pose() for r in refs] == [TrajectoryConfig(kind="circle").build()
                                               .start_pose()] * 3


def test_a_robots_own_reference_replaces_its_group_reference() -> None:
    line = TrajectoryConfig(kind="line")
    refs = group_trajectories(GroupConfig(kind="swap"), TrajectoryConfig(), 3, ARENA,
                              own=[None, line])
    group = group_trajectories(GroupConfig(kind="swap"), TrajectoryConfig(), 3, ARENA)
    assert [r.start_pose() for r in refs] == [group[0].start_pose(), line.build().start_pose(),
                                              group[2].start_pose()]


def test_check_separation_names_the_closest_pair() -> None:
    starts = [(0.2, 0.2), (1.0, 1.0), (0.5, 0.5), (0.62, 0.5)]
    who = ["robot 1 (marker 1)", "robot 2 (marker 5)", "robot 3 (marker 7)",
           "robot 4 (marker 9)"]
    with pytest.raises(GpibotError, match=r"^robot 3 \(marker 7\) and robot 4 \(marker 9\) "
                                          r"start 0\.120 m apart, closer than "
                                          r"group\.safety\.safety_distance_m 0\.25 m"):
        check_separation(starts, 0.25, who)
    check_separation(starts, 0.1, who)
    check_separation(starts[:1], 0.25, who[:1])
    with pytest.raises(GpibotError, match="4 start positions for 3 robots"):
        check_separation(starts, 0.25, who[:3])


@pytest.mark.parametrize(("kind", "section", "base", "message"), [
    ("phase", {}, "line", r"^group\.kind phase: needs a closed curve"),
    ("swap", {"swap": {"radius_m": 0.6}}, "rose", r"^group\.swap\.radius_m: 0\.6 m does not fit"),
    ("formation", {"formation": {"spacing_m": 1.5}}, "rose",
     r"^group\.formation\.spacing_m, group\.edge_margin_m: the robots do not fit"),
])
def test_groups_that_cannot_be_laid_out(kind: str, section: dict, base: str,
                                        message: str) -> None:
    with pytest.raises(GpibotError, match=message):
        build_group(kind, 4, base, **section)


def test_config_refuses_an_unknown_kind() -> None:
    with pytest.raises(ConfigError, match=r"^test\.yaml: kind: .*'flock'"):
        build(GroupConfig, {"kind": "flock"}, "test.yaml")
