"""The Boe-Bot as the host meets it, and the overhead camera that measures it.

`BoeBot` is the robot: the unicycle kinematics of eq. 30 driven by two continuous-rotation
servos. It receives what the BASIC Stamp outputs, two PULSOUT widths (units of 2 us, 650..850,
750 nominally stops), and turns each into a wheel speed through that servo's own transfer
curve:

    d = (pulse - stop) for the left servo (P13), (stop - pulse) for the right (P12, mirrored)
    target = 0                                               if |d| <= deadband
           = sign(d) top tanh((|d| - deadband) / softness)   otherwise (x reverse_scale if d < 0)

which is nearly linear between 1.4 and 1.6 ms and flat near 1.3 and 1.7 ms. The stop pulse is
mis-trimmed, the two servos differ in top speed, the wheels differ in radius, and the true
wheelbase is not the controller's. Each servo follows its target through a first-order lag,
and each wheel's ground speed carries a multiplicative slip noise (an Ornstein-Uhlenbeck
process, exact discretisation). The pose is the axle midpoint on the floor, heading from the
x axis, counter-clockwise.

`OverheadCamera` is the measurement side, separate so that a rendered-image tracker can take
its place: it decides when frames are exposed (rate, jitter), which are lost, when each pose
reaches the controller (latency), and adds pixel noise converted to metres by the floor scale.

Both are seeded and read no clock: simulated time is whatever the caller advances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gpibot.config import bounds
from gpibot.control.servo_map import PULSE_MAX, PULSE_MIN
from gpibot.errors import SignalError
from gpibot.plants.integrate import rk4_step

TRIM_ROOM = 50
"""How far (PULSOUT units) a trimmed pulse may lie outside the command range 650..850."""

MAX_SUBSTEP_S = 0.005
"""Runge-Kutta step inside `advance`: far below the servo lag and the turn-rate time scale."""


@dataclass(frozen=True)
class ServoParams:
    """One continuous-rotation servo's true transfer curve and lag."""

    stop_pulse: float = field(default=750.0, metadata=bounds(
        ge=700, le=800, doc="pulse width that really stops it (2 us units); 750 when trimmed"))
    top_speed_rad_s: float = field(default=5.03, metadata=bounds(
        gt=0, doc="wheel speed at the ends of the range (rad/s); 48 RPM = 5.03"))
    reverse_scale: float = field(default=1.0, metadata=bounds(
        gt=0, doc="backward top speed relative to forward"))
    softness_units: float = field(default=42.0, metadata=bounds(
        gt=0, doc="tanh scale of the curve (2 us units)"))
    deadband_units: float = field(default=2.0, metadata=bounds(
        ge=0, doc="half-width around the stop pulse with no motion (2 us units)"))
    lag_s: float = field(default=0.06, metadata=bounds(gt=0, doc="first-order lag (s)"))

    def speed(self, offset: float) -> float:
        """Target wheel speed (rad/s, forward positive) for `offset` units toward forward."""
        mag = abs(offset) - self.deadband_units
        if mag <= 0:
            return 0.0
        w = self.top_speed_rad_s * math.tanh(mag / self.softness_units)
        return w if offset > 0 else -self.reverse_scale * w


@dataclass(frozen=True)
class BoeBotParams:
    """The true robot, deliberately not the controller's nominal model (configs/boebot.yaml)."""

    wheel_radius_left_m: float = field(default=0.0334, metadata=bounds(gt=0, doc="m"))
    wheel_radius_right_m: float = field(default=0.0329, metadata=bounds(gt=0, doc="m"))
    wheelbase_m: float = field(default=0.106, metadata=bounds(
        gt=0, doc="distance between the wheels' contact points (m)"))
    left: ServoParams = field(default_factory=lambda: ServoParams(
        stop_pulse=752.0, top_speed_rad_s=5.1, reverse_scale=0.97, lag_s=0.06))
    right: ServoParams = field(default_factory=lambda: ServoParams(
        stop_pulse=747.5, top_speed_rad_s=4.85, reverse_scale=1.02, lag_s=0.07))
    slip_std: float = field(default=0.02, metadata=bounds(
        ge=0, lt=0.5, doc="std of the multiplicative ground-speed noise per wheel"))
    slip_time_s: float = field(default=0.3, metadata=bounds(
        gt=0, doc="correlation time of the slip noise (s)"))


class BoeBot:
    """The simulated robot: `apply_pulses`, `advance`, `pose`.

    State: x, y (m), theta (rad), and the two wheel speeds (rad/s, forward positive).
    Starts at rest at `pose0`.
    """

    def __init__(self, params: BoeBotParams, seed: int,
                 pose0: tuple[float, float, float] = (0.0, 0.0, 0.0), *,
                 pulse_hold_s: float | None = None) -> None:
        """`pulse_hold_s`: a servo drives for this long (s) after each pulse, then relaxes
        (target speed 0) until the next one, as Parallax's servos do without a pulse every
        ~20 ms; for a plant fed the firmware's real pulse train. None: each `apply_pulses`
        holds until the next (callers that set a command and integrate)."""
        if pulse_hold_s is not None and not (math.isfinite(pulse_hold_s) and pulse_hold_s > 0):
            raise SignalError(f"Boe-Bot: pulse_hold_s must be a finite number > 0 s, "
                              f"got {pulse_hold_s!r}")
        self.params = params
        self._hold = math.inf if pulse_hold_s is None else pulse_hold_s
        self._rng = np.random.default_rng(seed)
        self.t = 0.0
        self._x = np.array([*pose0, 0.0, 0.0], dtype=float)
        self._target = np.zeros(2)
        self._slip = np.zeros(2)
        self._slip_ground = np.zeros(2)  # integrals of |ground speed| x slip, and of it (m)
        self._ground = np.zeros(2)
        self._lag = np.array([params.left.lag_s, params.right.lag_s])
        self._radius = np.array([params.wheel_radius_left_m, params.wheel_radius_right_m])
        self.pulses = (round(params.left.stop_pulse), round(params.right.stop_pulse))
        self._pulse_t = 0.0  # when the last pulse came (s)

    def apply_pulses(self, left: int, right: int) -> None:
        """Set the servo pulses the Stamp outputs from now on (PULSOUT units of 2 us).

        The host's commands span 650..850; the firmware adds each servo's trim, so a pulse up
        to `TRIM_ROOM` beyond that range is a real pulse, and the curve saturates it.
        """
        lo, hi = PULSE_MIN - TRIM_ROOM, PULSE_MAX + TRIM_ROOM
        for name, pulse in (("left", left), ("right", right)):
            if isinstance(pulse, bool) or not isinstance(pulse, (int, np.integer)) or \
                    not lo <= pulse <= hi:
                raise SignalError(f"Boe-Bot: {name} pulse must be a whole number of 2 us units "
                                  f"in {lo}..{hi} (the command range plus trim), got {pulse!r}")
        p = self.params
        self.pulses = (int(left), int(right))
        self._pulse_t = self.t
        self._target = np.array([p.left.speed(left - p.left.stop_pulse),
                                 p.right.speed(p.right.stop_pulse - right)])

    def _derivative(self, t: float, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        ground = self._radius * x[3:] * (1.0 + self._slip)
        v = (ground[0] + ground[1]) / 2
        dx = np.empty(5)
        dx[0] = v * math.cos(x[2])
        dx[1] = v * math.sin(x[2])
        dx[2] = (ground[1] - ground[0]) / self.params.wheelbase_m
        dx[3:] = (target - x[3:]) / self._lag
        return dx

    def advance(self, dt: float) -> None:
        """Move the robot forward `dt` seconds of simulated time with the current pulses.

        The slip noise is drawn once per call and held over it, so callers advancing in
        short steps (a few ms) get a smooth, correlated slip.
        """
        dt = float(dt)
        if not math.isfinite(dt) or dt < 0:
            raise SignalError(f"Boe-Bot: advance needs a finite dt >= 0 s, got {dt!r}")
        if dt == 0:
            return
        p = self.params
        if p.slip_std > 0:
            a = math.exp(-dt / p.slip_time_s)
            self._slip = a * self._slip + p.slip_std * math.sqrt(1 - a * a) \
                * self._rng.standard_normal(2)
        # A gap longer than the hold since the last pulse: the servo relaxes for the rest.
        held = min(dt, max(0.0, self._pulse_t + self._hold - self.t))
        for span, target in ((held, self._target), (dt - held, np.zeros(2))):
            if span <= 0:
                continue
            n = max(1, math.ceil(span / MAX_SUBSTEP_S))
            h = span / n
            t0 = self.t
            for j in range(n):
                self._x = rk4_step(self._derivative, t0 + j * h, self._x, target, h)
            self.t = t0 + span
        ground = np.abs(self._radius * self._x[3:]) * dt
        self._slip_ground += ground * self._slip
        self._ground += ground

    @property
    def mean_slip(self) -> tuple[float, float]:
        """(left, right) slip averaged over the ground each wheel has covered so far: the
        share by which the wheel's ground speed was off its servo's, on average. A camera
        cannot tell it from a faster or slower servo, so it is the error of the wheel's
        speed that no calibration over this drive could avoid (0 before any motion)."""
        slipped, ground = self.slip_totals
        mean = np.divide(slipped, ground, out=np.zeros(2), where=ground > 0)
        return float(mean[0]), float(mean[1])

    @property
    def slip_totals(self) -> tuple[np.ndarray, np.ndarray]:
        """The integrals so far, (left, right) each of shape (2,), of the slip times the
        ground each wheel covered, and of that ground (m): `mean_slip` is their ratio, and
        their differences between two times give the mean slip over that span."""
        return self._slip_ground.copy(), self._ground.copy()

    @property
    def pose(self) -> tuple[float, float, float]:
        """``(x_m, y_m, theta_rad)`` of the axle midpoint; theta wrapped to (-pi, pi]."""
        th = math.atan2(math.sin(self._x[2]), math.cos(self._x[2]))
        return float(self._x[0]), float(self._x[1]), th

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """(left, right) true wheel speeds (rad/s, forward positive)."""
        return float(self._x[3]), float(self._x[4])


@dataclass(frozen=True)
class CameraParams:
    """The overhead camera and tracker, end to end, as the controller sees them."""

    fps: float = field(default=30.0, metadata=bounds(gt=0, le=240, doc="frames per second"))
    jitter_s: float = field(default=0.002, metadata=bounds(
        ge=0, doc="std of the exposure time around its nominal slot (s)"))
    drop_probability: float = field(default=0.01, metadata=bounds(
        ge=0, lt=1, doc="chance that the tracker loses a frame"))
    noise_px: float = field(default=0.5, metadata=bounds(ge=0, doc="std of the marker "
                                                                    "position (pixels)"))
    m_per_px: float = field(default=0.004, metadata=bounds(
        gt=0, doc="floor scale (m per pixel): 1.5 m over 352 pixels is about 4 mm"))
    latency_s: float = field(default=0.05, metadata=bounds(
        ge=0, doc="age of a pose when it reaches the controller (s): exposure, transfer, "
                  "tracking"))
    latency_jitter_s: float = field(default=0.003, metadata=bounds(
        ge=0, doc="std of that age (s), never below zero"))


@dataclass(frozen=True)
class FrameTimes:
    """When each frame is exposed and delivered (s), and which are lost. Shapes (K,)."""

    exposed: np.ndarray
    delivered: np.ndarray
    dropped: np.ndarray


class OverheadCamera:
    """Frame timing and pose measurement with pixel noise. Two seeded random streams.

    `timeline` fixes when frames happen; `measure` is called once per exposed frame, in order,
    with the true pose at its exposure time.
    """

    def __init__(self, params: CameraParams, seed: int) -> None:
        self.params = params
        timing, noise = np.random.default_rng(seed).spawn(2)
        self._timing, self._noise = timing, noise

    def timeline(self, duration_s: float) -> FrameTimes:
        """Frames over ``[0, duration_s]``: nominal slots k/fps plus jitter, kept in order."""
        p = self.params
        k = np.arange(math.floor(duration_s * p.fps) + 1)
        period = 1.0 / p.fps
        jitter = np.clip(self._timing.normal(0.0, p.jitter_s, k.size), -0.4 * period,
                         0.4 * period)
        exposed = np.maximum(k * period + jitter, 0.0)
        age = np.maximum(p.latency_s + self._timing.normal(0.0, p.latency_jitter_s, k.size), 0.0)
        # A pipeline delivers in order: a frame never overtakes the one before it.
        delivered = np.maximum.accumulate(exposed + age)
        dropped = self._timing.random(k.size) < p.drop_probability
        dropped[0] = False  # the controller starts from a first measurement
        keep = delivered <= duration_s
        return FrameTimes(exposed[keep], delivered[keep], dropped[keep])

    def measure(self, pose: tuple[float, float, float]) -> np.ndarray:
        """The tracked axle midpoint (m), shape (2,): the pose plus pixel noise."""
        sigma = self.params.noise_px * self.params.m_per_px
        return np.array(pose[:2]) + sigma * self._noise.standard_normal(2)
