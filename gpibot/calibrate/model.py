"""The plant the calibration fits, and the track it predicts.

Each wheel is a continuous-rotation servo with the bench's curve shape (the Parallax
transfer curve, `gpibot.plants.boebot`): with ``d`` the pulse's offset from the stop toward
the wheel's forward sense (``p - stop`` for the left wheel, P13; ``stop - p`` for the right,
P12, mounted mirrored),

    w = 0                                             if |d| <= deadband
      = sign(d) top tanh((|d| - deadband) / softness)  otherwise (top_reverse when d < 0)

and the wheel follows ``w`` through a first-order lag. Speeds are *effective* wheel speeds:
ground speed divided by the controller's wheel radius R (`controller.wheel_radius_m`). A
camera sees only ground speed, so a wheel's radius and its servo's speed scale are one
number to it; expressed this way the tables are exactly what the controller needs, whose
kinematics use R. The robot is a unicycle with effective wheelbase L.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

GRID_S = 0.004
"""Integration step of the predicted track (s): a tenth of the shortest lag fitted."""

WHEEL_NAMES = ("stop_pulse", "deadband_units", "top_forward_rad_s", "top_reverse_rad_s",
               "softness_units", "lag_s")
"""The six numbers of one wheel, in the order of the fit's parameter vector."""


@dataclass(frozen=True)
class WheelCurve:
    """One wheel: stop pulse and deadband (PULSOUT units of 2 us), forward and backward top
    speeds (effective rad/s, both > 0), tanh softness (units), first-order lag (s).
    `forward` is +1 for the left wheel (forward above the stop), -1 for the right."""

    forward: int
    stop_pulse: float
    deadband_units: float
    top_forward_rad_s: float
    top_reverse_rad_s: float
    softness_units: float
    lag_s: float

    @classmethod
    def from_vector(cls, forward: int, v: np.ndarray) -> WheelCurve:
        """From the six numbers in `WHEEL_NAMES` order."""
        return cls(forward, *(float(x) for x in v))

    def vector(self) -> np.ndarray:
        """The six numbers in `WHEEL_NAMES` order, shape (6,)."""
        return np.array([getattr(self, n) for n in WHEEL_NAMES])

    def speed(self, pulses: np.ndarray | float) -> np.ndarray:
        """Steady wheel speed (effective rad/s, forward positive) for pulse widths (units);
        same shape as `pulses`."""
        d = self.forward * (np.asarray(pulses, dtype=float) - self.stop_pulse)
        mag = np.maximum(np.abs(d) - self.deadband_units, 0.0)
        shape = np.tanh(mag / self.softness_units)
        top = np.where(d > 0, self.top_forward_rad_s, self.top_reverse_rad_s)
        return np.sign(d) * top * shape

    def table(self, step: int = 10) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """A servo table for the controller: pulses every `step` units over 650..850 plus the
        deadband's edges, and the speeds there (rad/s, zeros inside the deadband)."""
        lo = math.ceil(self.stop_pulse - self.deadband_units)
        hi = math.floor(self.stop_pulse + self.deadband_units)
        pulses = sorted(set(range(650, 851, step)) | {lo, hi} | set(range(lo, hi + 1)))
        speeds = [round(float(self.speed(p)), 4) for p in pulses]
        return tuple(pulses), tuple(0.0 if s == 0 else s for s in speeds)


@dataclass(frozen=True)
class Plant:
    """Both wheels and the effective wheelbase (m); `radius_m` is the controller's R."""

    left: WheelCurve
    right: WheelCurve
    wheelbase_m: float
    radius_m: float

    @classmethod
    def from_vector(cls, v: np.ndarray, radius_m: float) -> Plant:
        """From the fit's 13 numbers: the left wheel's six, the right's, the wheelbase."""
        return cls(WheelCurve.from_vector(1, v[:6]), WheelCurve.from_vector(-1, v[6:12]),
                   float(v[12]), radius_m)

    def vector(self) -> np.ndarray:
        """The fit's 13 numbers, shape (13,)."""
        return np.concatenate([self.left.vector(), self.right.vector(), [self.wheelbase_m]])


COMMAND_PULSES = np.arange(650, 851)
"""The host's command range (units), over which `radius_ratio` compares the wheels."""


def radius_ratio(left_rad_s: np.ndarray, right_rad_s: np.ndarray) -> float:
    """The right wheel's mean ground speed over the left's across the command range, both
    ways: each argument a wheel's speeds (effective rad/s) at `COMMAND_PULSES`, shape (201,).

    A camera sees each wheel's radius times its servo's speed, never either alone
    (docs/calibration.md), so this is the wheel radius ratio of the robot with two identical
    servos that moves as this one does: how much more ground the right wheel covers than
    the left for the same commands."""
    return float(np.mean(np.abs(right_rad_s)) / np.mean(np.abs(left_rad_s)))


@dataclass(frozen=True)
class Track:
    """The predicted motion on a regular grid: times (s), and the cumulative integrals from
    the first grid time of the turn rate (rad) and of v cos / v sin of that angle (m); each
    shape (N,). A pose on the floor follows by a rigid motion (see `aligned`)."""

    t: np.ndarray
    heading: np.ndarray
    cos_int: np.ndarray
    sin_int: np.ndarray


def wheel_targets(t_cmd: np.ndarray, pulses: np.ndarray, grid: np.ndarray,
                  curve: WheelCurve) -> np.ndarray:
    """The steady speed each grid time's command asks of a wheel (rad/s), shape (N,).

    t_cmd: shape (K,), increasing times (s) at which each command reached the wheels;
    pulses: shape (K,), that wheel's pulse widths. Before the first command: at rest."""
    # The command in force at the middle of each step: no half-step delay.
    k = np.searchsorted(t_cmd, grid + GRID_S / 2, side="right") - 1
    speeds = curve.speed(pulses)
    return np.where(k >= 0, speeds[np.maximum(k, 0)], 0.0)


def lagged(target: np.ndarray, lag_s: float, dt: float) -> np.ndarray:
    """First-order lag of a signal held constant over each grid step, exactly; from rest.

    Element k is the state at grid time k, which step k's target has not moved yet."""
    a = math.exp(-dt / lag_s)
    after = lfilter([1.0 - a], [1.0, -a], target)  # the state at the end of each step
    return np.concatenate([[0.0], after[:-1]])


def track(plant: Plant, t_cmd: np.ndarray, left: np.ndarray, right: np.ndarray,
          t0: float, t1: float) -> Track:
    """The motion the plant makes under timed commands, on a grid from t0 to t1 (s).

    t_cmd, left, right: shape (K,): when each command reached the wheels (s) and its pulse
    widths (units)."""
    n = max(2, math.ceil((t1 - t0) / GRID_S) + 1)
    grid = t0 + GRID_S * np.arange(n)
    wl = lagged(wheel_targets(t_cmd, left, grid, plant.left), plant.left.lag_s, GRID_S)
    wr = lagged(wheel_targets(t_cmd, right, grid, plant.right), plant.right.lag_s, GRID_S)
    gl, gr = plant.radius_m * wl, plant.radius_m * wr
    v = (gl + gr) / 2
    omega = (gr - gl) / plant.wheelbase_m
    # Trapezoids, so a grid twice as fine changes the track by the square of the step.
    heading = np.concatenate([[0.0], np.cumsum((omega[1:] + omega[:-1]) / 2) * GRID_S])
    vc, vs = v * np.cos(heading), v * np.sin(heading)
    cos_int = np.concatenate([[0.0], np.cumsum((vc[1:] + vc[:-1]) / 2) * GRID_S])
    sin_int = np.concatenate([[0.0], np.cumsum((vs[1:] + vs[:-1]) / 2) * GRID_S])
    return Track(grid, heading, cos_int, sin_int)


def aligned(tr: Track, group: np.ndarray, t: np.ndarray, x: np.ndarray, y: np.ndarray,
            theta: np.ndarray, heading_weight_m: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses (x m, y m, theta rad) at times `t` on the track, each window's piece of it
    placed on the floor by the rigid motion that fits that window's measured poses best.

    group: shape (M,), the window (0..G-1) of each of the M times; x, y, theta: shape (M,),
    the measured poses; returns three arrays of shape (M,). "Best" is least squares over
    the window's position errors (m) and heading errors (rad) times `heading_weight_m`.

    A window's start pose is thus estimated from all of its poses, not taken from one
    measured pose: a single pose's heading error (about 1 deg) would tilt the whole window's
    predicted direction of travel and bias every speed the window measures. For a rotation
    phi the best translation matches the centroids, which leaves
    ``-2 (A cos phi + B sin phi) + w^2 sum (phi - delta_i)^2`` to minimise, A and B the
    dot and cross sums of the centred tracks and delta_i the measured heading less the
    track's; Newton's method from the mean delta converges in a few steps, as the headings
    alone already place phi within their noise."""
    h = np.interp(t, tr.t, tr.heading)
    c = np.interp(t, tr.t, tr.cos_int)
    s = np.interp(t, tr.t, tr.sin_int)
    n = int(group.max()) + 1
    count = np.bincount(group, minlength=n).astype(float)

    def centred(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = np.bincount(group, v, n) / np.maximum(count, 1.0)
        return mean, v - mean[group]

    (_, qc), (_, qs) = centred(c), centred(s)
    (mx, nx), (my, ny) = centred(x), centred(y)
    a = np.bincount(group, qc * nx + qs * ny, n)
    b = np.bincount(group, qc * ny - qs * nx, n)
    delta_mean, _ = centred(theta - h)
    w2n = heading_weight_m ** 2 * count
    phi = delta_mean.copy()
    for _ in range(4):
        cp, sp = np.cos(phi), np.sin(phi)
        slope = a * sp - b * cp + w2n * (phi - delta_mean)
        curvature = a * cp + b * sp + w2n
        phi -= np.divide(slope, curvature, out=np.zeros(n), where=curvature > 0)
    cp, sp = np.cos(phi)[group], np.sin(phi)[group]
    return mx[group] + cp * qc - sp * qs, my[group] + sp * qc + cp * qs, h + phi[group]
