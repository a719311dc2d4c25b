"""The flat GPI observer-based controller of section 4 for the Boe-Bot (eq. 30-37).

The flat outputs are the axle midpoint (x1, x2). With the dynamic extension (u1 is a state of
the controller, its derivative an input), the kinematics of eq. 30 give

    [x1'', x2'']^T = M(theta, u1) [u1', u2]^T,  M = [[cos th, -u1 sin th], [sin th, u1 cos th]]

and the controller inverts M with estimated quantities (eq. 31-32) so that each output sees a
double integrator driven by its auxiliary input nu_i. Each nu_i comes from the GPI
compensator of eq. 33,

    nu_i = x_i*'' - [(k_i2 s^2 + k_i1 s + k_i0) / (s (s + k_i3))] (x_i - x_i*),

whose loop around the double integrator has the characteristic polynomial
``s^4 + k_i3 s^3 + k_i2 s^2 + k_i1 s + k_i0`` (eq. 36-37). The velocities in M come from one
GPI observer per axis: the paper's integral-injection observer (m = 1, eq. 34-35), or the
plain one of Fig. 8 (m = 0). Everything runs at the camera rate with exact zero-order-hold
discretisations for whatever interval each frame brings.

Paper versus this implementation (all selectable in `UnicycleConfig`):

- Gain matrix. The paper writes M^-1 with the estimated velocity v_hat. Written with a
  heading h = v_hat/|v_hat| and a signed speed sigma, ``u1' = h . nu`` and
  ``u2 = (h x nu) / sigma``: eq. 32 when sigma = |v_hat| and the robot moves forward, and
  defined at rest (see start below) and when reversing.
- Start from rest (M is singular at V = 0). Every trajectory here starts at rest, the robot
  is placed facing its departure direction (within about 1 rad), and the controller assumes
  that heading (`reset` takes a measured one). The reference starts where the first
  measurement puts the robot and the offset fades out by the rest-to-rest profile
  (`start_blend_s`, `start_blend_speed_m_s`), so nothing asks a robot at rest to move
  sideways. The inverse is regularised, ``u2 = (h x nu) sigma / (sigma^2 + eps^2)`` with
  ``eps = min_speed_m_s``: at rest it asks for no turn, above a few eps it is eq. 32. The
  heading h is dead-reckoned from the controller's own turn-rate command below eps and
  blends continuously into the direction of v_hat between eps and 2 eps, where v_hat stops
  being mostly noise. The speed sigma is the controller's own u1 (`speed_source`), which is
  noise-free and is what M really contains; the paper's |v_hat| is selectable. The commanded
  curvature |u2 / u1| is capped (`max_curvature_per_m`, four times the default rose's peak):
  a robot that spins on the spot while its believed heading is wrong never learns better,
  one that drives shows its heading in v_hat. With the cap, starts 70 degrees off the
  departure heading recover. Until the reference moves (`start_speed_m_s`) the robot waits
  at rest: servos barely move at very low speeds, and the observers settle meanwhile.
- Stops. Once a reference is at rest for good (`Trajectory.rest_after`) and the robot has
  slowed below `min_speed_m_s`, the controller parks: zero wheel speeds, u1 reset to 0,
  compensator frozen. A unicycle cannot remove a sideways error at rest with smooth feedback
  (Brockett), so parking is the honest end of a move. `stop()` parks at once, on demand.
  A robot of a group that the safety layer once held back (`override`) parks only within
  1 cm of its goal, 2 s after the layer last changed its input (then also before its
  reference has crawled its last centimetre), and drives back, with the start's fading
  offset from where it is, once it has left its goal by 1.4 cm: at the stop pulses a
  mis-trimmed servo creeps. A robot never overridden parks as above, for good.
- Heading from the tag. A group's robots are given the tag's measured heading with each
  position (`step`'s `heading`), which then replaces the dead-reckoned one: a robot that the
  safety layer slows to a crawl does not turn as commanded. A single robot is not.
- Saturation and anti-windup. `limit_wheels` (gpibot/control/saturation.py) fits the pair;
  the default, ``feedback``, keeps the reference's own (u1*, u2*) and scales the feedback's
  share of the command until both wheels fit, so a cut only ever pulls u1 towards the
  reference speed. The u1 integrator is then set to the achieved u1 (no windup of the
  dynamic extension; `saturation_tracking_s` > 0 moves it there with a time constant
  instead), and each compensator is conditioned on the achieved
  ``nu_a = u1'_a h + u1_a u2_a h_perp`` (what eq. 30 makes of the saturated, regularised
  command) by Hanus' method: it is fed the error that would have produced nu_a. The
  anti-windup dynamics have the compensator's zeros, the roots of ``k2 s^2 + k1 s + k0``,
  stable for any Hurwitz design. The same conditioning keeps the sideways integral from
  winding up while the regularised inverse cannot turn at rest. Earlier logs shifted the
  pair (``shift``: keep u2, cut u1): noise in u2 became a one-sided cut of u1 that
  the extension remembered, a ratchet that lost the robot (docs/boebot.md).
- Gains. ``gains: auto`` scales every observer and compensator pole by one factor chosen
  from the frame period, latency and noise (`gain_rule.py`, docs/math/gains.md); the
  controller works with the scaled sections (`resolve_gains`), and `gain_report` says what
  was chosen and why. ``paper`` is section 4.3's poles, ``fixed`` the sections as written.
- Latency. A pose that is `age` seconds old updates the observer at its own time; with
  `predict_latency` the estimates are then predicted through the observer's model (and,
  for `model="input"`, the accelerations the controller itself commanded meanwhile) to the
  time the command will reach the wheels, ``t + conditions.command_delay_s`` (the link's
  trip, measured by `gpibot run`; 0 in the simulator), where the reference is taken too: a
  Smith predictor (docs/math/latency.md). The compensator sees the measured position
  advanced by that prediction. The paper's design (`predict_latency` off) compares an old
  position with the current reference.
- Observer model. ``"paper"`` is eq. 34: n = 1, p = 2, v = 0 (z1 = velocity, z2 =
  acceleration). ``"input"`` is n = 2, p = 1 with v = the achieved nu: the observer knows the
  acceleration it asked for and models only the mismatch, which makes prediction through a
  latency far better. Both use the same degree-4 (or degree-3 plain) error polynomial.

The step is deterministic: the same sequence of (t, measurement, age) gives the same commands
bit for bit. No clock is read, nothing is random.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from gpibot.config import bounds
from gpibot.control.bezier import RestToRest
from gpibot.control.gain_rule import (
    GAIN_MODES,
    GainChoice,
    GainRule,
    LoopConditions,
    choose_scale,
    loop_margin,
    scaled,
    slowdown_needed,
)
from gpibot.control.observers import GPIObserver
from gpibot.control.polynomials import first_order, hurwitz_gains, product, second_order
from gpibot.control.saturation import SATURATION_POLICIES, limit_wheels
from gpibot.control.servo_map import ServoMap, ServoMapConfig
from gpibot.control.trajectory import Limits, Trajectory, TrajectoryError, wheel_speeds
from gpibot.control.zoh import ExactHold
from gpibot.errors import DesignError, SignalError


@dataclass(frozen=True)
class ObserverDesign:
    """The velocity observers, one per axis (eq. 34-35).

    Integral injection (m = 1) places the roots of
    ``(s^2 + 2 mu1 sigma1 s + sigma1^2)(s^2 + 2 mu2 sigma2 s + sigma2^2)``; the plain observer
    (m = 0) has one state fewer and places ``(s^2 + 2 mu1 sigma1 s + sigma1^2)(s + plain_pole)``.
    """

    injection: str = field(default="integral", metadata=bounds(
        choices=("integral", "plain"), doc="integral (m = 1, eq. 34) or plain (m = 0, Fig. 8)"))
    model: str = field(default="input", metadata=bounds(
        choices=("paper", "input"),
        doc="paper: n=1, p=2, v=0; input: n=2, p=1, v = commanded acceleration"))
    mu1: float = field(default=1.8, metadata=bounds(gt=0))
    sigma1: float = field(default=3.0, metadata=bounds(gt=0, doc="rad/s"))
    mu2: float = field(default=2.3, metadata=bounds(gt=0))
    sigma2: float = field(default=4.0, metadata=bounds(gt=0, doc="rad/s"))
    plain_pole: float = field(default=4.0, metadata=bounds(
        gt=0, doc="third root of the plain observer (rad/s)"))

    def polynomial(self) -> np.ndarray:
        """The error polynomial, highest power first (degree 4 integral, 3 plain)."""
        first = second_order(self.mu1, self.sigma1)
        if self.injection == "integral":
            return product(first, second_order(self.mu2, self.sigma2))
        return product(first, first_order(self.plain_pole))

    def orders(self) -> tuple[int, int, int]:
        """``(n, p, m)`` of each axis' `GPIObserver`."""
        n, p = (1, 2) if self.model == "paper" else (2, 1)
        return n, p, 1 if self.injection == "integral" else 0


@dataclass(frozen=True)
class CompensatorDesign:
    """The GPI compensator of eq. 33, the same for both axes: closed loop
    ``(s^2 + 2 zeta1 wn1 s + wn1^2)(s^2 + 2 zeta2 wn2 s + wn2^2)`` (section 4.3)."""

    zeta1: float = field(default=1.2, metadata=bounds(gt=0))
    wn1: float = field(default=1.8, metadata=bounds(gt=0, doc="rad/s"))
    zeta2: float = field(default=1.5, metadata=bounds(gt=0))
    wn2: float = field(default=1.9, metadata=bounds(gt=0, doc="rad/s"))

    def polynomial(self) -> np.ndarray:
        """The designed tracking-error polynomial, degree 4, highest power first."""
        return product(second_order(self.zeta1, self.wn1), second_order(self.zeta2, self.wn2))


@dataclass(frozen=True)
class UnicycleConfig:
    """Everything the controller needs besides the reference. Defaults: paper gains,
    nominal Boe-Bot geometry (docs/design.md), latency-aware prediction on."""

    observer: ObserverDesign = field(default_factory=ObserverDesign)
    compensator: CompensatorDesign = field(default_factory=CompensatorDesign)
    gains: str = field(default="auto", metadata=bounds(
        choices=GAIN_MODES,
        doc="auto: the observer and compensator poles scaled by the design rule from the "
            "conditions (docs/math/gains.md); paper: section 4.3's poles; fixed: the "
            "observer and compensator sections as written"))
    conditions: LoopConditions = field(default_factory=LoopConditions)
    gain_rule: GainRule = field(default_factory=GainRule)
    wheel_radius_m: float = field(default=0.033, metadata=bounds(
        gt=0, le=0.1, doc="wheel radius R (m); never the paper's 0.7 typo"))
    wheelbase_m: float = field(default=0.105, metadata=bounds(
        gt=0, le=0.5, doc="distance between the wheels L (m), measured per robot"))
    wheel_speed_limit_rad_s: float | None = field(default=None, metadata=bounds(
        gt=0, doc="saturation of each commanded wheel speed (rad/s); null: the servo map's "
                  "range, the slowest of both wheels' ends in both directions"))
    saturation: str = field(default="feedback", metadata=bounds(
        choices=SATURATION_POLICIES,
        doc="how a wheel pair over the limit is fitted: feedback (keep the reference's "
            "pair, scale the feedback's share), turn_first (keep u1, cut the turn u2), clip "
            "(each wheel), curvature (scale both), shift (keep u2, cut u1: earlier versions)"))
    saturation_tracking_s: float = field(default=0.0, metadata=bounds(
        ge=0, doc="back-calculation time of the speed u1 (s): the dynamic extension moves "
                  "towards the achieved u1 with this time constant; 0: at once"))
    reference_headroom: float = field(default=0.8, metadata=bounds(
        gt=0, le=1, doc="share of the wheel limit a reference may use; the rest is feedback's"))
    max_curvature_per_m: float = field(default=20.0, metadata=bounds(
        gt=0, doc="largest commanded path curvature |u2 / u1| (1/m): no spinning on the spot"))
    min_speed_m_s: float = field(default=0.02, metadata=bounds(
        gt=0, doc="speed scale of the regularised gain matrix and the held heading (m/s)"))
    speed_source: str = field(default="commanded", metadata=bounds(
        choices=("commanded", "estimated"),
        doc="speed in the gain matrix: the controller's own u1, or |v_hat| (eq. 32)"))
    start_speed_m_s: float = field(default=0.002, metadata=bounds(
        gt=0, doc="the robot waits at rest until the reference is this fast (or has moved "
                  "1 cm): servos barely move at lower speeds, and the observers settle"))
    start_blend_s: float = field(default=5.0, metadata=bounds(
        ge=0, doc="shortest time over which the start offset fades out of the reference (s)"))
    start_blend_speed_m_s: float = field(default=0.02, metadata=bounds(
        gt=0, doc="fastest the start offset may fade (m/s); longer fades for larger offsets"))
    latency_s: float = field(default=0.0, metadata=bounds(
        ge=0, le=1, doc="measurement age assumed when a step does not give one (s)"))
    predict_latency: bool = field(default=True, metadata=bounds(
        doc="predict the estimates over the measurement age (off: the paper)"))
    feedback: str = field(default="estimated", metadata=bounds(
        choices=("measured", "estimated"),
        doc="position fed to the compensator: the measurement (eq. 33) or the observer's"))
    servo: ServoMapConfig = field(default_factory=ServoMapConfig)

    def wheel_limit(self) -> float:
        """The saturation of each wheel command (rad/s): the configured limit, or the servo
        map's range when none is configured."""
        if self.wheel_speed_limit_rad_s is not None:
            return self.wheel_speed_limit_rad_s
        return ServoMap(self.servo).max_speed_rad_s

    def limits(self, arena: tuple[float, float, float, float] | None = None) -> Limits:
        """The limits a reference must respect: the wheel limit times the headroom."""
        return Limits(self.wheel_radius_m, self.wheelbase_m,
                      self.wheel_limit() * self.reference_headroom, arena,
                      f"reference limit (controller.wheel_speed_limit_rad_s "
                      f"{self.wheel_limit():.3g} x controller.reference_headroom "
                      f"{self.reference_headroom:g})",
                      self.max_curvature_per_m * self.reference_headroom,
                      f"controller.max_curvature_per_m {self.max_curvature_per_m:g} x "
                      f"controller.reference_headroom {self.reference_headroom:g}")


LEGACY_CONTROLLER = {"saturation": "shift", "saturation_tracking_s": 0.0, "gains": "fixed"}
"""What a controller section written before a key existed meant by its absence: a session
log keeps its config, and replays with the behaviour it ran with (gpibot/replay/rerun.py)."""


def paper_design(config: UnicycleConfig) -> UnicycleConfig:
    """The paper's structure with its gains and the config's robot: eq. 34 observers with
    v = 0, the measured position in eq. 33, |v_hat| in the gain matrix, no latency
    prediction, section 4.3's poles (``gains: paper``). Saturation stays the config's."""
    return replace(config, predict_latency=False, feedback="measured", speed_source="estimated",
                   gains="paper", observer=replace(config.observer, model="paper"))


def to_plain(obj: object) -> dict:
    """A frozen dataclass as a plain dict (for JSON and YAML)."""
    return asdict(obj)  # type: ignore[call-overload]


def reference_figures(config: UnicycleConfig, trajectory: Trajectory, step_s: float = 0.05
                      ) -> tuple[float, float, float]:
    """(typical speed m/s, peak wheel speed rad/s, rate rad/s) of a reference, sampled
    every `step_s` over its horizon. The typical speed is the median where the reference
    moves at more than half its peak speed; the rate is the median of ``|x'''| / |x''|``
    where the acceleration is over 1 % of its peak: omega for a circle at omega, the
    typical rate of its harmonics for other curves (peaks would measure the start ramp)."""
    t = np.arange(0.0, trajectory.horizon + step_s, step_s)
    d = trajectory.derivatives(t, 3)
    speed = np.hypot(d[:, 0, 1], d[:, 1, 1])
    typical = float(np.median(speed[speed >= 0.5 * speed.max()])) if speed.max() > 0 else 0.0
    peak_wheel = float(np.abs(wheel_speeds(d[..., :3], config.wheel_radius_m,
                                           config.wheelbase_m)).max())
    accel = np.hypot(d[:, 0, 2], d[:, 1, 2])
    some = accel > 0.01 * accel.max()
    rate = float(np.median(np.hypot(d[some, 0, 3], d[some, 1, 3]) / accel[some])) \
        if some.any() else 0.0
    return typical, peak_wheel, rate


def resolve_gains(config: UnicycleConfig, trajectory: Trajectory
                  ) -> tuple[UnicycleConfig, tuple[str, GainChoice | None] | None]:
    """The config with the gains in force written into its observer and compensator
    sections (``gains: fixed``), and (mode, the rule's choice or None); None for a config
    that was fixed already."""
    if config.gains == "fixed":
        return config, None
    paper_obs, paper_comp = ObserverDesign(), CompensatorDesign()
    if config.gains == "paper":
        obs = replace(config.observer, mu1=paper_obs.mu1, sigma1=paper_obs.sigma1,
                      mu2=paper_obs.mu2, sigma2=paper_obs.sigma2,
                      plain_pole=paper_obs.plain_pole)
        return (replace(config, gains="fixed", observer=obs, compensator=paper_comp),
                ("paper", None))
    speed, peak_wheel, _ = reference_figures(config, trajectory)
    wheel_gain = config.wheelbase_m / (2 * config.wheel_radius_m
                                       * max(speed, config.min_speed_m_s))
    choice = choose_scale(config.gain_rule, config.conditions, config.observer,
                          config.compensator, config.predict_latency,
                          config.feedback == "measured", wheel_gain,
                          max(config.wheel_limit() - peak_wheel, 0.0))
    obs, comp = scaled(config.observer, config.compensator, choice.scale)
    return replace(config, gains="fixed", observer=obs, compensator=comp), ("auto", choice)


def check_bandwidth(config: UnicycleConfig, trajectory: Trajectory) -> None:
    """Refuse a reference faster than the loop can follow with the gains in force: raises
    `TrajectoryError` naming the slower time scale that fits (docs/math/gains.md)."""
    _, _, rate = reference_figures(config, trajectory)
    poly = config.compensator.polynomial()
    factor = slowdown_needed(poly, rate, config.gain_rule.max_sensitivity)
    if factor > 1.0:
        c = config.conditions
        raise TrajectoryError(
            f"trajectory {trajectory.name}: changes at {rate:.3g} rad/s, faster than the loop "
            f"follows with these gains (|S| at that rate above "
            f"controller.gain_rule.max_sensitivity {config.gain_rule.max_sensitivity:g}; "
            f"crossover {loop_margin(poly)[0]:.3g} rad/s, conditions "
            f"{1 / c.frame_interval_s:.3g} fps, {1e3 * c.latency_s:.0f} ms latency, "
            f"{1e3 * c.noise_m:.2g} mm noise); {trajectory.fit_hint(factor)}")


@dataclass(frozen=True)
class Command:
    """One controller output, everything a log or a plot needs.

    wheel_speeds: (left, right) rad/s, forward positive, after saturation; pulses: (left,
    right) PULSOUT widths (2 us units) from the servo map; saturated: the wheel pair was
    limited. t: the step's time (s). position, velocity: the estimates (m, m/s), shape (2,),
    at the time the command reaches the wheels, t + `command_delay_s` (predicted over the
    measurement age and that delay when enabled); reference: shape (2, 3), x*, x*', x*''
    (m, m/s, m/s^2) as tracked at that time, the trajectory plus the fading start offset;
    nu: achieved auxiliary
    inputs (m/s^2), shape (2,); u1 (m/s) and u2 (rad/s): the unicycle inputs; mode:
    "waiting" (no measurement yet), "run", "rest" (parked at the end of a move) or
    "stopped" (by `stop`).
    """

    t: float
    wheel_speeds: tuple[float, float]
    pulses: tuple[int, int]
    saturated: bool
    position: np.ndarray
    velocity: np.ndarray
    reference: np.ndarray
    nu: np.ndarray
    u1: float
    u2: float
    mode: str


_PROFILE_PEAK_SLOPE = float(np.max(RestToRest(0.0, 1.0, 0.0, 1.0).derivatives(
    np.linspace(0.0, 1.0, 2001), 1)[:, 1]))
"""Peak of rho' for the rest-to-rest profile over a unit time: a fade of d metres over T
seconds moves at most d * this / T m/s."""


def _reference_inputs(ref: np.ndarray) -> tuple[float, float]:
    """(u1*, u2*) (m/s, rad/s) that the reference ``ref`` (2, 3) needs by flatness: its
    speed and turn rate (0 at rest)."""
    (_, vx, ax), (_, vy, ay) = ref.tolist()
    speed2 = vx * vx + vy * vy
    if speed2 < 1e-18:
        return 0.0, 0.0
    return math.sqrt(speed2), (vx * ay - vy * ax) / speed2


_PARK_AFTER_OVERRIDE_S = 2.0
"""A robot the safety layer held back has not finished its move: it parks only once it has
run this long (s) on its own inputs again, so that it may speed up and reach its goal."""

_PARK_NEAR_GOAL_M = 0.01
"""A robot the safety layer held back parks only this close to its goal (m): slowed by its
neighbours or turning on the spot, it may be slow long after its reference has ended, far
from where it should be; a robot never held back parks as a single robot does."""

_REAPPROACH_M = 0.014
"""A parked robot that the safety layer once held back and that has left its goal by more
than this (m) drives back to it: at the stop pulses a mis-trimmed servo creeps (about 1 mm/s
on the simulated bench), and a group's robot cannot count on having parked for good. The gap
to `_PARK_NEAR_GOAL_M` keeps it from starting and parking on alternate frames."""

_AT_REST = (0.0, 0.0)
"""nu (m/s^2) of both axes before the first command and while the robot is held."""


@dataclass(frozen=True)
class _Given:
    """What a running step decided before its wheel pair was chosen, so that `override`
    can give another pair in its place: t and tw (s), dt (s), the position error e (m, (2,)),
    the compensator's nu (m/s^2, (2,)), the heading (unit vector), the extension's u1
    before the step and its wanted derivative (m/s, m/s^2) and its wanted u1 (m/s)."""

    t: float
    tw: float
    dt: float
    e: np.ndarray
    nu: np.ndarray
    heading: tuple[float, float]
    u1_old: float
    u1_dot: float
    u1_wanted: float


class GPICompensator:
    """Eq. 33 for both axes as a state-space system, stepped exactly with e held.

    ``C(s) = (k2 s^2 + k1 s + k0) / (s^2 + k3 s) = k2 + ((k1 - k2 k3) s + k0) / (s^2 + k3 s)``,
    realised as ``w2' = -k3 w2 + e``, ``w1' = w2``, output ``(k1 - k2 k3) w2 + k0 w1 + k2 e``.
    w1 is the integral state. State shape (2, 2): one row per axis, columns (w2, w1); in that
    order A is lower triangular, which keeps scipy's expm on its fast general path (it takes
    a slow exact path for upper triangular matrices).
    """

    def __init__(self, poly: np.ndarray) -> None:
        self.gains = hurwitz_gains(poly, 4, "Boe-Bot tracking controller")
        k0, k1, k2, k3 = self.gains
        self.A = np.array([[-k3, 0.0], [1.0, 0.0]])
        self.B = np.array([[1.0], [0.0]])
        self.C = np.array([k1 - k2 * k3, k0])
        self.D = float(k2)
        self._hold = ExactHold(self.A, self.B)
        self.state = np.zeros((2, 2))

    def output(self, e: np.ndarray) -> np.ndarray:
        """``C(s) e`` now, for position errors e (m), shape (2,). Units m/s^2."""
        return self.state @ self.C + self.D * e

    def advance(self, dt: float, e_held: np.ndarray) -> None:
        """Move the state `dt` seconds with the error `e_held` (2,) held over the step."""
        self.state = self._hold.step(dt, self.state, e_held[:, None])


class UnicycleController:
    """The section 4 controller for one robot following `trajectory`.

    Call `reset` (optional: the first measurement resets it too), then `step` once per frame.
    """

    def __init__(self, config: UnicycleConfig, trajectory: Trajectory) -> None:
        config, self.gain_choice = resolve_gains(config, trajectory)
        self.config = config
        self.trajectory = trajectory
        self.servo = ServoMap(config.servo)
        self.wheel_limit = config.wheel_limit()
        if self.wheel_limit > self.servo.max_speed_rad_s:
            raise DesignError(
                f"controller: wheel_speed_limit_rad_s {self.wheel_limit:g} is "
                f"above what the servo map reaches ({self.servo.max_speed_rad_s:.3g} rad/s)")
        n, p, m = config.observer.orders()
        self._n = n
        self.observer = GPIObserver(n, p, config.observer.polynomial(), m=m, batch=(2,),
                                    name=f"Boe-Bot {config.observer.injection} observer")
        # Prediction over the latency runs the observer's chain open-loop on a copy of its
        # state, so the observer itself only ever sees real measurements. The chain is kept
        # in reversed state order: the integrator chain is then lower triangular, which keeps
        # scipy's expm off its slow path for upper triangular matrices.
        self._chain = ExactHold(self.observer.F_open[::-1, ::-1],
                                self.observer.G_open[::-1, :1])
        self.compensator = GPICompensator(config.compensator.polynomial())
        self.command_delay_s = config.conditions.command_delay_s if config.predict_latency \
            else 0.0
        """How long after a step its command reaches the wheels (s): the step works at that
        time (`step`); 0 without latency prediction (the paper compares with the reference
        now)."""
        self.reset()

    def check_bandwidth(self) -> None:
        """Refuse (`TrajectoryError`) a reference faster than the loop can follow with the
        gains in force; part of the feasibility check that runs before the robot moves."""
        check_bandwidth(self.config, self.trajectory)

    def gain_report(self) -> dict:
        """The gains in force and where they came from, for summaries and logs: the mode,
        the observer's injection gains and the compensator's k0..k3 (low power first), the
        designs they come from, the conditions, and for ``auto`` the rule's choice."""
        cfg = self.config
        out: dict = {
            "mode": self.gain_choice[0] if self.gain_choice else "fixed",
            "observer_gains": self.observer.gains.tolist(),
            "compensator_gains": self.compensator.gains.tolist(),
            "observer": to_plain(cfg.observer), "compensator": to_plain(cfg.compensator),
            "conditions": to_plain(cfg.conditions),
        }
        if self.gain_choice and self.gain_choice[1] is not None:
            out["rule"] = to_plain(self.gain_choice[1])
        return out

    # -- state -------------------------------------------------------------------------

    def reset(self, heading: float | None = None) -> None:
        """Forget everything; the next measurement starts the loop. The robot is assumed at
        rest facing `heading` (rad), by default the trajectory's departure heading."""
        self._heading0 = self.trajectory.start_pose()[2] if heading is None else float(heading)
        self._started = False
        self._stopped = False
        self._parked = False
        self._t: float | None = None
        self._obs_t = 0.0
        self._u1 = 0.0
        self._u2 = 0.0
        self._h = (math.cos(self._heading0), math.sin(self._heading0))
        self._e_held = np.zeros(2)
        self._given: _Given | None = None
        self._overridden_tw = -math.inf
        # (controller time s, achieved nu (m/s^2) of both axes from then on), in time order.
        self._history: list[tuple[float, tuple[float, float]]] = []
        self._offset = np.zeros(2)
        self._blend: RestToRest | None = None
        self.compensator.state[...] = 0.0

    def stop(self) -> None:
        """Park now and stay parked: every later step commands the stop pulses. The observer
        keeps running so estimates stay valid; `reset` starts again."""
        self._stopped = True
        self._u1 = self._u2 = 0.0

    @property
    def heading_rad(self) -> float:
        """The controller's heading estimate (rad, in (-pi, pi]): the one its last step
        decoupled with (dead-reckoned at low speed, the estimated velocity's direction
        above), or the assumed start heading before it has run."""
        return math.atan2(self._h[1], self._h[0])

    def override(self, command: Command, u1: float, u2: float) -> Command:
        """The command this step gave, with its unicycle inputs replaced by (u1 m/s, u2
        rad/s) from the safety layer: wheels, pulses and the controller's own state (the
        dynamic extension, heading, the compensator's conditioning, the observer's input
        record) as if it had given these. Called right after `step`, at most once per step,
        and only on a running step (mode "run"): a robot that waits, rests or is stopped
        gives zero inputs, and is an obstacle to the others, not a robot to steer.

        Overriding with the command's own (u1, u2) changes nothing, bit for bit."""
        g = self._given
        if g is None or command.mode != "run" or command.t != g.t:
            raise SignalError(f"controller: override needs the command of the step just "
                              f"run, once, in mode run; got one at t={command.t} in mode "
                              f"{command.mode}")
        u1, u2 = float(u1), float(u2)
        if not (math.isfinite(u1) and math.isfinite(u2)):
            raise SignalError(f"controller: override inputs must be finite, got u1={u1}, "
                              f"u2={u2}")
        self._given = None
        self._overridden_tw = g.tw
        if self._n == 2:
            self._history.pop()  # the step's own record, which this one replaces
        return self._apply(g, u1, u2, command.saturated, command.position, command.velocity,
                           command.reference)

    # -- the step ----------------------------------------------------------------------

    def step(self, t: float, measurement: ArrayLike | None,
             age: float | None = None, reference: np.ndarray | None = None,
             heading: float | None = None) -> Command:
        """One frame at controller time t (s).

        measurement: the tracked axle midpoint (m), shape (2,), or None for a lost frame.
        age: how old the measurement is (s); None uses `config.latency_s`.
        reference: ``trajectory.derivatives(t + command_delay_s, 2)``, shape (2, 3), for a
        caller that has evaluated it already (a replay evaluates all of a log's times in one
        call, which gives the same numbers); None evaluates it here.
        heading: the tag's measured heading (rad) with the measurement, or None. Given, it
        replaces the heading dead-reckoned from the commanded turn rates, advanced over the
        age and the command delay at the last turn rate (a group's robots: one the safety
        layer slows to a crawl does not turn as commanded; docs/group_safety.md). A single
        robot is not given one, and keeps the design above.

        The command this step gives reaches the wheels `command_delay_s` later, at
        ``tw = t + command_delay_s``; the controller works at that time (a Smith predictor,
        docs/math/latency.md): the reference is taken at tw, the estimates are predicted to
        tw through the commands already sent, and each command is recorded as acting from
        its own tw.
        """
        t, y, age = self._checked(t, measurement, age)
        if heading is not None and not math.isfinite(heading):
            raise SignalError(f"controller: heading must be finite (rad), got {heading}")
        self._given = None
        tw = t + self.command_delay_s
        ref = self._reference(tw, reference)
        if not self._started:
            if y is None:
                return self._idle(t, ref, "waiting")
            self._start(t, y, age)
        assert self._t is not None  # set by _start
        dt = t - self._t
        self._t = t
        measured = y is not None and heading is not None
        y, pos, vel, pos_m = self._observe(t - age, tw, y)
        if self._stopped:
            self._record(tw, _AT_REST)
            return self._idle(t, ref, "stopped", pos, vel)
        if self._blend is None:
            # Servos barely move at very low speeds (deadband, mis-trimmed stop), so the robot
            # waits at rest, its observers settling, until the reference really moves.
            if not self._reference_moves(ref):
                self._record(tw, _AT_REST)
                return self._idle(t, ref, "waiting", pos, vel)
            self._begin(tw, pos, ref)
            dt = 0.0  # the controller's integrators start now
        blend = self._blend
        assert blend is not None  # set by _begin
        if tw < blend.t2:  # afterwards the start offset has faded out exactly
            ref = ref + self._offset[:, None] * blend.derivatives(tw, 2)
        if measured:
            assert heading is not None
            ahead = heading + self._u2 * (age + self.command_delay_s)
            self._h = (math.cos(ahead), math.sin(ahead))
        elif dt > 0:
            # The heading the robot has now, if it obeyed the last turn-rate command.
            c, s = math.cos(self._u2 * dt), math.sin(self._u2 * dt)
            hx, hy = self._h
            self._h = (c * hx - s * hy, s * hx + c * hy)
        if self._parked and self._left_goal(pos):
            self._parked = False
            ref = ref + self._offset[:, None] * self._begin(tw, pos, ref).derivatives(tw, 2)
            self.compensator.state[...] = 0.0
            self._e_held = np.zeros(2)
            dt = 0.0  # the controller's integrators start again now
        elif self._parked or self._should_park(tw, pos, vel):
            self._parked = True
            self._u1 = self._u2 = 0.0
            self._record(tw, _AT_REST)
            return self._idle(t, ref, "rest", pos, vel)
        # Measured feedback is the measurement advanced by the predicted motion.
        fed = pos if self.config.feedback == "estimated" or y is None else y + (pos - pos_m)
        return self._feedback(t, tw, dt, ref, fed - ref[:, 0], pos, vel)

    # -- pieces of the step ------------------------------------------------------------

    def _checked(self, t: float, measurement: ArrayLike | None, age: float | None
                 ) -> tuple[float, np.ndarray | None, float]:
        """The step's inputs as floats, (t s, measurement (2,) m or None, age s); raises
        `SignalError` naming what is wrong."""
        t = float(t)
        if not math.isfinite(t) or (self._t is not None and t < self._t):
            raise SignalError(f"controller: time must be finite and non-decreasing, got t={t} "
                              f"after {self._t}")
        age = self.config.latency_s if age is None else float(age)
        if not (math.isfinite(age) and age >= 0):
            raise SignalError(f"controller: measurement age must be >= 0 s, got {age}")
        if measurement is None:
            return t, None, age
        y = np.asarray(measurement, dtype=float).reshape(-1)
        if y.shape != (2,) or not np.isfinite(y).all():
            raise SignalError(f"controller: measurement must be 2 finite numbers (m), "
                              f"got {measurement!r}; pass None for a lost frame")
        return t, y, age

    def _reference(self, tw: float, reference: np.ndarray | None) -> np.ndarray:
        """The reference at tw (s), shape (2, 3): evaluated here, or the caller's, checked."""
        if reference is None:
            return self.trajectory.derivatives(tw, 2)
        ref = np.array(reference, dtype=float)  # a copy: the Command keeps it
        if ref.shape != (2, 3) or not np.isfinite(ref).all():
            raise SignalError(f"controller: reference must be 2 x 3 finite numbers (m, "
                              f"m/s, m/s^2 per axis), got shape {ref.shape}")
        return ref

    def _observe(self, t_meas: float, tw: float, y: np.ndarray | None
                 ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:
        """Update the observer with y taken at t_meas (s) and predict to tw (s).

        Returns (y, or None if it was older than what the observer had seen; predicted
        position, velocity; the observer's own position at its time), shapes (2,)."""
        if y is not None and t_meas <= self._obs_t:
            y = None  # older than what the observer has seen: nothing new to learn
        if t_meas > self._obs_t:
            self._advance_observer(self._obs_t, t_meas, y)
            self._obs_t = t_meas
        self._prune_history()
        pos_m, vel_m = self._estimates(self.observer.state)
        if self.config.predict_latency and tw > self._obs_t:
            pos, vel = self._estimates(self._predict(self._obs_t, tw))
        else:
            pos, vel = pos_m, vel_m
        return y, pos, vel, pos_m

    def _feedback(self, t: float, tw: float, dt: float, ref: np.ndarray, e: np.ndarray,
                  pos: np.ndarray, vel: np.ndarray) -> Command:
        """Eq. 33 on the position error e (m, (2,)), the regularised inverse of eq. 32, the
        wheel limit and the anti-windup; the command given at t, acting from tw (s)."""
        if dt > 0:
            self.compensator.advance(dt, self._e_held)
        nu = ref[:, 2] - self.compensator.output(e)
        # The rest of the step is arithmetic on a handful of numbers: plain floats.
        (hx, hy), sigma = self._decoupling(*vel.tolist())
        nx, ny = nu.tolist()
        eps = self.config.min_speed_m_s
        u1_dot = hx * nx + hy * ny
        u2 = (hx * ny - hy * nx) * sigma / (sigma * sigma + eps * eps)
        u1_old = self._u1
        cfg = self.config
        u1 = u1_old + u1_dot * dt
        # Turning much tighter than any reference would is never needed, and turning on the
        # spot at low speed is what makes the heading unobservable: cap the curvature.
        cap = cfg.max_curvature_per_m * abs(u1)
        u2 = min(max(u2, -cap), cap)
        u1_a, u2, saturated = limit_wheels(cfg.saturation, u1, u2, cfg.wheel_radius_m,
                                           cfg.wheelbase_m, self.wheel_limit,
                                           _reference_inputs(ref))
        self._given = _Given(t, tw, dt, e, nu, (hx, hy), u1_old, u1_dot, u1)
        return self._apply(self._given, u1_a, u2, saturated, pos, vel, ref)

    def _apply(self, g: _Given, u1_a: float, u2: float, saturated: bool, pos: np.ndarray,
               vel: np.ndarray, ref: np.ndarray) -> Command:
        """Give (u1_a m/s, u2 rad/s) at the end of the step `g`: the dynamic extension, the
        heading, the compensator's conditioning and the observer's input record follow the
        given pair, whether the wheel limit or the safety layer (`override`) chose it."""
        cfg = self.config
        hx, hy = g.heading
        dt = g.dt
        u1 = g.u1_wanted
        if u1_a != u1 and cfg.saturation_tracking_s > 0:
            # Back-calculation: the extension keeps only a share of the cut, so a cut in one
            # frame is not remembered in full.
            u1 = u1 + (u1_a - u1) * -math.expm1(-dt / cfg.saturation_tracking_s)
        else:
            u1 = u1_a
        u1_dot_a = (u1 - g.u1_old) / dt if dt > 0 else g.u1_dot
        # What the kinematics make of it (eq. 30 differentiated): the sideways part is u1 u2,
        # which the regularised inverse deliberately leaves short at low speed.
        achieved = (u1_dot_a * hx - u1_a * u2 * hy, u1_dot_a * hy + u1_a * u2 * hx)
        nu_a = np.array(achieved)
        # Hanus conditioning: the error that would have produced the achieved output.
        self._e_held = g.e + (g.nu - nu_a) / self.compensator.D
        self._u1, self._u2, self._h = u1, u2, (hx, hy)
        self._record(g.tw, achieved)

        R, L = cfg.wheel_radius_m, cfg.wheelbase_m
        wheels = ((u1_a - L * u2 / 2) / R, (u1_a + L * u2 / 2) / R)
        return Command(g.t, wheels, self.servo.pulses(*wheels), saturated, pos, vel, ref,
                       nu_a, u1_a, u2, "run")

    def _start(self, t: float, y: np.ndarray, age: float) -> None:
        self.observer.reset(y)
        self._obs_t = t - age
        self._t = t
        self._started = True

    def _reference_moves(self, ref: np.ndarray) -> bool:
        x0, y0, _ = self.trajectory.start_pose()
        return (float(np.hypot(*ref[:, 1])) >= self.config.start_speed_m_s
                or math.dist((x0, y0), ref[:, 0]) >= 0.01)

    def _begin(self, t: float, pos: np.ndarray, ref: np.ndarray) -> RestToRest:
        # The robot is never exactly on the start mark. Rather than asking a unicycle at rest
        # for a sideways correction it cannot make, the reference starts where the robot is
        # and the offset fades out by the rest-to-rest profile while the robot moves.
        self._offset = pos - ref[:, 0]
        distance = float(np.hypot(*self._offset))
        blend = max(self.config.start_blend_s,
                    _PROFILE_PEAK_SLOPE * distance / self.config.start_blend_speed_m_s)
        self._blend = RestToRest(t, t + max(blend, 1e-3), 1.0, 0.0)
        return self._blend

    def _idle(self, t: float, ref: np.ndarray, mode: str, pos: np.ndarray | None = None,
              vel: np.ndarray | None = None) -> Command:
        pos = ref[:, 0].copy() if pos is None else pos
        vel = np.zeros(2) if vel is None else vel
        return Command(t, (0.0, 0.0), self.servo.stop_pulses, False, pos, vel, ref,
                       np.zeros(2), 0.0, 0.0, mode)

    def _should_park(self, t: float, pos: np.ndarray, vel: np.ndarray) -> bool:
        """Whether the step at t (s) ends the move of a robot at `pos` (2,) (m) moving at
        `vel` (2,) (m/s): it has slowed, and the reference is at rest for good; or, for a
        robot the safety layer ever held back, 2 s on its own inputs again and within
        `_PARK_NEAR_GOAL_M` of its goal, whether or not its reference has ended there (its
        last centimetre takes the rest-to-rest profile seconds, which a robot that drove
        there after being held back would spend looping about its goal at a crawl)."""
        rest = self.trajectory.rest_after
        if rest is None or float(np.hypot(*vel)) >= self.config.min_speed_m_s:
            return False
        if self._overridden_tw == -math.inf:
            return t >= rest
        assert self._blend is not None  # a robot overridden has begun its move
        return t - self._overridden_tw >= _PARK_AFTER_OVERRIDE_S and t >= self._blend.t2 \
            and self._from_goal(pos) < _PARK_NEAR_GOAL_M

    def _left_goal(self, pos: np.ndarray) -> bool:
        """Whether a parked robot at `pos` (2,) (m) must drive back to its goal: only one
        that the safety layer once held back (`_REAPPROACH_M`)."""
        return self._overridden_tw > -math.inf and self._from_goal(pos) > _REAPPROACH_M

    def _from_goal(self, pos: np.ndarray) -> float:
        """Distance (m) from `pos` (2,) (m) to where the reference comes to rest for good."""
        rest = self.trajectory.rest_after
        assert rest is not None  # only a reference that comes to rest has a goal
        return math.dist(pos, self.trajectory.derivatives(rest, 0)[:, 0])

    def _estimates(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) of both axes from an observer state (2, N): shapes (2,)."""
        m = self.observer.m
        return state[:, m].copy(), state[:, m + 1].copy()

    def _advance_observer(self, t0: float, t1: float, y: np.ndarray | None) -> None:
        """Step the observer from t0 to t1 (s) with the sample y taken at t1.

        With the input model, v is the time average of the commands over the step: one
        observer step per frame keeps the observer's own sampling assumption (how y moves
        between samples) intact, at an O(dt^2) cost in how the commands are integrated.
        """
        sx = sy = 0.0
        for a, b, (nx, ny) in self._segments(t0, t1):
            sx += (b - a) * nx
            sy += (b - a) * ny
        self.observer.step(t1 - t0, np.array((sx / (t1 - t0), sy / (t1 - t0))), y)

    def _predict(self, t0: float, t1: float) -> np.ndarray:
        """The observer state run open-loop from t0 to t1 (s) through the commands: (2, N)."""
        state = self.observer.state[:, ::-1]
        for a, b, nu in self._segments(t0, t1) or [(t0, t1, _AT_REST)]:
            state = self._chain.step(b - a, state, np.array(nu).reshape(2, 1))
        return state[:, ::-1]

    def _segments(self, t0: float, t1: float
                  ) -> list[tuple[float, float, tuple[float, float]]]:
        """Pieces (a, b, nu) of [t0, t1] over which one achieved nu was in force; empty for
        the paper model, whose observer has no known input."""
        if self._n == 1:
            return []
        out = []
        a, nu = t0, _AT_REST
        for tc, v in self._history:  # in time order
            if tc >= t1:
                break
            if tc > a:
                out.append((a, tc, nu))
                a = tc
            nu = v
        out.append((a, t1, nu))
        return out

    def _record(self, t: float, nu: tuple[float, float]) -> None:
        if self._n == 2:
            self._history.append((t, nu))

    def _prune_history(self) -> None:
        # Keep the command in force at the observer's time and everything after it.
        while len(self._history) > 1 and self._history[1][0] <= self._obs_t:
            self._history.pop(0)

    def _decoupling(self, vx: float, vy: float) -> tuple[tuple[float, float], float]:
        """Heading h (unit vector) and signed speed sigma (m/s) for the gain matrix, from the
        estimated velocity (vx, vy) (m/s)."""
        vmin = self.config.min_speed_m_s
        sign = 1.0 if self._u1 >= 0 else -1.0
        vx, vy = sign * vx, sign * vy  # along the robot's nose, also when reversing
        speed = math.hypot(vx, vy)
        # Below vmin the direction of v_hat is mostly noise: use the dead-reckoned heading;
        # above 2 vmin trust v_hat alone; in between, blend linearly (h stays continuous).
        w = min(max(speed / vmin - 1.0, 0.0), 1.0)
        k = w / speed if w > 0 else 0.0
        bx, by = (1.0 - w) * self._h[0] + k * vx, (1.0 - w) * self._h[1] + k * vy
        norm = math.hypot(bx, by)
        h = (bx / norm, by / norm) if norm > 0 else self._h
        return h, (self._u1 if self.config.speed_source == "commanded" else sign * speed)
