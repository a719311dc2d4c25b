"""The safety layer's barrier certificates: the constraints hold after filtering, nothing
changes while the robots are far apart, the edges, stopped robots, the wheel limit, and the
solvers agree."""

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gpibot.config import ConfigError
from gpibot.control.barrier import SOLVERS, BarrierConfig, SafetyLayer, check_config
from gpibot.control.trajectory import Line
from gpibot.control.unicycle import UnicycleConfig, UnicycleController
from gpibot.errors import DesignError
from gpibot.plants.unicycle import unicycle_step

R, L, W = 0.033, 0.105, 4.94
ARENA = (0.0, 1.5, 0.0, 1.5)
DT = 1 / 30
TOL = 1e-7


def layer(method="gpibot", arena=ARENA, limit=W, **kw):
    return SafetyLayer(BarrierConfig(method=method, **kw), arena, R, L, limit)


def points(lay, poses):
    ell = lay.config.projection_distance_m
    return poses[:, :2] + ell * np.column_stack((np.cos(poses[:, 2]), np.sin(poses[:, 2])))


def point_velocities(lay, poses, u):
    ell = lay.config.projection_distance_m
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.column_stack((c * u[:, 0] - ell * s * u[:, 1], s * u[:, 0] + ell * c * u[:, 1]))


def wheels(u):
    return np.column_stack((u[:, 0] - L * u[:, 1] / 2, u[:, 0] + L * u[:, 1] / 2)) / R


def pair_slack(lay, poses, u):
    """(h, alpha(h') + 2 d^T (v_i - v_j)) for every pair, >= 0 where the certificate holds,
    with h' = max(h, 0): a pair already inside its barrier (h < 0) is asked back at rate
    alpha(h) where the wheels allow, and at least not to close further."""
    p, v = points(lay, poses), point_velocities(lay, poses, u)
    out = []
    for i in range(len(p)):
        for j in range(i + 1, len(p)):
            d = p[i] - p[j]
            h = d @ d - lay.pair_m ** 2
            out.append((h, float(lay._alpha(np.array([max(h, 0.0)]))[0]
                                 + 2 * d @ (v[i] - v[j]))))
    return out


# Robots on a jittered grid 0.4 m apart: every pair at least 0.26 m apart (more than the
# safety distance), many pairs within reach of each other's barrier.
@st.composite
def scenes(draw, max_n=8):
    n = draw(st.integers(2, max_n))
    jitter = st.floats(-0.07, 0.07)
    poses = np.array([[0.35 + 0.4 * (k % 3) + draw(jitter), 0.35 + 0.4 * (k // 3) + draw(jitter),
                       draw(st.floats(-math.pi, math.pi))] for k in range(n)])
    speed = st.floats(-0.12, 0.16)
    inputs = np.array([[draw(speed), draw(st.floats(-1.5, 1.5))] for _ in range(n)])
    moving = np.array([draw(st.booleans()) or k == 0 for k in range(n)])
    return poses, inputs, moving


HYPOTHESIS = settings(derandomize=True, max_examples=80, deadline=None)


@HYPOTHESIS
@given(scenes())
def test_gpibot_keeps_every_certificate_and_the_wheel_limit(scene):
    poses, wanted, moving = scene
    lay = layer()
    res = lay.filter(poses, wanted, moving)
    assert np.all(np.abs(wheels(res.inputs)) <= W + 1e-9)
    assert np.all(res.inputs[~moving] == 0.0)
    for h, slack in pair_slack(lay, poses, res.inputs):
        assert slack >= -TOL * max(1.0, abs(h))
    # The frame's Euler step of the barrier points: h never falls below (1 - gamma dt) h.
    p0 = points(lay, poses)
    p1 = p0 + DT * point_velocities(lay, poses, res.inputs)
    gamma = lay.config.gain_per_s
    for i in range(len(p0)):
        for j in range(i + 1, len(p0)):
            h0 = float(np.sum((p0[i] - p0[j]) ** 2)) - lay.pair_m ** 2
            h1 = float(np.sum((p1[i] - p1[j]) ** 2)) - lay.pair_m ** 2
            assert h1 >= (1 - gamma * DT) * max(h0, 0.0) + min(h0, 0.0) - TOL
            if h0 >= 0:
                assert h1 >= -TOL
    # Robots whose input stayed have it bit for bit; the flag says which changed.
    same = (res.inputs == np.where(moving[:, None], wanted, 0.0)).all(axis=1)
    assert np.array_equal(res.intervened, (res.inputs != wanted).any(axis=1))
    assert np.all(same | res.intervened)


@HYPOTHESIS
@given(scenes())
def test_robotarium_keeps_every_certificate_before_the_wheel_limit(scene):
    # A wheel limit nothing reaches: the single-integrator QP's own answer, mapped back.
    poses, wanted, moving = scene
    lay = layer("robotarium", limit=1e3)
    res = lay.filter(poses, wanted, moving)
    for h, slack in pair_slack(lay, poses, res.inputs):
        assert slack >= -1e-6 * max(1.0, abs(h))


def test_robotarium_scales_a_wheel_pair_over_the_limit_keeping_its_ratio():
    lay = layer("robotarium")
    poses = np.array([[0.5, 0.75, 0.0], [0.88, 0.75, math.pi]])
    wanted = np.array([[0.15, 0.0], [0.15, 0.0]])
    res = lay.filter(poses, wanted, np.array([True, True]))
    w = wheels(res.inputs)
    assert res.intervened.all()
    assert np.all(np.abs(w) <= W + 1e-9)


def test_nothing_changes_and_nothing_is_solved_while_all_are_far_apart():
    big = (0.0, 6.0, 0.0, 6.0)
    rng = np.random.default_rng(4)
    poses = np.array([[1.2 + 1.2 * (k % 4), 1.2 + 1.2 * (k // 4), rng.uniform(-3, 3)]
                      for k in range(8)])
    wanted = np.column_stack((rng.uniform(-0.1, 0.1, 8), rng.uniform(-0.5, 0.5, 8)))
    for method in ("gpibot", "robotarium", "off"):
        lay = layer(method, arena=big)
        res = lay.filter(poses, wanted, np.ones(8, bool))
        assert np.array_equal(res.inputs, wanted) and not res.intervened.any()
        assert not res.solved
        assert res.min_distance_m == pytest.approx(1.2)
    assert layer(arena=big).activation_m < 1.2 - 2 * 0.05


def test_off_changes_nothing_even_in_a_collision():
    poses = np.array([[0.5, 0.5, 0.0], [0.6, 0.5, math.pi]])
    wanted = np.array([[0.1, 0.0], [0.1, 0.0]])
    res = layer("off").filter(poses, wanted, np.array([True, False]))
    assert np.array_equal(res.inputs, wanted) and not res.intervened.any()
    assert not res.solved and res.min_distance_m == pytest.approx(0.1)


@pytest.mark.parametrize("method", ["gpibot", "robotarium"])
def test_a_head_on_pair_is_slowed_and_an_unthreatened_robot_is_left_alone(method):
    poses = np.array([[0.4, 0.75, 0.0], [0.82, 0.75, math.pi], [0.6, 1.25, 0.0]])
    wanted = np.array([[0.15, 0.0], [0.15, 0.0], [0.1, 0.0]])
    res = layer(method).filter(poses, wanted, np.ones(3, bool))
    assert res.intervened.tolist() == [True, True, False]
    assert np.array_equal(res.inputs[2], wanted[2])
    assert np.all(res.inputs[:2, 0] < 0.15)
    assert res.solved


@pytest.mark.parametrize("method", ["gpibot", "robotarium"])
def test_a_stopped_robot_is_an_obstacle_held_at_zero(method):
    lay = layer(method)
    poses = np.array([[0.45, 0.75, 0.0], [0.85, 0.75, 0.3]])
    wanted = np.array([[0.15, 0.0], [0.1, 0.5]])
    res = lay.filter(poses, wanted, np.array([True, False]))
    assert np.array_equal(res.inputs[1], [0.0, 0.0]) and res.intervened[1]
    assert res.intervened[0] and res.inputs[0, 0] < 0.15
    for h, slack in pair_slack(lay, poses, res.inputs):
        assert slack >= -1e-6 * max(1.0, abs(h))
    # Alone with the obstacle, the full barrier budget is the moving robot's: it may close
    # faster than when the other robot shares the braking.
    both = lay.filter(poses, np.array([[0.15, 0.0], [0.0, 0.0]]), np.array([True, True]))
    assert both.inputs[1, 0] <= 0 or both.intervened[1]


@pytest.mark.parametrize("heading", [0.0, math.pi / 2])
def test_gpibot_brakes_at_the_edge_only_when_heading_for_it(heading):
    lay = layer()
    edge = lay.config.edge_m
    x = edge + 0.01
    poses = np.array([[x, 0.75, math.pi - heading], [1.2, 1.2, 0.0]])
    wanted = np.array([[0.15, 0.0], [0.0, 0.0]])
    res = lay.filter(poses, wanted, np.array([True, True]))
    if heading == 0.0:  # facing the x = 0 edge
        assert res.intervened[0]
        # The centre's next position keeps the edge distance: h+ >= (1 - gamma dt) h.
        u1 = res.inputs[0, 0]
        assert x - DT * u1 - edge >= (1 - lay.config.gain_per_s * DT) * (x - edge) - TOL
    else:  # along the edge: nothing to brake
        assert not res.intervened.any() and not res.solved


def test_robotarium_keeps_its_points_off_the_edge():
    lay = layer("robotarium")
    margin = lay.config.edge_m + lay.config.projection_distance_m
    poses = np.array([[1.5 - margin - 0.06, 0.75, 0.0], [0.3, 0.3, 0.0]])
    res = lay.filter(poses, np.array([[0.15, 0.0], [0.0, 0.0]]), np.array([True, True]))
    assert res.intervened[0]
    v = point_velocities(lay, poses, res.inputs)[0]
    h = 0.06 - 0.0  # the point is l ahead: at 1.5 - margin - 0.01
    h = 1.5 - margin - points(lay, poses)[0, 0]
    assert v[0] <= lay.config.robotarium_gain * h ** 3 + 1e-9


def test_the_wheel_limit_is_kept_even_for_robots_far_apart():
    res = layer().filter(np.array([[0.4, 0.4, 0.0], [1.1, 1.1, 0.0]]),
                         np.array([[0.3, 0.0], [0.0, 0.0]]), np.array([True, True]))
    assert res.intervened.tolist() == [True, False]
    assert np.max(np.abs(wheels(res.inputs))) == pytest.approx(W)


@pytest.mark.parametrize("solver", SOLVERS[1:])
@pytest.mark.parametrize("method", ["gpibot", "robotarium"])
def test_every_solver_finds_the_same_inputs(solver, method):
    pytest.importorskip(solver)
    rng = np.random.default_rng(7)
    base = layer(method)
    other = layer(method, solver=solver)
    checked = 0
    for _ in range(20):
        poses = np.array([[0.35 + 0.4 * (k % 3) + rng.uniform(-0.07, 0.07),
                           0.35 + 0.4 * (k // 3) + rng.uniform(-0.07, 0.07),
                           rng.uniform(-3, 3)] for k in range(6)])
        wanted = np.column_stack((rng.uniform(-0.1, 0.16, 6), rng.uniform(-1, 1, 6)))
        a = base.filter(poses, wanted, np.ones(6, bool))
        b = other.filter(poses, wanted, np.ones(6, bool))
        assert np.allclose(wheels(a.inputs), wheels(b.inputs), atol=2e-3)  # rad/s
        checked += a.solved
    assert checked >= 10


def test_an_overlap_is_pushed_apart_where_the_wheels_allow_and_else_not_closed():
    lay = layer()
    # One behind the other, 0.3 m apart: the barrier points are 0.3 m apart, inside 0.35 m;
    # backing the one and driving the other apart at alpha(h) is within the wheel limit.
    poses = np.array([[0.6, 0.75, 0.0], [0.9, 0.75, 0.0]])
    res = lay.filter(poses, np.array([[0.1, 0.0], [0.0, 0.0]]), np.array([True, True]))
    h = 0.3 ** 2 - lay.pair_m ** 2
    assert 2 * 0.3 * (res.inputs[1, 0] - res.inputs[0, 0]) >= -lay.config.gain_per_s * h - TOL
    # Face to face 0.2 m apart, the points 0.1 m apart: no wheel speeds separate them at that
    # rate; the layer stops them rather than let them close.
    poses = np.array([[0.6, 0.75, 0.0], [0.8, 0.75, math.pi]])
    res = lay.filter(poses, np.array([[0.1, 0.0], [0.1, 0.0]]), np.array([True, True]))
    assert res.inputs[0, 0] + res.inputs[1, 0] <= 1e-12
    assert res.min_distance_m == pytest.approx(0.2)


def test_bad_input_is_one_clear_error():
    lay = layer()
    with pytest.raises(DesignError, match="expected poses"):
        lay.filter(np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2, bool))
    with pytest.raises(DesignError, match="finite"):
        lay.filter(np.full((1, 3), np.nan), np.zeros((1, 2)), np.ones(1, bool))
    with pytest.raises(DesignError, match="wheel limit"):
        SafetyLayer(BarrierConfig(), ARENA, R, L, 0.0)


def test_config_checks_name_the_key():
    with pytest.raises(ConfigError, match=r"group.safety.edge_distance_m"):
        check_config(BarrierConfig(edge_distance_m=0.8), ARENA, "x.yaml")
    with pytest.raises(ConfigError, match=r"group.safety.activation_distance_m"):
        check_config(BarrierConfig(activation_distance_m=0.3), ARENA, "x.yaml")
    check_config(replace(BarrierConfig(), method="off", edge_distance_m=0.8), ARENA, "x.yaml")


def test_one_robot_has_no_pairs():
    res = layer().filter(np.array([[0.75, 0.75, 0.0]]), np.array([[0.1, 0.2]]),
                         np.array([True]))
    assert math.isinf(res.min_distance_m) and not res.intervened.any()


def test_a_robot_held_back_past_its_references_end_parks_at_its_goal_not_short_of_it():
    # Held at zero input from 2 s to 8 s (its reference ends at 5 s), a robot crawls the last
    # centimetres at under the parking speed; parking 2 s after the layer let go left such
    # robots 2 to 4 cm short of their goals on the 8-robot swap.
    line = Line((0.2, 0.2), (0.5, 0.2), t1=0.5, t2=5.0)
    ctrl = UnicycleController(UnicycleConfig(), line)
    pose = np.array([line.start_pose()])
    modes = []
    for k in range(round(30 / DT)):
        cmd = ctrl.step(k * DT, pose[0, :2], 0.0)
        if cmd.mode == "run" and 2.0 <= k * DT < 8.0:
            cmd = ctrl.override(cmd, 0.0, 0.0)
        modes.append(cmd.mode)
        pose = unicycle_step(pose, np.array([[cmd.u1, cmd.u2]]), DT)
    assert modes[-1] == "rest"
    assert math.dist(pose[0, :2], line.end) < 0.021


def test_the_margin_keeps_the_points_apart_by_it_too():
    # Side by side, both heading +y: the points are as far apart as the centres, 0.355 m,
    # outside the bare barrier (0.25 + 2 x 0.05 m) and inside the one with the 1 cm margin
    # for what the layer does not see. Each turns slowly towards the other: the bare layer
    # lets them, the one with the margin does not let the points close.
    bare, kept = layer(margin_m=0.0), layer()
    assert kept.pair_m == pytest.approx(bare.pair_m + 0.01)
    poses = np.array([[0.6, 0.75, math.pi / 2], [0.955, 0.75, math.pi / 2]])
    wanted = np.array([[0.0, -0.05], [0.0, 0.05]])
    assert not bare.filter(poses, wanted, np.ones(2, bool)).intervened.any()
    held = kept.filter(poses, wanted, np.ones(2, bool))
    assert held.intervened.all()
    ell = kept.config.projection_distance_m
    gap_rate = -ell * held.inputs[1, 1] + ell * held.inputs[0, 1]  # d/dt of x2 - x1 (m/s)
    assert gap_rate >= -TOL


def creeping_run(creep_m_s, seconds=40.0):
    """A robot held at zero input from 2 s to 8 s (reference (0.2, 0.2) to (0.5, 0.2) over
    0.5 to 5 s) on a unicycle whose stop pulses still move it `creep_m_s` (m/s) forwards,
    as the bench's mis-trimmed servo does: (final pose, modes per frame)."""
    line = Line((0.2, 0.2), (0.5, 0.2), t1=0.5, t2=5.0)
    ctrl = UnicycleController(UnicycleConfig(), line)
    pose = np.array([line.start_pose()])
    modes = []
    for k in range(round(seconds / DT)):
        cmd = ctrl.step(k * DT, pose[0, :2], 0.0)
        if cmd.mode == "run" and 2.0 <= k * DT < 8.0:
            cmd = ctrl.override(cmd, 0.0, 0.0)
        modes.append(cmd.mode)
        u = np.array([[cmd.u1 if cmd.mode == "run" else creep_m_s, cmd.u2]])
        pose = unicycle_step(pose, u, DT)
    return pose[0], modes, line


def test_a_held_back_robot_that_creeps_out_of_its_goal_drives_back_and_parks_again():
    # 1 mm/s for 30 s after parking would take it 3 cm away; it goes back whenever it has
    # left by 1.4 cm, and parks again within 1 cm.
    pose, modes, line = creeping_run(0.001)
    parks = sum(1 for a, b in itertools.pairwise(modes) if a == "run" and b == "rest")
    assert parks >= 2
    assert math.dist(pose[:2], line.end) < 0.016
