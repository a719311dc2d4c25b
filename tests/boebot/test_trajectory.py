"""Reference trajectories: exact derivatives, start at rest, the feasibility check."""

import numpy as np
import pytest

from gpibot.control import trajectory as tr
from gpibot.control.unicycle import UnicycleConfig

LIMITS = UnicycleConfig().limits((0.0, 1.5, 0.0, 1.5))
ALL = [tr.rose(), tr.lemniscate(), tr.circle(), tr.Line()]


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_derivatives_are_exact(traj):
    # Each derivative is the time derivative of the one before it: compare with a central
    # difference of the exact values (truncation O(h^2), rounding O(eps / h)).
    t = np.linspace(0.3, traj.horizon - 0.3, 400)
    h = 2e-5 * traj.horizon
    d = traj.derivatives(t, 3)
    diff = (traj.derivatives(t + h, 3) - traj.derivatives(t - h, 3)) / (2 * h)
    for j in range(3):
        scale = np.abs(d[..., j + 1]).max() + 1e-12
        assert np.abs(diff[..., j] - d[..., j + 1]).max() < 1e-5 * scale


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_one_time_equals_many_times(traj, order):
    # The live controller asks for one time per step (plain floats); a replay asks for all
    # of a log's times at once. Both must give the same numbers bit for bit, or the replay
    # would not reproduce the logged commands exactly. Controller times lie on a 2^-10 s
    # grid: all of it over the first 12 s (the phase ramp, the line's start), and a sweep
    # over the rest.
    t = np.concatenate((np.arange(12 * 1024) / 1024,
                        np.linspace(0.0, traj.horizon + 5.0, 997)))
    many = traj.derivatives(t, order)
    one = np.array([traj.derivatives(float(tj), order) for tj in t])
    assert one.shape == many.shape == (len(t), 2, order + 1)
    assert np.array_equal(one, many)


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_starts_at_rest_on_its_start_pose(traj):
    d = traj.derivatives(0.0, 3)
    assert np.all(d[:, 1:] == 0.0)
    x, y, th = traj.start_pose()
    assert (x, y) == (d[0, 0], d[1, 0])
    # The departure heading is where the reference goes first.
    t = np.linspace(0.0, traj.horizon, 20001)
    v = traj.derivatives(t, 1)[..., 1]
    later = v[np.argmax(np.hypot(v[:, 0], v[:, 1]) > 1e-4)]
    assert np.dot(later / np.linalg.norm(later), [np.cos(th), np.sin(th)]) > 0.99


def test_rose_is_the_papers_rose():
    A, c, w, eta = 0.5, (0.7, 0.8), 0.07, 0.3
    r = tr.rose(A, c, w, eta, ramp_s=2.0)
    t = np.linspace(5.0, 60.0, 50)
    phi = r.phase(t, 0)[..., 0]
    # After the ramp the phase runs at omega exactly: phi = omega (t - ramp + integral of rho).
    assert np.allclose(np.diff(phi) / np.diff(t), w)
    p = r.derivatives(t, 0)[..., 0]
    assert np.allclose(p[:, 0], c[0] + A * np.sin(3 * phi + eta) * np.sin(2 * phi + eta))
    assert np.allclose(p[:, 1], c[1] + A * np.sin(3 * phi + eta) * np.cos(2 * phi + eta))


def test_wheel_speeds_follow_from_flatness():
    # A circle of radius r at speed v: u1 = v, u2 = v / r.
    c = tr.circle(radius=0.4, omega=0.2, ramp_s=1.0)
    d = c.derivatives(np.array([5.0, 20.0]), 2)
    w = tr.wheel_speeds(d, 0.033, 0.105)
    v, u2 = 0.4 * 0.2, 0.2
    assert np.allclose(w[:, 0], (v - 0.105 * u2 / 2) / 0.033)
    assert np.allclose(w[:, 1], (v + 0.105 * u2 / 2) / 0.033)


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_defaults_are_accepted_with_margin(traj):
    report = tr.check_feasible(traj, LIMITS)
    assert report.margin > 1.1
    assert report.peak_wheel_speed_rad_s < LIMITS.wheel_speed_rad_s


def test_too_fast_rose_is_refused_with_where_and_the_largest_omega():
    fast = tr.rose(omega=0.08)
    with pytest.raises(tr.TrajectoryError) as err:
        tr.check_feasible(fast, LIMITS)
    msg = str(err.value)
    assert "wheel speed" in msg and "reference_headroom" in msg
    assert "t=" in msg and "x=" in msg and "y=" in msg
    omega_max = float(msg.split("largest omega that fits is ")[1].split()[0])
    # The suggestion is exact (wheel speeds scale with omega): just below it passes, just
    # above it fails.
    tr.check_feasible(tr.rose(omega=omega_max * 0.999), LIMITS)
    with pytest.raises(tr.TrajectoryError):
        tr.check_feasible(tr.rose(omega=omega_max * 1.01), LIMITS)


def test_too_short_line_is_refused_with_the_shortest_duration():
    with pytest.raises(tr.TrajectoryError, match="shortest move that fits takes") as err:
        tr.check_feasible(tr.Line(t1=2.0, t2=12.0), LIMITS)
    t_min = float(str(err.value).split("takes ")[1].split()[0])
    tr.check_feasible(tr.Line(t1=2.0, t2=2.0 + t_min * 1.001), LIMITS)


def test_a_rose_outside_the_arena_is_refused():
    with pytest.raises(tr.TrajectoryError, match="leaves the arena"):
        tr.check_feasible(tr.rose(amplitude=0.8, omega=0.02), LIMITS)
    tr.check_feasible(tr.rose(amplitude=0.8, omega=0.02), LIMITS.__class__(
        LIMITS.wheel_radius_m, LIMITS.wheelbase_m, LIMITS.wheel_speed_rad_s, None))


@pytest.mark.parametrize("bad", [dict(omega=0.0), dict(amplitude=-1.0), dict(ramp_s=0.0)])
def test_bad_parameters_are_design_errors(bad):
    with pytest.raises(tr.DesignError):
        tr.rose(**bad)


def test_order_beyond_three_is_refused():
    with pytest.raises(tr.DesignError, match="order"):
        tr.rose().derivatives(1.0, 4)


def test_curvature_is_checked_and_independent_of_speed():
    tight = tr.circle(radius=0.05, omega=0.5)
    with pytest.raises(tr.TrajectoryError, match="curvature of 20 1/m") as err:
        tr.check_feasible(tight, LIMITS)
    assert "max_curvature_per_m" in str(err.value) and "make the curve larger" in str(err.value)
    c = tr.circle(radius=0.4, omega=0.2, ramp_s=1.0)
    d = c.derivatives(np.array([5.0, 20.0]), 2)
    assert np.allclose(tr.curvature(d), 1 / 0.4)
