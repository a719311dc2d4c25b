"""Reference trajectories for the flat outputs (x1, x2) of the unicycle, with exact derivatives.

Every trajectory starts at rest, so that the controller starts where the gain matrix of eq. 32
is singular without a jump in the reference. The closed curves (the rose of section 4.3, a
lemniscate, a circle) are sums of sinusoids in a phase ``phi``; the phase accelerates from 0
to the constant rate `omega` (rad/s) through the paper's rest-to-rest Bezier profile over
`ramp_s` seconds. The straight line is a rest-to-rest move of the position itself, the
roundabout (a group swap's half turn about a centre) a polar curve along a rest-to-rest path
parameter. All derivatives are analytic (chain rule through the phase or the path
parameter), never finite differences.

Flatness makes the feasibility check exact: the wheel speeds a reference needs are functions
of its first two derivatives (section 4.1),

    u1 = |x'|,  u2 = (x1' x2'' - x2' x1'') / |x'|^2,
    w_left = (u1 - L u2 / 2) / R,  w_right = (u1 + L u2 / 2) / R,

and for a closed curve at constant phase rate both wheel speeds are proportional to omega, so
the largest omega that fits follows from one evaluation.

Shapes: `derivatives(t, order)` returns ``(*t.shape, 2, order + 1)``: axis -2 is (x1, x2) in
m, axis -1 the derivative order (m, m/s, m/s^2, m/s^3).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from gpibot.control.bezier import RestToRest
from gpibot.control.series import Value, to_array
from gpibot.errors import DesignError, GpibotError

MAX_ORDER = 3
"""Highest derivative the trajectories provide (the controller needs 2, jerk is for plots)."""


class TrajectoryError(GpibotError):
    """A reference the robot cannot follow: too fast for the wheels or outside the arena."""


class Trajectory(ABC):
    """A reference for the axle midpoint, at rest at t = 0.

    Subclasses provide `derivatives`; `rest_after` is the time (s) from which the reference
    stays at rest for good (None if it never stops), `horizon` the time span that the
    feasibility check must cover (s).
    """

    name: str
    rest_after: float | None
    horizon: float

    @abstractmethod
    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        """Position and derivatives at time(s) t (s): shape (*t.shape, 2, order + 1)."""

    @abstractmethod
    def fit_hint(self, ratio: float) -> str:
        """How to slow the reference down by `ratio` (> 1), as a sentence for an error."""

    def start_pose(self) -> tuple[float, float, float]:
        """``(x1, x2, theta)`` (m, m, rad) where the robot must be placed at t = 0.

        theta is the direction in which the reference departs from rest (the limit of its
        velocity direction as t -> 0+), so the robot needs no turn on the spot to start.
        """
        d = self.derivatives(0.0, 1)
        return float(d[0, 0]), float(d[1, 0]), self._departure_heading()

    @abstractmethod
    def _departure_heading(self) -> float:
        """The heading of the first motion (rad)."""


def _compose(curve: list[list[Value]], p: list[Value], order: int) -> list[list[Value]]:
    """Faa di Bruno up to the third derivative of x(p(t)): `curve` holds the rows (x1, x2)
    of ``[x, dx/dp, ..., d^order x/dp^order]``, `p` is ``[p, p', ..., p^(order)]``."""
    out = []
    for c in curve:
        row = [c[0]]
        if order >= 1:
            row.append(c[1] * p[1])
        # Products, not powers: Python's ** on a float calls libm's pow, numpy's on an
        # array its own loops, and they differ in the last bit now and then.
        if order >= 2:
            row.append(c[2] * (p[1] * p[1]) + c[1] * p[2])
        if order >= 3:
            row.append(c[3] * (p[1] * p[1] * p[1]) + 3 * c[2] * p[1] * p[2] + c[1] * p[3])
        out.append(row)
    return out


def _move_hint(move_s: float, ratio: float) -> str:
    return f"the shortest move that fits takes {move_s * ratio:.4g} s (now {move_s:.4g} s)"


def _check_order(order: int) -> None:
    if int(order) != order or not 0 <= order <= MAX_ORDER:
        raise DesignError(f"trajectory derivatives: order must be 0..{MAX_ORDER}, got {order}")


@dataclass(frozen=True)
class Harmonic:
    """One term ``amplitude cos(k phi + phase)`` added to output `axis` (0 = x1, 1 = x2)."""

    axis: int
    amplitude: float
    k: float
    phase: float


class HarmonicCurve(Trajectory):
    """``x(t) = centre + sum_j a_j cos(k_j phi(t) + c_j)``, phi the ramped phase.

    ``phi(t) = omega * G(t)``, where ``G' = rho((t - t0) / ramp_s)`` rises from 0 to 1 by the
    rest-to-rest profile: the phase rate is 0 until t0 and exactly omega after t0 + ramp_s.
    Built by `rose`, `lemniscate` and `circle`; `period` is the time for one loop at full
    rate (s).
    """

    def __init__(self, name: str, terms: tuple[Harmonic, ...], centre: tuple[float, float],
                 omega: float, period_phase: float, start_s: float = 0.0,
                 ramp_s: float = 10.0) -> None:
        if not (math.isfinite(omega) and omega > 0):
            raise DesignError(f"{name}: omega must be > 0 rad/s, got {omega}")
        if not (math.isfinite(ramp_s) and ramp_s > 0) or not (math.isfinite(start_s)
                                                              and start_s >= 0):
            raise DesignError(f"{name}: needs ramp_s > 0 and start_s >= 0, got "
                              f"ramp_s={ramp_s}, start_s={start_s}")
        self.name, self.terms, self.omega = name, terms, float(omega)
        self.centre = (float(centre[0]), float(centre[1]))
        self.start_s, self.ramp_s = float(start_s), float(ramp_s)
        self._ramp = RestToRest(self.start_s, self.start_s + self.ramp_s, 0.0, 1.0)
        self.period = period_phase / self.omega
        self.rest_after = None
        self.horizon = self.start_s + self.ramp_s + self.period

    def phase(self, t: float | np.ndarray, order: int) -> np.ndarray:
        """``[phi, phi', ..., phi^(order)]`` (rad, rad/s, ...): shape (*t.shape, order + 1)."""
        return to_array(self._phase(t, order))

    def _phase(self, t: float | np.ndarray, order: int) -> list[Value]:
        rate = self._ramp.series(t, order - 1) if order else []
        return [self.omega * self._ramp.integral(t)] + [self.omega * r for r in rate]

    def curve(self, phi: float | np.ndarray, order: int) -> np.ndarray:
        """Derivatives of the curve with respect to phi: shape (*phi.shape, 2, order + 1)."""
        return to_array(self._curve(phi, order))

    def _curve(self, phi: Value, order: int) -> list[list[Value]]:
        """Rows (x1, x2) of ``[x, dx/dphi, ..., d^order x/dphi^order]``."""
        rows: list[list[Value]] = [[c, *([0.0] * order)] for c in self.centre]
        for h in self.terms:
            angle = h.k * phi + h.phase
            # numpy's trig for one angle too: the same routine as for an array, so a replay
            # that evaluates every time at once reproduces the live loop bit for bit.
            c, s = np.cos(angle), np.sin(angle)
            turns = (c, -s, -c, s)  # cos(angle + j pi / 2), j = 0..3
            row = rows[h.axis]
            for j in range(order + 1):
                row[j] = row[j] + h.amplitude * h.k**j * turns[j]
        return rows

    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        _check_order(order)
        p = self._phase(t, order)
        return to_array(_compose(self._curve(p[0], order), p, order))

    def _departure_heading(self) -> float:
        d = self.curve(0.0, 1)
        return math.atan2(d[1, 1], d[0, 1])

    def fit_hint(self, ratio: float) -> str:
        return (f"the largest omega that fits is {self.omega / ratio:.4g} rad/s "
                f"(now {self.omega:.4g} rad/s)")


def rose(amplitude: float = 0.6, centre: tuple[float, float] = (0.75, 0.75),
         omega: float = 0.05, eta: float = 0.0, start_s: float = 0.0,
         ramp_s: float = 10.0) -> HarmonicCurve:
    """The six-leaved rose of section 4.3, scaled and shifted (m, rad/s, rad).

    ``x1* = c1 + A sin(3 phi + eta) sin(2 phi + eta)``,
    ``x2* = c2 + A sin(3 phi + eta) cos(2 phi + eta)``, with ``phi = omega t`` after the ramp.
    Written as sums of cosines: ``sin a sin b = (cos(a - b) - cos(a + b)) / 2`` etc. Its speed
    at full rate lies between ``2 A omega`` and ``3 A omega``; one loop takes 2 pi / omega.
    """
    _positive("rose", amplitude=amplitude)
    half = amplitude / 2
    terms = (Harmonic(0, half, 1, 0.0), Harmonic(0, -half, 5, 2 * eta),
             Harmonic(1, half, 1, -np.pi / 2), Harmonic(1, half, 5, 2 * eta - np.pi / 2))
    return HarmonicCurve("rose", terms, centre, omega, 2 * np.pi, start_s, ramp_s)


def lemniscate(amplitude: float = 0.6, centre: tuple[float, float] = (0.75, 0.75),
               omega: float = 0.1, start_s: float = 0.0, ramp_s: float = 10.0
               ) -> HarmonicCurve:
    """A figure eight (Gerono's lemniscate): ``x1 = c1 + A sin phi``, ``x2 = c2 + A/2 sin 2 phi``.

    Spans 2 A by A (m); one loop takes 2 pi / omega (s).
    """
    _positive("lemniscate", amplitude=amplitude)
    terms = (Harmonic(0, amplitude, 1, -np.pi / 2), Harmonic(1, amplitude / 2, 2, -np.pi / 2))
    return HarmonicCurve("lemniscate", terms, centre, omega, 2 * np.pi, start_s, ramp_s)


def circle(radius: float = 0.5, centre: tuple[float, float] = (0.75, 0.75),
           omega: float = 0.15, start_angle: float = -np.pi / 2, start_s: float = 0.0,
           ramp_s: float = 10.0) -> HarmonicCurve:
    """A counter-clockwise circle, starting at `start_angle` (rad) seen from the centre."""
    _positive("circle", radius=radius)
    terms = (Harmonic(0, radius, 1, start_angle), Harmonic(1, radius, 1, start_angle - np.pi / 2))
    return HarmonicCurve("circle", terms, centre, omega, 2 * np.pi, start_s, ramp_s)


class Line(Trajectory):
    """A straight rest-to-rest move from `start` to `end` (m) between t1 and t2 (s).

    Both coordinates follow the paper's Bezier profile, so the path is the segment and the
    speed rises from and falls back to zero with seven vanishing derivatives.
    """

    def __init__(self, start: tuple[float, float] = (0.25, 0.5),
                 end: tuple[float, float] = (1.25, 1.0), t1: float = 2.0,
                 t2: float = 40.0) -> None:
        if math.dist(start, end) <= 0:
            raise DesignError("line: start and end must differ")
        self.name = "line"
        self.t1, self.t2 = float(t1), float(t2)
        self._axes = (RestToRest(t1, t2, start[0], end[0]), RestToRest(t1, t2, start[1], end[1]))
        self.start, self.end = start, end
        self.rest_after = self.t2
        self.horizon = self.t2

    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        _check_order(order)
        return to_array([a.series(t, order) for a in self._axes])

    def _departure_heading(self) -> float:
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])

    def fit_hint(self, ratio: float) -> str:
        return _move_hint(self.t2 - self.t1, ratio)


class Roundabout(Trajectory):
    """A rest-to-rest half turn about `centre` (m) from angle `angle` (rad) to the opposite
    point, dipping from `radius` to `inner_radius` (m) half-way, between t1 and t2 (s).

    In polar coordinates about the centre, ``r(s) = R - (R - d) sin(pi s)`` and
    ``phi(s) = angle + pi s``, with s(t) the paper's Bezier profile from 0 at t1 to 1 at t2:
    counter-clockwise, so that a robot bends to its right of the straight line through the
    centre, the side the safety layer's keep-right also steers to. Robots started at angles
    that differ by a constant, on one schedule, stay rotations of one another about the
    centre at every instant.
    """

    def __init__(self, centre: tuple[float, float], radius: float, inner_radius: float,
                 angle: float, t1: float, t2: float) -> None:
        if not (math.isfinite(radius) and math.isfinite(inner_radius)
                and 0 < inner_radius <= radius):
            raise DesignError(f"roundabout: needs 0 < inner_radius <= radius, got "
                              f"inner_radius={inner_radius}, radius={radius}")
        self.name = "roundabout"
        self.centre = (float(centre[0]), float(centre[1]))
        self.radius, self.inner_radius = float(radius), float(inner_radius)
        self.angle, self.t1, self.t2 = float(angle), float(t1), float(t2)
        self._s = RestToRest(self.t1, self.t2, 0.0, 1.0)
        self.rest_after = self.t2
        self.horizon = self.t2

    def _path(self, s: Value, order: int) -> list[list[Value]]:
        """Rows (x1, x2) of ``[x, dx/ds, ..., d^order x/ds^order]``: x = c + r(s) e(phi(s)),
        phi' = pi, so d^n x/ds^n = sum_k C(n, k) r^(k) pi^(n-k) e(phi + (n - k) pi / 2)."""
        dip = self.radius - self.inner_radius
        a = np.pi * s
        # numpy's trig for one value too, as in HarmonicCurve: replay reproduces the loop.
        ca, sa = np.cos(a), np.sin(a)
        sin_turns = (sa, ca, -sa, -ca)  # sin(a + j pi / 2), j = 0..3
        r = [self.radius - dip * sa] + [-dip * np.pi**k * sin_turns[k] for k in range(1, 4)]
        phi = self.angle + a
        c, si = np.cos(phi), np.sin(phi)
        e = ((c, -si, -c, si), (si, c, -si, -c))  # cos, sin of phi + j pi / 2
        rows: list[list[Value]] = []
        for axis in (0, 1):
            row: list[Value] = [self.centre[axis] + r[0] * e[axis][0]]
            for n in range(1, order + 1):
                row.append(sum(math.comb(n, k) * r[k] * np.pi**(n - k) * e[axis][n - k]
                               for k in range(n + 1)))
            rows.append(row)
        return rows

    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        _check_order(order)
        s = self._s.series(t, order)
        return to_array(_compose(self._path(s[0], order), s, order))

    def _departure_heading(self) -> float:
        d = self._path(0.0, 1)
        return math.atan2(float(d[1][1]), float(d[0][1]))

    def fit_hint(self, ratio: float) -> str:
        return _move_hint(self.t2 - self.t1, ratio)


def _positive(name: str, **values: float) -> None:
    for key, v in values.items():
        if not (math.isfinite(v) and v > 0):
            raise DesignError(f"{name}: {key} must be > 0 m, got {v}")


@dataclass(frozen=True)
class Limits:
    """What the reference may ask of the robot.

    wheel_speed_rad_s: largest wheel speed the reference may need (rad/s), below the
    controller's saturation so that feedback keeps some headroom. arena: (x_min, x_max,
    y_min, y_max) in m for the axle midpoint, or None for no bound.
    """

    wheel_radius_m: float
    wheelbase_m: float
    wheel_speed_rad_s: float
    arena: tuple[float, float, float, float] | None = None
    wheel_speed_source: str = "wheel speed limit"
    """Where the wheel-speed limit comes from, for the error message."""
    curvature_per_m: float | None = None
    """Largest path curvature |u2 / u1| the reference may have (1/m), or None."""
    curvature_source: str = "curvature limit"


@dataclass(frozen=True)
class Feasibility:
    """The result of an accepted check: peak wheel speed (rad/s) and where it occurs."""

    peak_wheel_speed_rad_s: float
    peak_t: float
    limit_rad_s: float
    margin: float
    """``limit / peak``: how much faster the reference could be (> 1 when accepted)."""


def wheel_speeds(derivs: np.ndarray, wheel_radius_m: float, wheelbase_m: float) -> np.ndarray:
    """Wheel speeds (rad/s) that a reference needs, from its derivatives (flatness).

    derivs: shape (..., 2, k >= 3) as returned by `Trajectory.derivatives(t, 2)`. Returns
    shape (..., 2): (left, right). At rest (speed below 1e-9 m/s) the turn rate is taken as
    0, its limit for every trajectory here.
    """
    v = derivs[..., :, 1]
    a = derivs[..., :, 2]
    speed2 = np.sum(v * v, axis=-1)
    u1 = np.sqrt(speed2)
    cross = v[..., 0] * a[..., 1] - v[..., 1] * a[..., 0]
    moving = u1 > 1e-9
    u2 = np.where(moving, cross / np.where(moving, speed2, 1.0), 0.0)
    half = wheelbase_m * u2 / 2
    return np.stack(((u1 - half) / wheel_radius_m, (u1 + half) / wheel_radius_m), axis=-1)


def curvature(derivs: np.ndarray) -> np.ndarray:
    """Signed path curvature ``(x' x x'') / |x'|^3`` (1/m) from derivatives (..., 2, >= 3).

    Where the reference is at rest the path's curvature is the limit along the path, which
    this formula cannot see; it returns 0 there (below 1e-6 m/s).
    """
    v = derivs[..., :, 1]
    a = derivs[..., :, 2]
    speed = np.hypot(v[..., 0], v[..., 1])
    cross = v[..., 0] * a[..., 1] - v[..., 1] * a[..., 0]
    moving = speed > 1e-6
    return np.where(moving, cross / np.where(moving, speed, 1.0) ** 3, 0.0)


def check_feasible(traj: Trajectory, limits: Limits, step_s: float = 0.01) -> Feasibility:
    """Refuse a reference the robot cannot follow, before anything runs.

    Samples `traj` every `step_s` seconds over its horizon (one loop after the ramp, or the
    whole move) and checks the arena, the curvature and the wheel speeds (exact, from
    flatness). Raises
    `TrajectoryError` naming the limit, the first time and position where it is crossed and
    how to fit (the largest omega, or the shortest move). Returns the peak and the margin.
    """
    t = np.arange(0.0, traj.horizon + step_s, step_s)
    d = traj.derivatives(t, 2)
    pos = d[..., 0]
    if limits.arena is not None:
        x0, x1, y0, y1 = limits.arena
        outside = (pos[:, 0] < x0) | (pos[:, 0] > x1) | (pos[:, 1] < y0) | (pos[:, 1] > y1)
        if outside.any():
            k = int(np.argmax(outside))
            raise TrajectoryError(
                f"trajectory {traj.name}: leaves the arena x in [{x0:g}, {x1:g}] m, "
                f"y in [{y0:g}, {y1:g}] m at t={t[k]:.2f} s (x={pos[k, 0]:.3f} m, "
                f"y={pos[k, 1]:.3f} m); reduce the amplitude or move the centre")
    if limits.curvature_per_m is not None:
        kappa = np.abs(curvature(d))
        if np.any(kappa > limits.curvature_per_m):
            k = int(np.argmax(kappa > limits.curvature_per_m))
            raise TrajectoryError(
                f"trajectory {traj.name}: turns with a curvature of {kappa[k]:.3g} 1/m "
                f"(radius {1 / kappa[k]:.3g} m) at t={t[k]:.2f} s (x={pos[k, 0]:.3f} m, "
                f"y={pos[k, 1]:.3f} m), above the {limits.curvature_source} of "
                f"{limits.curvature_per_m:.3g} 1/m; the curvature does not depend on speed: "
                f"make the curve larger")
    w = np.abs(wheel_speeds(d, limits.wheel_radius_m, limits.wheelbase_m))
    peak_per_t = w.max(axis=-1)
    k_peak = int(np.argmax(peak_per_t))
    peak = float(peak_per_t[k_peak])
    limit = limits.wheel_speed_rad_s
    if peak > limit:
        k = int(np.argmax(peak_per_t > limit))
        side = "left" if w[k, 0] >= w[k, 1] else "right"
        raise TrajectoryError(
            f"trajectory {traj.name}: needs a {side} wheel speed of {w[k].max():.3g} rad/s at "
            f"t={t[k]:.2f} s (x={pos[k, 0]:.3f} m, y={pos[k, 1]:.3f} m), above the "
            f"{limits.wheel_speed_source} of {limit:.3g} rad/s (peak {peak:.3g} rad/s at "
            f"t={t[k_peak]:.2f} s); {traj.fit_hint(peak / limit)}")
    return Feasibility(peak, float(t[k_peak]), limit, limit / peak if peak > 0 else math.inf)
