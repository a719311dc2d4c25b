"""Fitting a unicycle's wheel pair into the wheel-speed limit, four ways.

The controller integrates the speed u1 (the dynamic extension) and asks for a turn rate u2;
the wheels are ``(u1 -+ L u2 / 2) / R`` (R wheel radius m, L wheelbase m). When one wheel
would exceed the limit, something has to give. Position noise reaches the wheels mostly
through u2 (it is divided by the speed in eq. 32), so which part gives decides whether noise
becomes a one-sided, remembered loss of speed (docs/boebot.md, "Saturation").
"""

from __future__ import annotations

import math

SATURATION_POLICIES = ("feedback", "turn_first", "clip", "curvature", "shift")
"""How `limit_wheels` fits a wheel pair into the limit (docs/boebot.md compares them)."""


def limit_wheels(policy: str, u1: float, u2: float, wheel_radius_m: float, wheelbase_m: float,
                 limit_rad_s: float, reference: tuple[float, float] = (0.0, 0.0)
                 ) -> tuple[float, float, bool]:
    """Fit the wheel pair of (u1 m/s, u2 rad/s) into +-limit_rad_s. Returns ``(u1, u2,
    saturated)``.

    The wheels are ``(u1 -+ L u2 / 2) / R``: u1 is their mean, u2 their difference.

    - ``feedback``: keep the reference's own pair `reference` = (u1*, u2*) (m/s, rad/s;
      the feasibility check leaves it room) and scale the feedback's share, the command
      minus the reference, by the largest factor in [0, 1] that fits. A cut can only pull
      the command towards the reference, never below its speed, so noise does not
      accumulate into a loss of speed. A reference pair that does not fit itself is scaled
      as ``curvature`` does.

    - ``turn_first``: keep u1 and reduce |u2| until both fit; only if u1 alone exceeds the
      limit is it cut, with u2 = 0. Noise lives in u2 (position noise / speed), so noise is
      what gets cut, and the speed, which the dynamic extension integrates, is left alone.
    - ``clip``: each wheel clipped on its own (changes both u1 and u2).
    - ``curvature``: both wheels scaled by one factor (keeps the path curvature u2 / u1).
    - ``shift``: keep u2 and reduce u1 until both fit; u2 scaled only if turning alone
      exceeds the limit (the earlier design, which older logs replay with: noise in u2
      becomes a one-sided cut of u1, which the dynamic extension remembers, the ratchet).
    """
    half = wheelbase_m * u2 / (2 * wheel_radius_m)  # wheel speed difference / 2, rad/s
    if policy == "shift":
        return _shift(u1, u2, half, wheel_radius_m, wheelbase_m, limit_rad_s)
    mean = u1 / wheel_radius_m
    if abs(mean) + abs(half) <= limit_rad_s:
        return u1, u2, False
    if policy == "feedback":
        ref_mean = reference[0] / wheel_radius_m
        ref_half = wheelbase_m * reference[1] / (2 * wheel_radius_m)
        ref_peak = abs(ref_mean) + abs(ref_half)
        if ref_peak > limit_rad_s:
            scale = limit_rad_s / ref_peak
            ref_mean, ref_half = ref_mean * scale, ref_half * scale
        share = 1.0
        for want, have in ((mean - half, ref_mean - ref_half), (mean + half, ref_mean + ref_half)):
            if abs(want) > limit_rad_s:
                share = min(share, (math.copysign(limit_rad_s, want) - have) / (want - have))
        mean = ref_mean + share * (mean - ref_mean)
        half = ref_half + share * (half - ref_half)
    elif policy == "clip":
        left = min(max(mean - half, -limit_rad_s), limit_rad_s)
        right = min(max(mean + half, -limit_rad_s), limit_rad_s)
        mean, half = (left + right) / 2, (right - left) / 2
    elif policy == "curvature":
        scale = limit_rad_s / (abs(mean) + abs(half))
        mean, half = mean * scale, half * scale
    elif policy == "turn_first":
        mean = min(max(mean, -limit_rad_s), limit_rad_s)
        half = math.copysign(limit_rad_s - abs(mean), half)
    return mean * wheel_radius_m, half * 2 * wheel_radius_m / wheelbase_m, True


def _shift(u1: float, u2: float, half: float, wheel_radius_m: float, wheelbase_m: float,
           limit_rad_s: float) -> tuple[float, float, bool]:
    # Exactly the arithmetic of the earlier design, so that logs made with it replay bit
    # for bit.
    saturated = False
    if abs(half) > limit_rad_s:
        half = math.copysign(limit_rad_s, half)
        u2 = half * 2 * wheel_radius_m / wheelbase_m
        saturated = True
    room = (limit_rad_s - abs(half)) * wheel_radius_m
    if abs(u1) > room:
        u1 = math.copysign(room, u1)
        saturated = True
    return u1, u2, saturated
