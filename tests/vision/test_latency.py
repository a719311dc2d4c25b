"""The camera latency estimator, on recorded traces made up here (no threads, no clock)."""

from __future__ import annotations

import numpy as np
import pytest

from gpibot.vision.latency import (
    LatencyError,
    StepTrace,
    configured,
    robot_step_latency,
    step_fit,
)

LAG = 0.065
PERIOD = 1 / 30
EDGES = (10.0, 10.2, 10.4)
"""Forward, back, stop: when each command reaches the wheels (s)."""


def trace(latency_s: float, rng: np.random.Generator, *, speeds: tuple[float, ...] = (
          0.08, -0.078), noise_m: float = 2e-4, phase: float = 0.0,
          edges: tuple[float, ...] = EDGES, creep_m_s: float = 0.0) -> StepTrace:
    """The step of a robot with a first-order servo lag, filmed by a camera of that
    latency, its frames stamped from 0.1 s before the first command to 0.5 s after the
    last; the robot drifts at `creep_m_s` (m/s, along the step) all along, as an untrimmed
    one does at the stop pulse."""
    exposed = edges[0] - 0.1 - latency_s + phase + np.arange(0, edges[-1] - edges[0] + 0.6,
                                                             PERIOD)
    d = creep_m_s * (exposed - exposed[0])
    for v, start, end in zip(speeds, edges[:-1], edges[1:], strict=True):
        for edge, sign in ((start, 1), (end, -1)):
            u = np.maximum(exposed - edge, 0.0)
            d += sign * v * (u - LAG * (1 - np.exp(-u / LAG)))
    xy = np.column_stack([0.5 + d, 0.4 + 0.3 * d]) + rng.normal(0, noise_m, (exposed.size, 2))
    return StepTrace(edges, exposed + latency_s, xy)


@pytest.mark.parametrize("latency_s", [0.0, 0.08, 0.16, 0.3])
def test_the_step_gives_the_latency_within_4_ms_whatever_the_frame_phase(
        latency_s: float) -> None:
    rng = np.random.default_rng(3)
    for phase in np.linspace(0, PERIOD, 5, endpoint=False):
        fit = step_fit(trace(latency_s, rng, phase=phase), LAG)
        assert fit is not None
        assert fit.latency_s == pytest.approx(latency_s, abs=0.004)


def test_each_edge_gives_its_own_estimate_and_their_spread() -> None:
    rng = np.random.default_rng(4)
    est = robot_step_latency(trace(0.12, rng), LAG)
    assert est.source == "robot step"
    assert est.latency_s == pytest.approx(0.12, abs=0.003)
    assert len(est.samples) == 3 and all(abs(x - 0.12) < 0.008 for x in est.samples)
    assert 0 < est.spread_s < 0.005
    assert "robot step, 3 edges" in est.describe()


def test_an_edge_that_reached_the_wheels_later_than_reported_shows_in_the_spread() -> None:
    on_time = robot_step_latency(trace(0.12, np.random.default_rng(4)), LAG)
    late = trace(0.12, np.random.default_rng(4), edges=(10.0, 10.23, 10.4))
    est = robot_step_latency(StepTrace(EDGES, late.t, late.xy), LAG)
    others = est.samples[0], est.samples[2]
    assert est.samples[1] > max(others) + 0.005
    assert est.spread_s > 1.5 * on_time.spread_s


def test_a_robot_that_creeps_at_the_stop_pulse_gives_the_latency_all_the_same() -> None:
    # An untrimmed servo pair at the spread's edges: 15 mm/s of creep backwards, the step
    # driving forwards against it (35 mm/s over the ground) and backwards with it (80 mm/s),
    # the robot drifting away after the stop.
    rng = np.random.default_rng(7)
    est = robot_step_latency(trace(0.03, rng, speeds=(0.05, -0.065), creep_m_s=-0.015), LAG)
    assert est.latency_s == pytest.approx(0.03, abs=0.004)
    assert est.spread_s < 0.005


def test_a_track_the_fit_does_not_explain_is_refused_with_what_to_do() -> None:
    rng = np.random.default_rng(8)
    with pytest.raises(LatencyError, match=r"explains the track badly.*gpibot calibrate servos"
                                           r".*camera\.latency_s"):
        robot_step_latency(trace(0.05, rng, noise_m=4e-3), LAG)


def test_a_latency_beyond_a_webcams_is_refused() -> None:
    rng = np.random.default_rng(9)
    with pytest.raises(LatencyError, match="outside what a webcam gives"):
        robot_step_latency(trace(0.55, rng), LAG)


def test_a_robot_that_never_moves_is_a_clear_error() -> None:
    rng = np.random.default_rng(5)
    still = trace(0.1, rng, speeds=(0.0, 0.0))
    assert step_fit(still, LAG) is None
    with pytest.raises(LatencyError, match="not seen moving"):
        robot_step_latency(still, LAG)


def test_frames_that_start_after_the_first_command_are_not_a_step() -> None:
    rng = np.random.default_rng(6)
    full = trace(0.1, rng)
    late = full.t > EDGES[0]
    assert step_fit(StepTrace(EDGES, full.t[late], full.xy[late]), LAG) is None


def test_a_configured_latency_is_used_as_it_is() -> None:
    est = configured(0.05)
    assert (est.latency_s, est.spread_s, est.source) == (0.05, 0.0, "config")
    assert est.describe() == "50 ms (config)"
