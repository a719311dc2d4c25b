"""The GPI observer's mathematics: roots, exact discretisation, convergence, bad input."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gpibot.control.observers import GPIObserver
from gpibot.control.polynomials import first_order, product, second_order
from gpibot.control.zoh import ExactHold
from gpibot.errors import DesignError, SignalError

# (n, p, m): Theorem 3 for the generator (3, 3, 0), the Boe-Bot of eq. 34 (1, 2, 1) and its
# plain comparison (1, 2, 0), and a double integration (2, 1, 2) for generality.
SHAPES = [(3, 3, 0), (1, 2, 1), (1, 2, 0), (2, 1, 2), (2, 2, 1)]


def distinct_poly(order: int) -> np.ndarray:
    """A Hurwitz polynomial with well-separated roots, so eigenvalues compare cleanly."""
    factors = [second_order(0.6, 3.0 + 2.0 * k) for k in range(order // 2)]
    if order % 2:
        factors.append(first_order(2.0))
    return product(*factors)


@pytest.mark.parametrize(("n", "p", "m"), SHAPES)
def test_continuous_error_dynamics_have_the_designed_polynomial(n, p, m):
    poly = distinct_poly(n + p + m)
    obs = GPIObserver(n, p, poly, m)
    assert np.allclose(np.poly(obs.F), poly, rtol=1e-9, atol=1e-9)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(obs.F)),
                       np.sort_complex(np.roots(poly)), atol=1e-8)


def test_repeated_root_design_of_the_paper():
    poly = product(*[second_order(1.0, 20.0)] * 3)
    obs = GPIObserver(3, 3, poly)
    # Eigenvalues of a 6-fold root are ill-conditioned; the characteristic polynomial is not.
    assert np.allclose(np.poly(obs.F), poly, rtol=1e-7)


@pytest.mark.parametrize(("n", "p", "m"), SHAPES)
@pytest.mark.parametrize("dt", [1e-3, 1 / 30, 0.1, 0.37])
def test_discrete_eigenvalues_are_the_exponentials_of_the_designed_roots(n, p, m, dt):
    poly = distinct_poly(n + p + m)
    obs = GPIObserver(n, p, poly, m)
    Phi = obs.transition(dt)
    expected = np.exp(np.roots(poly) * dt)
    got = np.linalg.eigvals(Phi)
    for z in expected:
        assert np.min(np.abs(got - z)) < 1e-9


@pytest.mark.parametrize(("n", "p", "m"), SHAPES)
@pytest.mark.parametrize("dt", [0.01, 1 / 30, 0.2])
@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_exact_discretisation_matches_a_fine_integration(n, p, m, dt, hold):
    rng = np.random.default_rng(7)
    obs = GPIObserver(n, p, distinct_poly(n + p + m), m, hold=hold)
    x0 = rng.normal(size=obs.order)
    v, y0, y1 = 0.7, -1.3, 0.4
    obs.reset(y0)
    obs.state = x0.copy()
    obs.step(dt, v, y1)

    def measured(t):
        return y0 + (y1 - y0) * t / dt if hold == "foh" else y0

    ref = solve_ivp(lambda t, x: obs.derivative(x, v, measured(t)), (0, dt), x0, rtol=1e-12,
                    atol=1e-12, method="DOP853").y[:, -1]
    assert np.allclose(obs.state, ref, rtol=1e-9, atol=1e-10)


def test_prediction_runs_the_chain_open_loop():
    # n=1, p=2, no input: position, velocity, acceleration; a missing frame predicts a parabola.
    obs = GPIObserver(1, 2, distinct_poly(4), m=1)
    obs.state[:] = [0.3, 1.0, 2.0, 0.5]
    obs.predict(0.4)
    assert obs.state[0] == 0.3  # the injection error is frozen while nothing is measured
    assert np.allclose(obs.outputs, [1.0 + 2.0 * 0.4 + 0.5 * 0.4**2 / 2])
    assert np.allclose(obs.disturbance, [2.0 + 0.5 * 0.4, 0.5])


def cubic(t):
    """y for y'' = v + xi with v = 0, xi(t) = 1 + 0.5 t, y(0) = 0.2, y'(0) = -0.1."""
    return 0.2 - 0.1 * t + t**2 / 2 + 0.5 * t**3 / 6


@pytest.mark.parametrize("m", [0, 1])
def test_continuous_observer_converges_on_a_polynomial_disturbance(m):
    # xi is a degree-1 polynomial, so p = 2 models it exactly and the error goes to zero.
    obs = GPIObserver(2, 2, product(second_order(1.0, 8.0), second_order(1.0, 10.0),
                                    *([first_order(12.0)] if m else [])), m)
    sol = solve_ivp(lambda t, x: obs.derivative(x, 0.0, cubic(t)), (0, 6),
                    np.zeros(obs.order), rtol=1e-11, atol=1e-12, method="DOP853")
    x = sol.y[:, -1]
    t = 6.0
    truth = [cubic(t), -0.1 + t + 0.25 * t**2, 1 + 0.5 * t, 0.5]
    assert np.allclose(x[m:], truth, atol=1e-6)


def converged_lag(m: int, dt: float, hold: str) -> float:
    """Position estimate minus truth after 6 s of sampling `cubic` every `dt` seconds."""
    obs = GPIObserver(2, 2, product(second_order(1.0, 8.0), second_order(1.0, 10.0),
                                    *([first_order(12.0)] if m else [])), m, hold=hold)
    obs.reset(cubic(0.0))
    steps = round(6.0 / dt)
    for k in range(1, steps + 1):
        obs.step(dt, 0.0, cubic(k * dt))
    return float(obs.outputs[0] - cubic(steps * dt))


@pytest.mark.parametrize("m", [0, 1])
@pytest.mark.parametrize("dt", [0.004, 0.002, 0.001])
def test_zero_order_hold_lags_by_half_a_sample(m, dt):
    # Held over the step after it, a sample is on average dt/2 old while it drives the
    # observer: the converged estimate lags by half a sample of motion, and by nothing else.
    velocity = -0.1 + 6.0 + 0.25 * 36.0
    assert converged_lag(m, dt, "zoh") == pytest.approx(-0.5 * velocity * dt, rel=0.03)


@pytest.mark.parametrize("m", [0, 1])
def test_first_order_hold_has_no_lag_to_first_order(m):
    # Interpolating between samples leaves an O(dt^2) error: 4x smaller when dt halves.
    coarse, fine = converged_lag(m, 0.004, "foh"), converged_lag(m, 0.002, "foh")
    assert abs(coarse) < 0.05 * abs(converged_lag(m, 0.004, "zoh"))
    assert coarse / fine == pytest.approx(4.0, rel=0.1)


def test_batched_observers_step_independently():
    poly = distinct_poly(4)
    batch = GPIObserver(1, 2, poly, m=1, batch=(3,))
    singles = [GPIObserver(1, 2, poly, m=1) for _ in range(3)]
    ys = np.array([0.1, -0.4, 2.0])
    for k in range(20):
        batch.step(0.03, 0.0, ys * k)
        for obs, y in zip(singles, ys, strict=True):
            obs.step(0.03, 0.0, y * k)
    assert np.allclose(batch.state, [o.state for o in singles], rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf])
def test_bad_dt_is_refused(dt):
    obs = GPIObserver(1, 2, distinct_poly(3))
    with pytest.raises(SignalError, match="dt must be"):
        obs.step(dt, 0.0, 1.0)


@pytest.mark.parametrize("y", [np.nan, np.inf])
def test_non_finite_measurement_is_refused(y):
    obs = GPIObserver(1, 2, distinct_poly(3))
    before = obs.state.copy()
    with pytest.raises(SignalError, match="pass None for a missing measurement"):
        obs.step(0.01, 0.0, y)
    assert np.array_equal(obs.state, before)


@pytest.mark.parametrize("y", [1.0, None])
def test_non_finite_known_input_is_refused(y):
    obs = GPIObserver(2, 1, distinct_poly(4), m=1, batch=(2,))
    before = obs.state.copy()
    with pytest.raises(SignalError, match="known input v must be finite"):
        obs.step(0.01, np.array([0.0, np.inf]), y)
    assert np.array_equal(obs.state, before)


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_exact_hold_step_is_the_discretisation(hold):
    # One stacked product per step is Phi x + Gamma w0 + Ramp (w1 - w0), batched.
    rng = np.random.default_rng(3)
    obs = GPIObserver(2, 1, distinct_poly(4), m=1)
    exact = ExactHold(obs.F, obs.G)
    x, w0, w1 = rng.normal(size=(5, 4)), rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    Phi, Gamma, Ramp = exact(0.037)
    if hold == "zoh":
        got, want = exact.step(0.037, x, w0), x @ Phi.T + w0 @ Gamma.T
    else:
        got = exact.step(0.037, x, w0, w1)
        want = x @ Phi.T + w0 @ Gamma.T + (w1 - w0) @ Ramp.T
    assert np.allclose(got, want, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf])
def test_a_cached_hold_still_refuses_bad_dt(dt):
    exact = ExactHold(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]))
    for good in (0.01, 0.02, 0.01):
        exact(good)
    with pytest.raises(SignalError, match="dt must be"):
        exact.step(dt, np.zeros(2), np.zeros(1))


def test_non_hurwitz_observer_is_refused_by_name():
    with pytest.raises(DesignError, match="observer of x2.*not Hurwitz"):
        GPIObserver(1, 2, np.array([1.0, 1.0, -1.0, 1.0]), name="observer of x2")


def test_wrong_degree_is_refused():
    with pytest.raises(DesignError, match="degree 4"):
        GPIObserver(1, 2, distinct_poly(3), m=1)


def test_impossible_structure_is_refused():
    with pytest.raises(DesignError, match="n >= 1"):
        GPIObserver(0, 2, distinct_poly(2))
    with pytest.raises(DesignError, match="hold must be"):
        GPIObserver(1, 2, distinct_poly(3), hold="linear")


def test_a_sample_after_a_gap_is_interpolated_from_the_prediction():
    obs = GPIObserver(1, 2, distinct_poly(3), hold="foh")
    obs.reset(0.0)
    obs.state[:] = [0.0, 1.0, 0.0]  # moving at 1 unit/s
    obs.predict(0.1)
    obs.step(0.1, 0.0, 0.2)  # exactly where a unit-speed motion would be
    assert np.allclose(obs.state, [0.2, 1.0, 0.0], atol=1e-12)
