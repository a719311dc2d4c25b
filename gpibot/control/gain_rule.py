"""Gains from the conditions: the design rule of docs/math/gains.md.

The paper's poles (section 4.3) are the fastest design this loop uses. `choose_scale` slows
every pole of the compensator and of the observers by one factor ``alpha <= 1`` so that

1. the phase margin of one axis' loop ``L(s) = C(s) / s^2 e^(-s tau)`` stays above
   `phase_margin_deg` with the delay the controller does not predict away,
   ``tau = dt / 2 (hold) + actuator_delay_s (servo lag, Stamp tick) [+ latency if it is not
   predicted]``. Scaling every pole by alpha scales the crossover by alpha and keeps the
   delay-free phase, so ``alpha_delay = (phi0 - phi_min) / (omega_c0 tau)``;
2. the wheel noise that the measurement noise causes, ``2 std`` of it, fits in the room the
   reference leaves under the wheel limit. The noise reaches nu (m/s^2) through the
   observer's error system and the closed tracking loop ``s^2 N_c(s) / P_c(s)``; its
   standard deviation is computed from the H2 norm of that chain (``sigma^2 (D^2 + dt
   |T_sp|_2^2)`` for noise of std sigma sampled every dt), and it reaches the wheel
   difference as ``L / (2 R V)`` of the sideways part at the reference's speed V.

`loop_bandwidth_check` then asks whether the loop rejects disturbances at the reference's
own rate: ``|S(j omega_ref)| <= max_sensitivity``, with ``S = s^3 (s + k3) / P_c(s)`` the
tracking loop's sensitivity, and if not, by how much the reference must be slowed down.

All frequencies rad/s, times s, lengths m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from scipy import linalg

from gpibot.config import bounds
from gpibot.control.observers import GPIObserver
from gpibot.control.polynomials import hurwitz_gains

if TYPE_CHECKING:
    from gpibot.control.unicycle import CompensatorDesign, ObserverDesign

GAIN_MODES = ("auto", "paper", "fixed")
"""controller.gains: auto (the rule), paper (section 4.3's poles), fixed (as configured)."""


@dataclass(frozen=True)
class LoopConditions:
    """The camera and link the loop runs with: what `auto` gains are chosen from.

    `gpibot sim boebot` takes them from the simulated camera (no link: no command delay);
    `gpibot run` measures them in its start sequence (frame interval, capture-to-ack
    latency, position noise at rest, and the command's trip to the wheels from the link's
    round trip and the Stamp's loop period)."""

    frame_interval_s: float = field(default=1 / 30, metadata=bounds(
        gt=0, le=2, doc="time between frames (s)"))
    latency_s: float = field(default=0.05, metadata=bounds(
        ge=0, le=2, doc="age of a pose when the controller gets it (s)"))
    noise_m: float = field(default=0.002, metadata=bounds(
        ge=0, le=0.1, doc="std of the measured position of a robot at rest (m)"))
    command_delay_s: float = field(default=0.0, metadata=bounds(
        ge=0, le=1, doc="mean time from a command to the robot's first pulse with it (s): "
                        "the link's trip and the Stamp's pick-up, which the controller "
                        "predicts over with predict_latency (docs/math/latency.md); 0: none"))


@dataclass(frozen=True)
class GainRule:
    """The design rule's requirements (docs/math/gains.md)."""

    phase_margin_deg: float = field(default=30.0, metadata=bounds(
        gt=0, lt=90, doc="smallest phase margin with the unpredicted delay (degrees)"))
    actuator_delay_s: float = field(default=0.077, metadata=bounds(
        ge=0, le=1, doc="delay after the command: servo lag (60-70 ms) + half a Stamp tick"))
    noise_sigmas: float = field(default=2.0, metadata=bounds(
        gt=0, doc="this many std of wheel noise must fit under the wheel limit"))
    min_scale: float = field(default=0.2, metadata=bounds(
        gt=0, le=1, doc="slowest design allowed, as a share of the paper's bandwidth"))
    max_sensitivity: float = field(default=0.2, metadata=bounds(
        gt=0, lt=1, doc="largest |S| at the reference's rate: disturbances there are "
                        "attenuated at least 1/this"))


@dataclass(frozen=True)
class GainChoice:
    """What the rule chose and why: `scale` (alpha) and the two caps it came from."""

    scale: float
    scale_delay: float
    scale_noise: float
    delay_s: float
    crossover_rad_s: float
    phase_margin_deg: float
    wheel_noise_rad_s: float
    """std of the wheel-speed difference / 2 that the noise causes at the chosen scale."""


def scaled(observer: ObserverDesign, compensator: CompensatorDesign, alpha: float
           ) -> tuple[ObserverDesign, CompensatorDesign]:
    """Copies of both designs with every pole times alpha (dampings unchanged)."""
    obs = replace(observer, sigma1=alpha * observer.sigma1, sigma2=alpha * observer.sigma2,
                  plain_pole=alpha * observer.plain_pole)
    return obs, replace(compensator, wn1=alpha * compensator.wn1, wn2=alpha * compensator.wn2)


def _optimize() -> ModuleType:
    # Imported when a design is computed, not when the controller is imported: scipy.optimize
    # takes about a second to import on a busy machine, which every process importing the
    # controller (the render workers too) would pay.
    from scipy import optimize

    return optimize


def loop_margin(compensator_poly: np.ndarray) -> tuple[float, float]:
    """(crossover rad/s, phase margin rad) of ``C(s) / s^2`` for the eq. 33 compensator
    whose closed loop is `compensator_poly` (degree 4, highest power first)."""
    k0, k1, k2, k3 = hurwitz_gains(compensator_poly, 4, "Boe-Bot tracking controller")
    optimize = _optimize()

    def loop(w: float) -> complex:
        s = 1j * w
        return complex((k2 * s * s + k1 * s + k0) / (s * (s + k3) * s * s))

    wc = optimize.brentq(lambda w: abs(loop(w)) - 1.0, 1e-3, 1e3, xtol=1e-12)
    return wc, math.pi + float(np.angle(loop(wc)))


def delay_s(rule: GainRule, conditions: LoopConditions, predict_latency: bool) -> float:
    """The delay in the loop that the controller does not predict away (s)."""
    return (conditions.frame_interval_s / 2 + rule.actuator_delay_s
            + (0.0 if predict_latency else conditions.latency_s))


def nu_noise_std(observer: GPIObserver, compensator_poly: np.ndarray, noise_m: float,
                 dt: float, prediction_s: float, measured_feedback: bool) -> float:
    """Std of nu (m/s^2) per axis caused by white position noise of std `noise_m` sampled
    every `dt` s, for an observer whose estimate is predicted `prediction_s` ahead.

    Chain: observer error ``e' = F e + G_y n`` (the estimation error, independent of the
    control for the input model) -> fed position noise ``c e (+ n, measured feedback)``
    -> closed tracking loop ``s^2 N_c / P_c``."""
    m = observer.m
    F, Gy = observer.F, observer.G[:, 1:2]
    chain = linalg.expm(observer.F_open * prediction_s)[m]
    C1 = chain[None, :] - (np.eye(len(F))[m][None, :] if measured_feedback else 0.0)
    D1 = 1.0 if measured_feedback else 0.0
    k0, k1, k2, _ = hurwitz_gains(compensator_poly, 4, "Boe-Bot tracking controller")
    A2, B2, C2, D2 = _realise(np.array([k2, k1, k0, 0.0, 0.0]), compensator_poly)
    n1, n2 = len(F), len(A2)
    # Series connection: the observer's fed-position noise drives the tracking loop.
    A = np.block([[F, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([Gy, B2 * D1])
    C = np.hstack([D2 @ C1, C2])
    D = float(D2[0, 0]) * D1
    # Observer error for noise n: e = x_hat - x obeys e' = F e + G_y n.
    gram = linalg.solve_continuous_lyapunov(A, -B @ B.T)
    h2 = float((C @ gram @ C.T)[0, 0])
    return noise_m * math.sqrt(D * D + dt * max(h2, 0.0))


def _realise(num: np.ndarray, den: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of ``num(s) / den(s)`` (same degree, den monic, highest power first) in
    controllable canonical form (scipy.signal.tf2ss's; scipy.signal takes over a second to
    import, which every process that imports the controller would pay)."""
    d = float(num[0])
    rest = num[1:] - d * den[1:]
    n = len(den) - 1
    A = np.eye(n, k=-1)
    A[0] = -den[1:]
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    return A, B, rest[None, :], np.array([[d]])


def choose_scale(rule: GainRule, conditions: LoopConditions, observer_design: ObserverDesign,
                 compensator_design: CompensatorDesign, predict_latency: bool,
                 measured_feedback: bool, wheel_gain: float, room_rad_s: float) -> GainChoice:
    """The rule: alpha = min(1, alpha_delay, alpha_noise), at least `rule.min_scale`.

    wheel_gain: ``L / (2 R V)`` (rad/s of wheel per m/s^2 of sideways nu) at the reference's
    speed V; room_rad_s: wheel limit minus the reference's peak wheel speed.
    """
    tau = delay_s(rule, conditions, predict_latency)
    wc0, pm0 = loop_margin(compensator_design.polynomial())
    phi_min = math.radians(rule.phase_margin_deg)
    alpha_delay = (pm0 - phi_min) / (wc0 * tau) if tau > 0 else math.inf

    def wheel_noise(alpha: float) -> float:
        obs, comp = scaled(observer_design, compensator_design, alpha)
        n, p, m = obs.orders()
        std = nu_noise_std(GPIObserver(n, p, obs.polynomial(), m=m), comp.polynomial(),
                           conditions.noise_m, conditions.frame_interval_s,
                           conditions.latency_s if predict_latency else 0.0,
                           measured_feedback)
        return wheel_gain * std

    budget = room_rad_s / rule.noise_sigmas
    optimize = _optimize()
    if conditions.noise_m == 0 or wheel_noise(1.0) <= budget:
        alpha_noise = 1.0
    elif wheel_noise(rule.min_scale) >= budget:
        alpha_noise = rule.min_scale
    else:
        alpha_noise = optimize.brentq(lambda a: wheel_noise(a) - budget, rule.min_scale, 1.0,
                                      xtol=1e-6)
    alpha = max(rule.min_scale, min(1.0, alpha_delay, alpha_noise))
    return GainChoice(alpha, alpha_delay, alpha_noise, tau, alpha * wc0,
                      math.degrees(pm0 - alpha * wc0 * tau), wheel_noise(alpha))


def sensitivity(compensator_poly: np.ndarray, omega: float) -> float:
    """|S(j omega)| of the tracking loop, ``S = s^3 (s + k3) / P_c(s)``."""
    k3 = hurwitz_gains(compensator_poly, 4, "Boe-Bot tracking controller")[3]
    s = 1j * omega
    return float(abs(s**3 * (s + k3) / np.polyval(compensator_poly, s)))


def slowdown_needed(compensator_poly: np.ndarray, omega_ref: float,
                    max_sensitivity: float) -> float:
    """The factor (>= 1) by which the reference's rate must fall so that
    ``|S(j omega_ref / factor)| <= max_sensitivity``; 1 if it already fits."""
    if omega_ref <= 0 or sensitivity(compensator_poly, omega_ref) <= max_sensitivity:
        return 1.0
    return float(_optimize().brentq(
        lambda r: sensitivity(compensator_poly, omega_ref / r) - max_sensitivity,
        1.0, 1e6, xtol=1e-9))


MIN_STILL_FRAMES = 5
"""Fewest frames of a robot held still from which `measure_conditions` estimates the noise."""


def measure_conditions(times_s: np.ndarray, positions_m: np.ndarray, round_trip_s: float | None,
                       camera_latency_s: float, fallback: LoopConditions,
                       command_delay_s: float | None = None) -> LoopConditions:
    """The conditions of a bench from its start sequence: the frames of the robot held
    still (capture times (K,) s, positions (K, 2) m) and the link's round trip (s).

    frame interval: the median gap between frames; latency: the camera's own latency plus
    the link's round trip (capture to acknowledged command); noise: the std of the still
    position per axis, the root of the mean of both variances (a still robot's spread is
    the tracker's noise); command delay: as the link estimated it
    (`gpibot.link.check.command_delay_s`). What cannot be measured (fewer than
    `MIN_STILL_FRAMES` frames, no acknowledged round trip, no delay estimate) keeps its
    `fallback` value.
    """
    t = np.asarray(times_s, dtype=float)
    xy = np.asarray(positions_m, dtype=float).reshape(-1, 2)
    enough = len(t) >= MIN_STILL_FRAMES
    interval = float(np.median(np.diff(t))) if enough else fallback.frame_interval_s
    noise = float(np.sqrt(np.mean(np.var(xy, axis=0, ddof=1)))) if enough else fallback.noise_m
    latency = (camera_latency_s + round_trip_s if round_trip_s is not None
               else fallback.latency_s)
    delay = fallback.command_delay_s if command_delay_s is None else command_delay_s
    return LoopConditions(interval if interval > 0 else fallback.frame_interval_s,
                          min(latency, 2.0), min(noise, 0.1), min(max(delay, 0.0), 1.0))
