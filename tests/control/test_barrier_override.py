"""`UnicycleController.override`: the safety layer's inputs given in place of a step's pair,
with the controller's state as if it had given them."""

import math
from dataclasses import replace

import numpy as np
import pytest

from gpibot.control.trajectory import Line, rose
from gpibot.control.unicycle import UnicycleConfig, UnicycleController, paper_design
from gpibot.errors import SignalError
from gpibot.plants.unicycle import unicycle_step

DT = 1 / 30


def closed_loop(ctrl, steps, give=None, seed=3):
    """Run `ctrl` around a pure unicycle that starts 1 cm and 0.1 rad off the reference's
    start, measured with 1 mm noise. `give(k, command)` may return (u1, u2) to override a
    running step with; returns the commands given (after any override)."""
    rng = np.random.default_rng(seed)
    x0, y0, th0 = ctrl.trajectory.start_pose()
    pose = np.array([[x0 + 0.01, y0 - 0.005, th0 + 0.1]])
    out = []
    for k in range(steps):
        cmd = ctrl.step(k * DT, pose[0, :2] + rng.normal(0, 0.001, 2), 0.0)
        if give is not None and cmd.mode == "run" and (pair := give(k, cmd)) is not None:
            cmd = ctrl.override(cmd, *pair)
        out.append(cmd)
        pose = unicycle_step(pose, np.array([[cmd.u1, cmd.u2]]), DT)
    return out


def state(ctrl):
    """Everything the next step depends on, for exact comparison."""
    return (ctrl._u1, ctrl._u2, ctrl._h, ctrl._e_held.tolist(), list(ctrl._history),
            ctrl.compensator.state.tolist(), ctrl.observer.state.tolist(), ctrl.heading_rad)


def same(a, b, *, flags=True):
    for ca, cb in zip(a, b, strict=True):
        assert (ca.wheel_speeds, ca.pulses, ca.u1, ca.u2, ca.mode) == \
            (cb.wheel_speeds, cb.pulses, cb.u1, cb.u2, cb.mode)
        assert np.array_equal(ca.nu, cb.nu) and np.array_equal(ca.position, cb.position)
        assert not flags or ca.saturated == cb.saturated
    return True


TRACKING = replace(UnicycleConfig(), saturation_tracking_s=0.3)
CONFIGS = {"default": UnicycleConfig(), "tracking": TRACKING,
           "paper": paper_design(UnicycleConfig())}


@pytest.mark.parametrize("name", CONFIGS)
def test_overriding_with_the_commands_own_pair_changes_nothing_bit_for_bit(name):
    plain = UnicycleController(CONFIGS[name], rose())
    over = UnicycleController(CONFIGS[name], rose())
    a = closed_loop(plain, 600)
    b = closed_loop(over, 600, lambda k, c: (c.u1, c.u2))
    assert sum(c.mode == "run" for c in a) > 400
    assert same(a, b)
    assert state(plain) == state(over)


@pytest.mark.parametrize("tracking_s", [0.0, 0.3])
def test_a_controller_overridden_with_a_tighter_limits_pairs_is_that_controller(tracking_s):
    # The tight controller's wheel limit cuts often; the loose one, given the tight one's
    # pairs by override at every step, must follow the same states bit for bit: the override
    # is exactly what a cut by the controller's own limit does to its state.
    cfg = replace(UnicycleConfig(), saturation_tracking_s=tracking_s, saturation="clip",
                  gains="paper")  # auto gains would depend on the wheel limit
    tight = UnicycleController(replace(cfg, wheel_speed_limit_rad_s=1.2), rose())
    loose = UnicycleController(cfg, rose())
    given = closed_loop(tight, 600)
    assert sum(c.saturated for c in given) > 50
    followed = closed_loop(loose, 600, lambda k, c: (given[k].u1, given[k].u2))
    assert same(given, followed, flags=False)
    assert state(tight) == state(loose)


def test_other_inputs_give_the_wheel_maps_pulses_and_the_next_step_continues_from_them():
    ctrl = UnicycleController(UnicycleConfig(), rose())
    ref = UnicycleController(UnicycleConfig(), rose())
    cmds = closed_loop(ctrl, 400)
    closed_loop(ref, 400)
    cmd = cmds[-1]
    assert cmd.mode == "run" and cmd.u1 > 0.01
    u1, u2 = cmd.u1 * 0.5, cmd.u2 - 0.3
    heading = ctrl.heading_rad
    got = ctrl.override(cmd, u1, u2)
    R, L = ctrl.config.wheel_radius_m, ctrl.config.wheelbase_m
    wheels = ((u1 - L * u2 / 2) / R, (u1 + L * u2 / 2) / R)
    assert got.wheel_speeds == pytest.approx(wheels, rel=1e-12)
    assert got.pulses == ctrl.servo.pulses(*got.wheel_speeds)
    assert got.pulses != cmd.pulses
    assert (got.u1, got.u2, got.t, got.mode) == (u1, u2, cmd.t, "run")
    assert ctrl.heading_rad == heading  # the step's heading stands; the turn comes next
    # The extension now holds the overridden speed: the next step integrates from it, and
    # the controller it was not given to integrates from its own.
    assert ctrl._u1 == u1 and ref._u1 == cmd.u1
    # The achieved nu is what eq. 30 makes of the overridden pair.
    (hx, hy), dt = (math.cos(heading), math.sin(heading)), DT
    u1_dot = (u1 - cmds[-2].u1) / dt
    assert got.nu == pytest.approx([u1_dot * hx - u1 * u2 * hy, u1_dot * hy + u1 * u2 * hx],
                                   rel=1e-9, abs=1e-12)
    t = 400 * DT
    nxt, own = ctrl.step(t, cmd.position, 0.0), ref.step(t, cmd.position, 0.0)
    assert nxt.u1 != own.u1
    # Dead reckoning turned the heading by the overridden u2 before the step's blend.
    assert ctrl._given is not None and ref._given is not None
    assert ctrl._given.u1_old == u1 and ref._given.u1_old == cmd.u1


def test_override_needs_the_running_step_just_taken_once():
    ctrl = UnicycleController(UnicycleConfig(), rose())
    cmds = closed_loop(ctrl, 200)
    waiting = UnicycleController(UnicycleConfig(), rose()).step(0.0, None)
    with pytest.raises(SignalError, match="mode waiting"):
        ctrl.override(waiting, 0.0, 0.0)
    with pytest.raises(SignalError, match="step just run"):
        ctrl.override(cmds[-2], 0.0, 0.0)  # not the last step's
    ctrl.override(cmds[-1], 0.0, 0.0)
    with pytest.raises(SignalError, match="once"):
        ctrl.override(cmds[-1], 0.0, 0.0)
    nxt = ctrl.step(200 * DT, cmds[-1].position, 0.0)
    with pytest.raises(SignalError, match="finite"):
        ctrl.override(nxt, math.nan, 0.0)


def test_heading_starts_at_the_departure_heading_and_follows_the_robot():
    traj = rose()
    ctrl = UnicycleController(UnicycleConfig(), traj)
    assert ctrl.heading_rad == pytest.approx(traj.start_pose()[2], abs=1e-15)
    ctrl.reset(heading=1.0)
    assert ctrl.heading_rad == pytest.approx(1.0)


def under_turning_run(heading_given: bool) -> tuple[float, str]:
    """A robot placed 0.3 rad off its departure heading, held at zero input from 2 s to 4 s
    (reference (0.2, 0.2) to (0.5, 0.2) over 0.5 to 5 s), on a unicycle that at a crawl
    (under 4 cm/s) turns half as fast as told, as the bench's servos do near their deadband;
    the controller given the tag's (true) heading or not. (distance from its goal (m) after
    25 s, the last mode)."""
    line = Line((0.2, 0.2), (0.5, 0.2), t1=0.5, t2=5.0)
    ctrl = UnicycleController(UnicycleConfig(), line)
    pose = np.array([line.start_pose()])
    pose[0, 2] += 0.3
    cmd = None
    for k in range(round(25 / DT)):
        cmd = ctrl.step(k * DT, pose[0, :2], 0.0,
                        heading=float(pose[0, 2]) if heading_given else None)
        if cmd.mode == "run" and 2.0 <= k * DT < 4.0:
            cmd = ctrl.override(cmd, 0.0, 0.0)
        turn = cmd.u2 * (0.5 if abs(cmd.u1) < 0.04 else 1.0)
        pose = unicycle_step(pose, np.array([[cmd.u1, turn]]), DT)
    assert cmd is not None
    return math.dist(pose[0, :2], line.end), cmd.mode


def test_a_robot_given_the_tags_heading_reaches_its_goal_where_dead_reckoning_loses_it():
    # Dead-reckoned from the commanded turn rates the heading drifts by whatever the servos
    # do not turn; on the 8-robot swap it was 0.4 to 0.9 rad off near the goals, and the
    # robots looped there. The measured heading keeps it right.
    lost, _ = under_turning_run(heading_given=False)
    home, mode = under_turning_run(heading_given=True)
    assert lost > 0.1
    assert home < 0.015 and mode == "rest"


def test_a_heading_that_is_not_a_number_is_refused():
    ctrl = UnicycleController(UnicycleConfig(), Line((0.2, 0.2), (0.5, 0.2), t1=0.5, t2=5.0))
    with pytest.raises(SignalError, match="heading"):
        ctrl.step(0.0, (0.2, 0.2), 0.0, heading=math.nan)
