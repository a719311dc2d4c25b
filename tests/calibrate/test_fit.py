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
)
from gpibot.calibrate.model import COMMAND_PULSES, Plant, WheelCurve, predict, radius_ratio, track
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
    x, y, th = predict(tr, np.zeros(tp.size, dtype=int), np.zeros(1), np.array([0.75]),
                       np.array([0.75]), np.array([0.3]), tp)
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
