"""The pulse programme of `gpibot calibrate servos`, and the homing manoeuvre.

Pulse widths are PULSOUT units (750 nominal stop). The left wheel goes forward above its
stop, the right wheel below (mirrored), so ``(750 + d, 750 + d)`` spins the robot in place
and ``(750 + d, 750 - d)`` drives it straight. The programme, in order:

1. rest at 750: how far each wheel creeps at the nominal stop;
2. spins at +-100, +-60, +-35, +-20 (the top of the curve; the first two also tell a robot
   that does not move);
3. a sweep of spins from -21 to +21 in steps of 3, across every stop pulse of the servo
   spread (740..760), for the stop pulses and deadbands;
4. straight runs out and back at 25, 50 and 100 units, which separate the wheels' sum
   from their difference (the wheelbase);
5. pivots on one wheel, each wheel each way, at 40 and 100 units;
6. spins at +-45 and +-80 (the knee of the curve); rest.

Every change of step is a step input to both lags. Spins and pivots stay in place, so the
spins are held longest: the wheels' slip on the floor averages out only over time, and the
radius ratio is a difference of the two wheels' speeds. The runs come back (no homing
between a run out and its run back); whatever drift is left (a mis-trimmed wheel creeps),
homing removes between steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpibot.control.servo_map import ServoMap, ServoMapConfig

STOP = 750


@dataclass(frozen=True)
class Step:
    """Hold `left`, `right` (PULSOUT units) for `seconds` (s); `label` says what it is;
    `home_after` False for a run out that the next step brings back."""

    left: int
    right: int
    seconds: float
    label: str
    home_after: bool = True


SPIN_STEPS = 3.5
"""Spins last this many pulse steps: they stay in place, so they are the cheapest robot
time, and the wheels' ratio is an average over time (the slip)."""
RUN_STEPS = 1.5
PIVOT_STEPS = 1.5
"""Straight runs and pivots last this many pulse steps."""


def programme(step_s: float = 0.8) -> list[Step]:
    """The calibration programme: the sweep's steps last `step_s` (s), the other steps
    `SPIN_STEPS`, `RUN_STEPS` or `PIVOT_STEPS` times that."""
    steps = [Step(STOP, STOP, step_s, "rest at 750")]
    spin, run, pivot = SPIN_STEPS * step_s, RUN_STEPS * step_s, PIVOT_STEPS * step_s
    for d in (100, -100, 60, -60, 35, -35, 20, -20):
        steps.append(Step(STOP + d, STOP + d, spin, f"spin {d:+d}"))
    for d in range(-21, 22, 3):
        steps.append(Step(STOP + d, STOP + d, step_s, f"sweep {d:+d}"))
    for d in (25, 50, 100):
        steps.append(Step(STOP + d, STOP - d, run, f"straight {d} out", home_after=False))
        steps.append(Step(STOP - d, STOP + d, run, f"straight {d} back"))
    for d in (100, -100, 40, -40):
        steps.append(Step(STOP + d, STOP, pivot, f"pivot left {d:+d}"))
        steps.append(Step(STOP, STOP - d, pivot, f"pivot right {d:+d}"))
    for d in (45, -45, 80, -80):
        steps.append(Step(STOP + d, STOP + d, spin, f"spin {d:+d}"))
    steps.append(Step(STOP, STOP, step_s, "rest at 750"))
    return steps


def duration(steps: list[Step]) -> float:
    """Total time the steps hold (s), without homing."""
    return sum(s.seconds for s in steps)


TRIM_LIMIT_UNITS = 15.0
"""The homing's learnt stop offsets stay within this many PULSOUT units of 750: the servo
spread (740..760) and a margin, no more, so a robot it cannot bring home ends in a clear
safety stop rather than in a runaway integral."""


class Homing:
    """Drive back to `home` (m) on the nominal servo tables, from camera poses: turn toward
    it on the spot, then go, slowing as it nears. `pulses` returns None once within
    `done_m`.

    An untrimmed servo stops up to 10 units away from 750, and the nominal tables do not
    know it: wheels whose stops are off in opposite directions creep together (the robot
    drives), off in the same direction they creep against each other (it turns). A
    proportional law stalls where its command cancels that creep, short of home. So the
    homing learns the creep with integral action, in the pulse widths themselves, where a
    stop error is a constant offset at every speed: `forward_units` is added to the left
    pulse and taken from the right (both wheels forward), `turn_units` taken from both (the
    robot turns left), integrated from the distance still to go while driving and from the
    heading error while near the bearing, each clamped at `TRIM_LIMIT_UNITS`. One `Homing`
    serves a whole calibration: what it learnt stays for the next homing."""

    TURN_GAIN = 40.0
    """Integral gain of the heading error (units per rad s): a 10-unit offset is learnt in
    about a second at 0.25 rad."""
    FORWARD_GAIN = 200.0
    """Integral gain of the distance to go (units per m s): 8 units/s at 4 cm."""
    TURN_INTEGRATE_RAD = 0.8
    """Heading errors beyond this (rad) are turned off by the proportional law alone (at up
    to 1.5 rad/s, about 20 units, more than any offset in the spread): integrating them
    would only wind the turn up."""

    def __init__(self, home: tuple[float, float], radius_m: float, wheelbase_m: float,
                 speed_m_s: float = 0.12, done_m: float = 0.04) -> None:
        self.home = home
        self.map = ServoMap(ServoMapConfig())
        self.radius_m, self.wheelbase_m = radius_m, wheelbase_m
        self.speed_m_s, self.done_m = speed_m_s, done_m
        self.forward_units = 0.0
        self.turn_units = 0.0
        self._t: float | None = None

    def distance(self, x: float, y: float) -> float:
        """How far (m) the point is from home."""
        return math.dist((x, y), self.home)

    def pulses(self, t: float, x: float, y: float, theta: float) -> tuple[int, int] | None:
        """The next (left, right) command from the pose (m, m, rad) seen at time `t` (s);
        None when home. The integrals advance by the time since the last pose, so a pose
        seen again (a frame without a position) adds nothing, and a homing that starts
        resumes from what the last one learnt without integrating the gap between them."""
        d = self.distance(x, y)
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        if d < self.done_m:
            self._t = None
            return None
        bearing = math.atan2(self.home[1] - y, self.home[0] - x)
        e = math.atan2(math.sin(bearing - theta), math.cos(bearing - theta))
        driving = abs(e) <= 0.4
        v = min(self.speed_m_s, 0.8 * d) if driving else 0.0
        omega = max(-1.5, min(1.5, 2.5 * e))
        if driving:
            self.forward_units = _clamp(self.forward_units
                                        + self.FORWARD_GAIN * d * math.cos(e) * dt)
        if abs(e) <= self.TURN_INTEGRATE_RAD:
            self.turn_units = _clamp(self.turn_units + self.TURN_GAIN * e * dt)
        half = omega * self.wheelbase_m / 2
        left, right = self.map.pulses((v - half) / self.radius_m, (v + half) / self.radius_m)
        return (_pulse(left + self.forward_units - self.turn_units),
                _pulse(right - self.forward_units - self.turn_units))


def _clamp(units: float) -> float:
    return max(-TRIM_LIMIT_UNITS, min(TRIM_LIMIT_UNITS, units))


def _pulse(units: float) -> int:
    """A whole pulse width inside the programme's range (650..850 units)."""
    return max(STOP - 100, min(STOP + 100, round(units)))
