"""The inverse servo map, the simulated Boe-Bot and its camera."""

import math
from dataclasses import replace

import numpy as np
import pytest

from gpibot.control.servo_map import ServoMap, ServoMapConfig, WheelMap, fit, nominal_table
from gpibot.errors import DesignError, SignalError
from gpibot.plants.boebot import BoeBot, BoeBotParams, CameraParams, OverheadCamera, ServoParams


def test_nominal_map_is_mirrored_and_inverts_its_table():
    m = ServoMap(ServoMapConfig())
    assert m.stop_pulses == (750, 750)
    left, right = m.pulses(2.0, 2.0)
    assert left > 750 > right and left - 750 == 750 - right  # forward: left up, right down
    for w in (-4.0, -1.0, 0.3, 1.0, 4.0):
        p = m.left.pulse(w)
        # Within one pulse unit (the quantisation) of the table's own speed.
        assert abs(m.left.speed(p) - w) <= abs(m.left.speed(p + 1) - m.left.speed(p)) + 1e-9
    assert m.max_speed_rad_s == pytest.approx(4.9413)


def test_deadband_is_jumped_not_swallowed():
    # Measured table with a deadband 746..754: a small forward speed maps past 754.
    pulses = (650, 700, 746, 750, 754, 800, 850)
    speeds = (-5.0, -4.0, 0.0, 0.0, 0.0, 4.0, 5.0)
    w = WheelMap(pulses, speeds, "left")
    assert w.stop == 750
    assert w.pulse(0.0) == 750
    assert 754 < w.pulse(0.2) < 760
    assert 740 < w.pulse(-0.2) < 746


@pytest.mark.parametrize("speeds", [(1.0, 0.5, 2.0), (0.1, 0.2, 0.3), (-1.0, 1.0, 1.0)])
def test_bad_tables_are_design_errors(speeds):
    with pytest.raises(DesignError):
        WheelMap((700, 750, 800), speeds, "left")


def test_a_table_with_the_wrong_mounting_is_refused():
    p, w = nominal_table(-1)
    with pytest.raises(DesignError, match="mirrored"):
        ServoMap(ServoMapConfig(left_pulses=p, left_speeds_rad_s=w))


def test_fit_recovers_a_noisy_transfer_curve():
    rng = np.random.default_rng(3)
    truth = ServoParams(stop_pulse=753.0, top_speed_rad_s=5.0, deadband_units=3.0)
    pulses = np.repeat(np.arange(650, 851, 5), 3)
    speeds = np.array([truth.speed(p - 753.0) for p in pulses]) + rng.normal(0, 0.03,
                                                                            pulses.size)
    table = fit(pulses, speeds, step=5)
    w = WheelMap(*table, "left")
    assert abs(w.stop - 753.0) <= 3.0
    for target in (-3.0, 1.0, 3.5):
        assert truth.speed(w.pulse(target) - 753.0) == pytest.approx(target, abs=0.15)


IDEAL = BoeBotParams(wheel_radius_left_m=0.033, wheel_radius_right_m=0.033, wheelbase_m=0.105,
                     left=ServoParams(), right=ServoParams(), slip_std=0.0)


def test_forward_pulses_drive_forward_and_stop_pulses_stop():
    bot = BoeBot(IDEAL, seed=0, pose0=(0.0, 0.0, math.pi / 2))
    bot.apply_pulses(850, 650)
    bot.advance(2.0)
    x, y, th = bot.pose
    top = ServoParams().speed(100) * 0.033
    assert y == pytest.approx(2.0 * top, rel=0.05) and abs(x) < 1e-9
    assert th == pytest.approx(math.pi / 2)
    bot.apply_pulses(750, 750)
    bot.advance(1.0)  # the lag dies out
    before = bot.pose
    bot.advance(1.0)
    assert bot.pose == pytest.approx(before, abs=1e-9)


def test_default_robot_is_mistrimmed_and_curves():
    bot = BoeBot(BoeBotParams(), seed=1)
    bot.apply_pulses(750, 750)  # nominal stop, but the servos' real stops are 752 / 747.5
    bot.advance(5.0)
    assert math.hypot(*bot.pose[:2]) > 0.01 or abs(bot.pose[2]) > 0.05
    straight = BoeBot(BoeBotParams(slip_std=0.0), seed=1)
    straight.apply_pulses(800, 700)
    straight.advance(5.0)
    assert abs(straight.pose[2]) > 0.05  # the same command on both sides does not go straight


def test_slip_noise_is_seeded():
    poses = []
    for seed in (5, 5, 6):
        bot = BoeBot(BoeBotParams(), seed=seed)
        bot.apply_pulses(800, 700)
        for _ in range(100):
            bot.advance(0.02)
        poses.append(bot.pose)
    assert poses[0] == poses[1] != poses[2]


def test_mean_slip_is_what_the_wheels_covered_beyond_their_servos():
    """Two identical wheels driven straight, slowly and then three times as fast: the heading
    turns by the difference of their slips over the ground they covered, which weighs the
    fast part three times as much as a time average would."""
    bot = BoeBot(replace(IDEAL, slip_std=0.05), seed=11)
    assert bot.mean_slip == (0.0, 0.0)
    lag, slow, fast = ServoParams().lag_s, ServoParams().speed(6), ServoParams().speed(18)
    for d, seconds in ((6, 12.5), (18, 12.5)):  # slow, so that the robot stays nearly straight
        bot.apply_pulses(750 + d, 750 - d)
        for _ in range(round(seconds / 0.005)):
            bot.advance(0.005)
    # Each wheel's ground without slip (m): through its lag from rest, the lag's deficit at
    # the last speed.
    ground = 0.033 * (slow * 12.5 + fast * 12.5 - lag * fast)
    left, right = bot.mean_slip
    assert 0.001 < abs(right - left) < 0.05
    assert bot.pose[2] == pytest.approx(ground * (right - left) / IDEAL.wheelbase_m, rel=0.05)


@pytest.mark.parametrize("pulses", [(599, 750), (750, 901), (750.5, 750), (True, 750)])
def test_out_of_range_pulses_are_signal_errors(pulses):
    with pytest.raises(SignalError):
        BoeBot(IDEAL, seed=0).apply_pulses(*pulses)


def test_trimmed_pulses_beyond_the_command_range_are_real_pulses():
    # The firmware adds the trim after clamping the command: 850 + 20 is what P13 carries.
    bot = BoeBot(IDEAL, seed=0)
    bot.apply_pulses(870, 630)
    bot.advance(1.0)
    assert bot.pose[0] > 0


def test_camera_timeline_rate_latency_and_drops():
    cam = OverheadCamera(CameraParams(fps=20.0, drop_probability=0.1, latency_s=0.1), seed=2)
    f = cam.timeline(100.0)
    assert abs(len(f.exposed) - 2000) <= 3
    assert np.all(np.diff(f.delivered) >= 0) and np.all(f.delivered >= f.exposed)
    assert np.median(f.delivered - f.exposed) == pytest.approx(0.1, abs=0.002)
    assert 0.08 < f.dropped.mean() < 0.12 and not f.dropped[0]


def test_camera_noise_is_pixels_times_scale():
    cam = OverheadCamera(replace(CameraParams(), noise_px=0.5, m_per_px=0.004), seed=0)
    m = np.array([cam.measure((1.0, 2.0, 0.0)) for _ in range(4000)])
    assert np.allclose(m.mean(axis=0), (1.0, 2.0), atol=1e-4)
    assert np.allclose(m.std(axis=0), 0.002, rtol=0.05)
