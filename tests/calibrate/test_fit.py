"""The plant fit on tracks the model itself makes (no camera): recovery, refusals."""

import numpy as np
import pytest

from gpibot.calibrate.fit import (
    NotIdentifiableError,
    Observations,
    check_identifiable,
    clustered_covariance,
    fit_plant,
    plant_ratio,
    supported_pulses,
    windows,
)
from gpibot.calibrate.model import (
    COMMAND_PULSES,
    Plant,
    WheelCurve,
    aligned,
    radius_ratio,
    track,
)
from gpibot.calibrate.programme import programme

TRUE = Plant(WheelCurve(1, 745.3, 2.5, 5.4, 5.1, 36.0, 0.045),
             WheelCurve(-1, 757.8, 1.5, 4.6, 4.8, 51.0, 0.095), 0.1085, 0.033)


def _observe(steps, seed=0, noise_m=3e-4, noise_rad=0.005):
    """Commands every 20 ms along the programme, poses at 30 fps with noise."""
    t_cmd, left, right, t = [], [], [], 0.0
    for s in steps:
        for _ in range(round(s.seconds / 0.02)):
            t_cmd.append(t)
            left.append(s.left)
            right.append(s.right)
            t += 0.02
    t_cmd, left, right = np.array(t_cmd), np.array(left), np.array(right)
    tr = track(TRUE, t_cmd, left, right, 0.0, t)
    tp = np.arange(0.01, t - 0.05, 1 / 30)
    # The track put down at (0.75, 0.75) m heading 0.3 rad.
    c, s, h = (np.interp(tp, tr.t, v) for v in (tr.cos_int, tr.sin_int, tr.heading))
    x = 0.75 + np.cos(0.3) * c - np.sin(0.3) * s
    y = 0.75 + np.sin(0.3) * c + np.cos(0.3) * s
    th = 0.3 + h
    rng = np.random.default_rng(seed)
    return Observations(t_cmd, left.astype(float), right.astype(float), tp,
                        x + noise_m * rng.standard_normal(tp.size),
                        y + noise_m * rng.standard_normal(tp.size),
                        th + noise_rad * rng.standard_normal(tp.size))


def test_fit_recovers_the_plant_within_its_intervals_and_the_acceptance_bounds():
    fit = fit_plant(_observe(programme(0.8)), 0.033, 0.105)
    for side in ("left", "right"):
        got, true = getattr(fit.plant, side), getattr(TRUE, side)
        assert abs(got.stop_pulse - true.stop_pulse) < 0.3
        assert abs(got.lag_s - true.lag_s) < 0.1 * true.lag_s
        grid = np.arange(650, 851)
        top = max(true.top_forward_rad_s, true.top_reverse_rad_s)
        assert np.max(np.abs(got.speed(grid) - true.speed(grid))) < 0.02 * top
        lo, hi = fit.interval(f"{side}.stop_pulse")
        assert lo < got.stop_pulse < hi and hi - lo < 1.0
    assert abs(fit.plant.wheelbase_m - TRUE.wheelbase_m) < 0.002
    assert fit.position_rms_mm < 0.6
    assert abs(fit.radius_ratio - plant_ratio(TRUE)) < fit.ratio_half_width < 0.01
    # The programme runs every wheel over the whole command range.
    assert fit.supported == {"left": (650, 850), "right": (650, 850)}


def test_radius_ratio_is_the_ratio_of_mean_ground_speeds_over_the_command_range():
    left = TRUE.left.speed(COMMAND_PULSES)
    assert radius_ratio(left, 1.02 * left) == pytest.approx(1.02)
    assert radius_ratio(left, -left[::-1]) == pytest.approx(1.0)


def test_window_correlated_errors_widen_the_intervals_as_much_as_they_should():
    """A mean from 40 windows of 30 samples, each window sharing one offset: the samples
    are not 1200 independent ones but 40, and the jackknife over windows says so."""
    rng = np.random.default_rng(3)
    windows = np.repeat(np.arange(40), 30)
    spread = []
    for _ in range(200):
        fun = rng.standard_normal(40)[windows] + 0.1 * rng.standard_normal(windows.size)
        fun -= fun.mean()  # residuals at the least-squares mean
        spread.append(clustered_covariance(np.ones((windows.size, 1)), fun, windows)[0, 0])
    # The mean of 40 window offsets of variance 1 (plus a little) has variance 1/40.
    assert np.median(spread) == pytest.approx(1 / 40, rel=0.15)


def test_supported_pulses_are_the_range_held_all_but_a_percent_of_the_time():
    t = np.arange(0, 100.0, 1.0)
    left = np.where(t < 99, 760.0, 850.0)  # 850 for the last second of 100: not supported
    poses = np.arange(0, 101.0)
    obs = Observations(t, left, np.full(t.size, 740.0), poses, poses, poses, poses)
    assert supported_pulses(obs) == {"left": (760, 760), "right": (740, 740)}


def test_one_direction_only_is_refused_with_the_reason():
    forward = [s for s in programme(0.8) if s.left >= 750 and s.right >= 750]
    with pytest.raises(NotIdentifiableError, match="one direction only: the left wheel"):
        check_identifiable(_observe(forward))


def test_too_few_speeds_are_refused_with_the_reason():
    steps = 3 * [s for s in programme(0.8) if s.label in ("spin +100", "spin -100")]
    with pytest.raises(NotIdentifiableError, match="too few speeds: the left wheel held 2"):
        check_identifiable(_observe(steps))


def test_a_track_without_heading_is_refused():
    obs = Observations.build([(0.0, 0.03, 750, 750), (0.1, 0.13, 800, 800)],
                             [(0.1 * k, 0.7, 0.7, None) for k in range(100)])
    with pytest.raises(NotIdentifiableError, match="heading"):
        check_identifiable(obs)


def _spin_track():
    t_cmd = np.arange(0.0, 3.0, 0.02)
    left = np.where(t_cmd < 1.5, 830.0, 700.0)
    return track(TRUE, t_cmd, left, np.full(t_cmd.size, 790.0), 0.0, 3.0)


def test_aligned_places_each_window_by_its_own_rigid_motion():
    tr = _spin_track()
    t = np.arange(0.02, 2.98, 1 / 30)
    group = windows(t)
    c, s, h = (np.interp(t, tr.t, v) for v in (tr.cos_int, tr.sin_int, tr.heading))
    # Each window put down somewhere else: rotated by 0.2 rad per window, shifted 5 cm.
    phi = 0.2 * group - 1.0
    x = 0.05 * group + np.cos(phi) * c - np.sin(phi) * s
    y = 0.3 + np.sin(phi) * c + np.cos(phi) * s
    px, py, pth = aligned(tr, group, t, x, y, h + phi, 0.05)
    assert np.max(np.abs(px - x)) < 1e-9 and np.max(np.abs(py - y)) < 1e-9
    assert np.max(np.abs(pth - (h + phi))) < 1e-9


def test_aligned_rotation_is_the_least_squares_one():
    """With noisy poses the rotation and shift minimise position plus weighted heading
    errors: no other rigid motion of the window fits its poses better."""
    from scipy.optimize import minimize

    tr = _spin_track()
    t = np.arange(0.02, 0.98, 1 / 30)
    rng = np.random.default_rng(7)
    c, s, h = (np.interp(t, tr.t, v) for v in (tr.cos_int, tr.sin_int, tr.heading))
    x = 0.4 + np.cos(0.5) * c - np.sin(0.5) * s + 1e-3 * rng.standard_normal(t.size)
    y = 0.2 + np.sin(0.5) * c + np.cos(0.5) * s + 1e-3 * rng.standard_normal(t.size)
    th = h + 0.5 + 0.02 * rng.standard_normal(t.size)
    weight = 0.05

    def cost(p):
        cp, sp = np.cos(p[0]), np.sin(p[0])
        return (np.sum((p[1] + cp * c - sp * s - x) ** 2) + np.sum((p[2] + sp * c + cp * s - y)
                ** 2) + weight ** 2 * np.sum((h + p[0] - th) ** 2))

    px, py, pth = aligned(tr, np.zeros(t.size, dtype=int), t, x, y, th, weight)
    mine = np.sum((px - x) ** 2) + np.sum((py - y) ** 2) + weight ** 2 * np.sum((pth - th) ** 2)
    best = minimize(cost, [0.0, 0.0, 0.0], method="Nelder-Mead",
                    options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 20000}).fun
    assert mine <= best * (1 + 1e-6)
    assert mine == pytest.approx(best, rel=1e-4)
