"""The tracking law (eq. 6, 10, 11), the clutch (eq. 12) and the Bezier profile (3.4.1)."""

import numpy as np
import pytest
from scipy.linalg import expm

from gpibot.control.bezier import SMOOTH_ORDER, RestToRest
from gpibot.control.clutch import Clutch
from gpibot.control.observers import GPIObserver
from gpibot.control.polynomials import first_order, product
from gpibot.control.series import horner
from gpibot.control.tracking import TrackingLaw
from gpibot.errors import DesignError

CONTROL_POLY = product(first_order(1.0), first_order(2.0), first_order(3.0))
OBSERVER_POLY = product(*(first_order(p) for p in (10.0, 11.0, 12.0, 13.0, 14.0, 15.0)))


def test_tracking_error_polynomial_is_the_designed_one():
    # With exact phase variables, v = y*''' - kappa . e and y''' = v give e''' = -kappa . e.
    law = TrackingLaw(CONTROL_POLY)
    A = np.zeros((3, 3))
    for j in range(3):
        e = np.eye(3)[j]
        A[:, j] = [e[1], e[2], law(e, np.zeros(4))]  # column j: response to unit e^(j)
    assert np.allclose(np.poly(A), CONTROL_POLY)


def sampled_loop(dt: float, hold: str) -> np.ndarray:
    """The one-step map of plant y^(3) = v (v held), observer (n=3, p=3) and tracking law.

    Built column by column by running the real observer and law on each basis state, so it
    is the code under test, not a re-derivation. State: [y, y', y'', observer states].
    """
    law = TrackingLaw(CONTROL_POLY)
    aug = np.zeros((4, 4))
    aug[:3, :3] = np.eye(3, k=1)
    aug[2, 3] = 1.0
    E = expm(aug * dt)
    columns = []
    for basis in np.eye(9):
        x, xh = basis[:3], basis[3:]
        obs = GPIObserver(3, 3, OBSERVER_POLY, hold=hold)
        obs.reset(x[0])
        obs.state = xh.copy()
        v = law(np.array([x[0], xh[1], xh[2]]), np.zeros(4), xh[3])
        x_next = E[:3, :3] @ x + E[:3, 3] * v
        obs.step(dt, v, x_next[0])
        columns.append(np.concatenate([x_next, obs.state]))
    return np.array(columns).T


def controller_root_displacement(dt: float, hold: str) -> float:
    """Largest relative distance of a sampled loop's slow root from its designed root."""
    got = np.log(np.linalg.eigvals(sampled_loop(dt, hold)).astype(complex)) / dt
    return max(np.min(np.abs(got - r)) / abs(r) for r in np.roots(CONTROL_POLY))


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_sampled_closed_loop_tends_to_the_designed_roots(hold):
    # The observer alone is exact at any dt (test_observers). The whole sampled loop is not:
    # between samples the observer must assume how the measurement moved, and the
    # disturbance estimate absorbs whatever that assumption gets wrong. The controller's
    # roots converge on the design as dt shrinks; docs/math/discretisation.md quotes them.
    coarse, fine = (controller_root_displacement(dt, hold) for dt in (1e-3, 5e-4))
    assert fine < coarse < (0.01 if hold == "foh" else 0.06)


def test_first_order_hold_keeps_a_camera_rate_loop_stable():
    # At 30 fps the same design is unstable with a zero-order hold of the measurement.
    radius = {h: np.max(np.abs(np.linalg.eigvals(sampled_loop(1 / 30, h)))) for h in
              ("foh", "zoh")}
    assert radius["foh"] < 1.0 < radius["zoh"]


def test_continuous_closed_loop_has_the_controller_and_observer_roots():
    obs = GPIObserver(3, 3, OBSERVER_POLY)
    law = TrackingLaw(CONTROL_POLY)
    K_p = np.array([-law.kappa[0], 0, 0])
    K_o = np.array([0, -law.kappa[1], -law.kappa[2], -1.0, 0, 0])
    chain = np.eye(3, k=1)
    b = np.array([0, 0, 1.0])
    C = np.array([1.0, 0, 0])
    top = np.hstack([chain + np.outer(b, K_p), np.outer(b, K_o)])
    bottom = np.hstack([np.outer(obs.G[:, 1], C) + np.outer(obs.G[:, 0], K_p),
                        obs.F + np.outer(obs.G[:, 0], K_o)])
    A = np.vstack([top, bottom])
    assert np.allclose(np.poly(A), np.polymul(CONTROL_POLY, OBSERVER_POLY), rtol=1e-8)


def test_clutch_has_the_stated_shape():
    clutch = Clutch(eps=3.0, q=8)
    t = np.linspace(0, 4, 4001)
    s = clutch(t)
    assert s[0] == 0.0
    assert clutch(3.0) == 1.0 and clutch(10.0) == 1.0
    assert clutch(1.5) == pytest.approx(np.sin(np.pi / 4) ** 8)
    assert np.all(np.diff(s) >= 0)
    # sin^q rises like t^q: its first q-1 derivatives vanish at 0.
    small = 1e-3
    assert clutch(small) == pytest.approx((np.pi * small / 6.0) ** 8, rel=1e-5)
    # flat arrival at eps: the slope tends to zero from the left
    assert (clutch(3.0) - clutch(3.0 - 1e-4)) / 1e-4 < 1e-3


@pytest.mark.parametrize(("eps", "q"), [(0.0, 8), (-1.0, 8), (3.0, 7), (3.0, 0), (3.0, 2.5)])
def test_bad_clutch_is_refused(eps, q):
    with pytest.raises(DesignError, match="clutch"):
        Clutch(eps, q)


def test_bezier_reaches_its_ends_with_vanishing_derivatives():
    move = RestToRest(5.0, 10.0, 1.0, 0.6)
    d = move.derivatives(np.array([5.0, 10.0]), SMOOTH_ORDER + 1)
    assert d[0, 0] == 1.0
    assert d[1, 0] == pytest.approx(0.6, abs=1e-12)
    # Up to order 7 at both ends (the paper's "enough derivatives being zero").
    inside = RestToRest(0.0, 1.0, 0.0, 1.0)
    for k in range(1, SMOOTH_ORDER + 1):
        for tau in (0.0, 1.0):
            assert horner(inside._derivs[k], tau) == pytest.approx(0.0, abs=1e-6)
    assert horner(inside._derivs[SMOOTH_ORDER + 1], 0.0) != pytest.approx(0.0, abs=1.0)


def test_bezier_derivatives_are_exact():
    move = RestToRest(5.0, 10.0, 1.0, 0.6)
    t = np.linspace(5.2, 9.8, 13)
    h = 1e-4
    d = move.derivatives(t, 4)
    up, down = move.derivatives(t + h, 4), move.derivatives(t - h, 4)
    for k in range(1, 5):
        numeric = (up[:, k - 1] - down[:, k - 1]) / (2 * h)
        scale = np.max(np.abs(d[:, k]))
        assert np.allclose(d[:, k], numeric, rtol=1e-5, atol=1e-6 * scale)


def test_bezier_at_one_time_equals_bezier_at_many():
    # The controller evaluates one time per step with plain floats; plots and replays use
    # arrays. Both must give the same numbers, also at and beyond the ends.
    move = RestToRest(5.0, 10.0, 1.0, 0.6)
    t = np.concatenate(([0.0, 5.0, 10.0, 12.0], np.linspace(5.0, 10.0, 41)))
    many, integral = move.derivatives(t, 4), move.integral(t)
    for j, tj in enumerate(t):
        assert np.array_equal(move.derivatives(float(tj), 4), many[j])
        assert move.integral(float(tj)) == integral[j]


def test_bezier_is_monotone_and_constant_outside():
    move = RestToRest(5.0, 10.0, 1.0, 0.6)
    t = np.linspace(0, 15, 1501)
    d = move.derivatives(t, 3)
    assert np.all(np.diff(d[:, 0]) <= 1e-10)
    outside = (t < 5) | (t > 10)
    assert np.all(d[outside, 1:] == 0.0)


def test_bad_bezier_interval_is_refused():
    with pytest.raises(DesignError, match="t2 > t1"):
        RestToRest(5.0, 5.0, 0.0, 1.0)
