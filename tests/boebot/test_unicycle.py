"""The section 4 controller: designed polynomials, saturation, replay, missing frames."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from gpibot.control.gain_rule import LoopConditions
from gpibot.control.saturation import SATURATION_POLICIES, limit_wheels
from gpibot.control.trajectory import Line, rose
from gpibot.control.unicycle import (
    CompensatorDesign,
    GPICompensator,
    ObserverDesign,
    UnicycleConfig,
    UnicycleController,
    paper_design,
)
from gpibot.errors import DesignError, SignalError


def sampled_loop(comp: GPICompensator, dt: float) -> np.ndarray:
    """The controller's discrete compensator around a double integrator driven by nu held
    over each frame (exact ZOH): the tracking-error dynamics, state [e, e', w]."""
    Phi, Gamma, _ = comp._hold(dt)
    feedback = -np.concatenate(([comp.D, 0.0], comp.C))  # nu_k = -(C w_k + D e_k)
    M = np.zeros((4, 4))
    M[:2, :2] = [[1.0, dt], [0.0, 1.0]]
    M[:2] += np.outer([dt * dt / 2, dt], feedback)
    M[2:, 2:] = Phi
    M[2:, 0] = Gamma[:, 0]
    return M


def test_continuous_closed_loop_has_the_designed_polynomial():
    poly = CompensatorDesign().polynomial()
    comp = GPICompensator(poly)
    # e'' = -C(s) e with the compensator's own state-space matrices.
    F = np.zeros((4, 4))
    F[0, 1] = 1.0
    F[1, 0], F[1, 2:] = -comp.D, -comp.C
    F[2:, 2:], F[2:, 0] = comp.A, comp.B[:, 0]
    assert np.allclose(np.poly(F), poly, rtol=1e-12)
    # The paper's numbers: (s^2 + 4.32 s + 3.24)(s^2 + 5.7 s + 3.61).
    assert np.allclose(poly, [1, 10.02, 31.474, 34.0632, 11.6964])


@pytest.mark.parametrize("dt", [1 / 10, 1 / 15, 1 / 30, 1 / 100, 1 / 1000])
def test_discretised_closed_loop_matches_the_design_to_second_order(dt):
    poly = CompensatorDesign().polynomial()
    comp = GPICompensator(poly)
    Phi, _, _ = comp._hold(dt)
    assert np.allclose(Phi, expm(comp.A * dt), rtol=1e-12, atol=1e-14)
    designed = np.real(np.poly(np.exp(np.roots(poly) * dt)))
    sampled = np.poly(sampled_loop(comp, dt))
    # The sampled loop's characteristic polynomial is the designed one mapped by z = e^(s dt)
    # up to O(dt^2) (the constant is about 47 for the paper's poles), and it is stable.
    assert np.abs(sampled - designed).max() < 50 * dt * dt
    assert np.abs(np.linalg.eigvals(sampled_loop(comp, dt))).max() < 1.0


@pytest.mark.parametrize("injection", ["integral", "plain"])
@pytest.mark.parametrize("model", ["paper", "input"])
def test_observer_error_polynomial_is_the_designed_one(injection, model):
    design = ObserverDesign(injection=injection, model=model)
    ctrl = UnicycleController(UnicycleConfig(observer=design), rose())
    obs = ctrl.observer
    n, p, m = design.orders()
    assert (obs.n, obs.p, obs.m) == (n, p, m)
    assert np.allclose(np.poly(obs.F), design.polynomial(), rtol=1e-9)
    dt = 1 / 30
    z = np.sort_complex(np.linalg.eigvals(obs.transition(dt)))
    assert np.allclose(z, np.sort_complex(np.exp(np.roots(design.polynomial()) * dt)),
                       atol=1e-9)


def test_paper_observer_is_eq_34():
    design = ObserverDesign(model="paper")
    assert design.orders() == (1, 2, 1)
    # (s^2 + 2 (1.8)(3) s + 9)(s^2 + 2 (2.3)(4) s + 16)
    assert np.allclose(design.polynomial(), np.polymul([1, 10.8, 9], [1, 18.4, 16]))


def _wheels(u1, u2, R, L):
    return np.array([u1 - L * u2 / 2, u1 + L * u2 / 2]) / R


@pytest.mark.parametrize("policy", SATURATION_POLICIES)
def test_every_policy_fits_the_pair_and_leaves_a_fitting_pair_alone(policy):
    R, L, W = 0.033, 0.105, 4.0
    assert limit_wheels(policy, 0.05, 0.3, R, L, W) == (0.05, 0.3, False)
    for u1, u2 in ((0.2, 1.0), (0.1, 10.0), (-0.12, -3.0), (0.0, 5.0)):
        a1, a2, sat = limit_wheels(policy, u1, u2, R, L, W)
        assert sat
        assert np.max(np.abs(_wheels(a1, a2, R, L))) == pytest.approx(W)


def test_turn_first_keeps_the_speed_and_cuts_the_turn():
    R, L, W = 0.033, 0.105, 4.0
    u1, u2, _ = limit_wheels("turn_first", 0.1, 3.0, R, L, W)
    assert u1 == 0.1 and 0 < u2 < 3.0
    # Speed alone beyond the limit: drive straight at the limit.
    u1, u2, _ = limit_wheels("turn_first", 0.2, 1.0, R, L, W)
    assert u1 == pytest.approx(W * R) and u2 == 0.0


def test_clip_and_curvature():
    R, L, W = 0.033, 0.105, 4.0
    u1, u2, _ = limit_wheels("clip", 0.1, 3.0, R, L, W)
    left, right = _wheels(u1, u2, R, L)
    assert right == pytest.approx(W)
    assert left == pytest.approx(_wheels(0.1, 3.0, R, L)[0])  # the other wheel untouched
    u1, u2, _ = limit_wheels("curvature", 0.1, 3.0, R, L, W)
    assert u2 / u1 == pytest.approx(30.0)


def test_shift_keeps_the_turn_rate_and_shifts_the_pair():
    R, L, W = 0.033, 0.105, 4.0
    u1, u2, sat = limit_wheels("shift", 0.2, 1.0, R, L, W)
    assert sat and u2 == 1.0
    assert np.max(np.abs(_wheels(u1, u2, R, L))) == pytest.approx(W)
    # Turning alone beyond the limit: spin at the limit, no forward motion.
    u1, u2, sat = limit_wheels("shift", 0.1, 10.0, R, L, W)
    assert sat and u1 == 0.0 and L * u2 / (2 * R) == pytest.approx(W)


def drive(ctrl, steps, seed=0, drop_every=7, vectorised=False):
    """Feed a controller a noisy, jittery, lossy measurement sequence of a robot that
    sits on the reference: returns the commands. `vectorised` evaluates the reference for
    all times in one call and hands it to each step, as `gpibot replay` does."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(1 / 30 + rng.normal(0, 0.003, steps))
    seen = ctrl.trajectory.derivatives(t - 0.05, 0)[..., 0] + rng.normal(0, 0.002, (steps, 2))
    age = 0.05 + rng.normal(0, 0.002, steps)
    reference = (ctrl.trajectory.derivatives(t + ctrl.command_delay_s, 2) if vectorised
                 else [None] * steps)
    return [ctrl.step(float(t[k]), None if k % drop_every == 3 else seen[k], float(age[k]),
                      reference[k]) for k in range(steps)]


def same_commands(a, b):
    for ca, cb in zip(a, b, strict=True):
        assert ca.wheel_speeds == cb.wheel_speeds and ca.pulses == cb.pulses
        assert np.array_equal(ca.position, cb.position)
        assert np.array_equal(ca.velocity, cb.velocity)
        assert np.array_equal(ca.reference, cb.reference)
    return True


@pytest.mark.parametrize("config", [UnicycleConfig(), paper_design(UnicycleConfig())],
                         ids=["default", "paper"])
def test_replay_is_bit_for_bit(config):
    a = drive(UnicycleController(config, rose()), 300)
    b = drive(UnicycleController(config, rose()), 300)
    assert same_commands(a, b)
    assert any(c.mode == "run" for c in a)


DELAYED = UnicycleConfig(conditions=LoopConditions(command_delay_s=0.125))


@pytest.mark.parametrize("config", [UnicycleConfig(), DELAYED], ids=["now", "delayed"])
@pytest.mark.parametrize("trajectory", [rose(), Line(t1=1.0, t2=8.0)], ids=["rose", "line"])
def test_a_reference_evaluated_ahead_gives_the_same_commands(trajectory, config):
    # gpibot replay evaluates the whole log's reference in one vectorised call; the live loop
    # evaluates one time per step. The commands must not differ in the last bit.
    live = drive(UnicycleController(config, trajectory), 400)
    ahead = drive(UnicycleController(config, trajectory), 400, vectorised=True)
    assert same_commands(live, ahead)
    assert sum(c.mode == "run" for c in live) > 100


def test_a_repeated_frame_time_is_a_step_of_zero_length():
    # A log or a camera can deliver two frames with the same (quantised) time.
    ctrl = UnicycleController(UnicycleConfig(), rose())
    cmds = drive(ctrl, 200)
    t, again = cmds[-1].t, ctrl.step(cmds[-1].t, cmds[-1].position, 0.05)
    assert again.t == t and again.mode == "run" and np.all(np.isfinite(again.wheel_speeds))
    later = ctrl.step(t + 1 / 30, again.position, 0.05)
    assert later.mode == "run" and np.all(np.isfinite(later.wheel_speeds))


def test_a_bad_reference_is_a_signal_error():
    ctrl = UnicycleController(UnicycleConfig(), rose())
    with pytest.raises(SignalError, match="reference must be 2 x 3"):
        ctrl.step(0.0, np.array([0.75, 0.75]), 0.0, np.zeros((2, 2)))
    with pytest.raises(SignalError, match="reference must be 2 x 3"):
        ctrl.step(0.0, np.array([0.75, 0.75]), 0.0, np.full((2, 3), np.nan))


def test_waits_for_a_first_measurement_then_runs_through_lost_frames():
    ctrl = UnicycleController(UnicycleConfig(), rose())
    first = ctrl.step(0.0, None)
    assert first.mode == "waiting" and first.pulses == ctrl.servo.stop_pulses
    cmds = drive(ctrl, 240, drop_every=2)  # every other frame lost
    modes = [c.mode for c in cmds]
    # It waits at rest until the rose's ramp is under way, then runs through the losses.
    assert modes[0] == "waiting" and set(modes[modes.index("run"):]) == {"run"}
    assert all(np.all(np.isfinite(c.position)) for c in cmds)


def test_stop_parks_at_once_and_reset_starts_again():
    ctrl = UnicycleController(UnicycleConfig(), rose())
    drive(ctrl, 60)
    ctrl.stop()
    c = ctrl.step(10.0, np.array([0.75, 0.76]), 0.05)
    assert c.mode == "stopped" and c.wheel_speeds == (0.0, 0.0)
    assert c.pulses == ctrl.servo.stop_pulses
    ctrl.reset()
    assert ctrl.step(10.1, np.array([0.75, 0.76]), 0.05).mode == "run"


def test_parks_at_the_end_of_a_rest_to_rest_move():
    line = Line((0.2, 0.2), (0.3, 0.2), t1=0.5, t2=10.0)
    ctrl = UnicycleController(UnicycleConfig(), line)
    cmd = None
    for k in range(400):
        t = k / 30
        cmd = ctrl.step(t, line.derivatives(t, 0)[:, 0], 0.0)
    assert cmd.mode == "rest" and cmd.wheel_speeds == (0.0, 0.0)


@pytest.mark.parametrize("bad", [dict(t=math.nan, measurement=None),
                                 dict(t=1.0, measurement=np.array([np.nan, 0.0])),
                                 dict(t=1.0, measurement=np.zeros(3)),
                                 dict(t=1.0, measurement=None, age=-0.1)])
def test_bad_input_is_a_signal_error(bad):
    ctrl = UnicycleController(UnicycleConfig(), rose())
    ctrl.step(0.0, np.array([0.75, 0.75]))
    with pytest.raises(SignalError):
        ctrl.step(**bad)


def test_time_must_not_go_backwards():
    ctrl = UnicycleController(UnicycleConfig(), rose())
    ctrl.step(1.0, np.array([0.75, 0.75]))
    with pytest.raises(SignalError, match="non-decreasing"):
        ctrl.step(0.5, np.array([0.75, 0.75]))


def test_wheel_limit_beyond_the_servo_map_is_refused():
    with pytest.raises(DesignError, match="servo map"):
        UnicycleController(replace(UnicycleConfig(), wheel_speed_limit_rad_s=6.0), rose())


def test_waits_at_rest_until_the_reference_moves():
    line = Line((0.2, 0.2), (1.0, 0.2), t1=3.0, t2=30.0)
    ctrl = UnicycleController(UnicycleConfig(), line)
    modes = []
    for k in range(600):
        t = k / 30
        modes.append(ctrl.step(t, line.derivatives(t, 0)[:, 0] + 0.003, 0.0).mode)
    first_run = modes.index("run") / 30
    # Not before t1, and once the reference is start_speed_m_s fast (or 1 cm along).
    assert first_run > 3.0
    speed = np.hypot(*line.derivatives(first_run, 1)[:, 1])
    moved = np.hypot(*(line.derivatives(first_run, 0)[:, 0] - (0.2, 0.2)))
    assert speed >= UnicycleConfig().start_speed_m_s or moved >= 0.01
    before = first_run - 1 / 30
    assert np.hypot(*line.derivatives(before, 1)[:, 1]) < UnicycleConfig().start_speed_m_s
    assert set(modes[:int(first_run * 30)]) == {"waiting"}


def delayed_robot(delay_s: float, predicted_s: float, frames: int = 900, seed: int = 1
                  ) -> float:
    """Mean tracking error (mm, after 15 s) of a unicycle whose commands reach its wheels
    `delay_s` after each step and then act through a 65 ms first-order servo lag, seen by a
    30 fps camera 50 ms late with 0.5 mm noise, under the paper's gains; the controller is
    told the command delay is `predicted_s`."""
    rng = np.random.default_rng(seed)
    trajectory = rose()
    ctrl = UnicycleController(
        UnicycleConfig(gains="paper", conditions=LoopConditions(command_delay_s=predicted_s)),
        trajectory)
    dt, sub, lag, age = 1 / 30, 4, 0.065, 0.05
    x, y, th = trajectory.start_pose()
    path, pending, errors = [(x, y)], [], []
    wanted = (0.0, 0.0)
    v = w = 0.0
    for k in range(frames):
        t = k * dt
        seen = np.array(path[max(0, round((t - age) / dt))]) + rng.normal(0, 0.0005, 2)
        cmd = ctrl.step(t, seen, age)
        pending.append((t + delay_s, (cmd.u1, cmd.u2)))
        for i in range(sub):
            while pending and pending[0][0] <= t + i * dt / sub + 1e-12:
                wanted = pending.pop(0)[1]
            a = -math.expm1(-dt / sub / lag)
            v, w = v + (wanted[0] - v) * a, w + (wanted[1] - w) * a
            x, y, th = (x + v * math.cos(th) * dt / sub, y + v * math.sin(th) * dt / sub,
                        th + w * dt / sub)
        path.append((x, y))
        if t + dt > 15:
            errors.append(math.dist((x, y), trajectory.derivatives(t + dt, 0)[:, 0]))
    return 1e3 * float(np.mean(errors))


def test_a_predicted_command_delay_tracks_as_well_as_no_delay():
    # 200 ms between a step and the wheels (a Bluetooth link's round trip, less the reply's
    # way back): unpredicted, it eats the loop's phase margin and the robot swings; predicted
    # (docs/math/latency.md), it tracks within 15 % of a robot without the delay.
    undelayed = delayed_robot(0.0, 0.0)
    unpredicted, predicted = delayed_robot(0.2, 0.0), delayed_robot(0.2, 0.2)
    assert predicted < 1.15 * undelayed
    assert unpredicted > 5 * predicted
