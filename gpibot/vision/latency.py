"""The camera's latency, measured: the age a frame already has when the host stamps it.

A pure function of what was recorded:

- **the robot step** (`robot_step_latency`): the robot at rest is given a few constant
  wheel speeds in turn along one line (forward, back, stop). Its wheels get command e at
  `c_e` (host clock; the link's acknowledgement less the reply's trip back), each servo
  then follows its speed through a first-order lag `servo_lag_s`, so the distance
  position seen (x and y alike) is

      p(t) = p0 + W (t - t_mean) + sum_j V_j (g(t - c_j) - g(t - c_{j+1})),
      g(u) = u - lag (1 - exp(-u / lag)) for u > 0, else 0,

  with V_j the velocity over W between commands j and j + 1 (m/s; the last command is the
  stop). W is the creep: an untrimmed servo turns at the stop pulse, so the robot drifts
  before the step and after it alike (a few mm/s, and at the spread's edges 15 mm/s and
  more, as fast as the step itself drives it against the creep). The frames see it at
  their host stamps, later than their exposures by the camera's latency L, so against the
  stamps every edge is L late. The fit takes p0, W and the V_j by least squares for each
  candidate L on a 1 ms grid and keeps the best, of those whose back segment goes against
  the forward one. It uses every frame, from rest to rest, so the frame interval does not
  quantise it, and every edge (the reversal counts twice, its speed change being twice a
  start's).

The step gives a `LatencyEstimate`: the joint fit's L, and as its spread the standard
deviation of the edges' own estimates (each edge's L fitted with the others held at the
joint L), and how it was found (`SOURCES`: `config`, `robot step`, or `screen flash` for a
number measured by `gpibot camera latency` and configured with that source). A step the
model does not explain is refused (`LatencyError`) rather than used: a fit that leaves
more than `MAX_RESIDUAL` of the travel unexplained, edges that disagree by more than
`MAX_SPREAD_FRAMES` frame intervals, or a latency outside `PLAUSIBLE_S`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpibot.errors import GpibotError

GRID_S = 0.001
SEARCH_S = (-0.05, 0.6)
"""Where the fit looks for the latency (s): wider than `PLAUSIBLE_S`, so that a best fit
outside it is found there and refused, not clipped to a plausible figure."""
PLAUSIBLE_S = (-0.04, 0.5)
"""A webcam's latency lies here (s; a little under 0 is the noise of a fast camera's fit)."""
MAX_RESIDUAL = 0.1
"""The fit's RMS residual may be up to this fraction of the farthest travel."""
MAX_SPREAD_FRAMES = 1.5
"""The edges' own estimates may spread (standard deviation) up to this many frame
intervals."""
MIN_MOTION_M = 0.005
"""A step whose farthest measured position is less than this from rest was not seen (m)."""
MIN_FRAMES = 6
"""Frames needed after the first command (and 2 before it, at rest)."""


CONFIGURED = "config"
"""`LatencyEstimate.source`: a number typed into camera.latency_s."""
ROBOT_STEP = "robot step"
"""`LatencyEstimate.source`: measured by the start sequence's robot step."""
SCREEN_FLASH = "screen flash"
"""`LatencyEstimate.source`: measured by `gpibot camera latency` (a square flashing on a
screen)."""
SOURCES = (CONFIGURED, ROBOT_STEP, SCREEN_FLASH)
"""Every way a latency is found: the values of camera.latency_source."""


class LatencyError(GpibotError):
    """The latency could not be measured (the robot or the flips were not seen)."""


@dataclass(frozen=True)
class LatencyEstimate:
    """The camera's latency (s), its spread (s, standard deviation over `samples`; 0 for a
    configured value), how it was found, and the single measurements (s: one per edge of
    the robot step)."""

    latency_s: float
    spread_s: float
    source: str
    samples: tuple[float, ...] = ()

    def describe(self) -> str:
        """One line for the user: ``118 ms (robot step, 3 edges, spread 3.1 ms)``, or for a
        configured number ``56 ms (screen flash)``."""
        if not self.samples:
            return f"{1e3 * self.latency_s:.0f} ms ({self.source})"
        return (f"{1e3 * self.latency_s:.0f} ms ({self.source}, {len(self.samples)} edges, "
                f"spread {1e3 * self.spread_s:.1f} ms)")


@dataclass(frozen=True)
class StepTrace:
    """The robot step as recorded: `t_wheels` (E,) s (host clock, increasing), when each of
    its commands reached the wheels, the last one a stop; the frames' host stamps `t` (K,) s
    and measured positions `xy` (K, 2) m (NaN where the robot was not found)."""

    t_wheels: tuple[float, ...]
    t: np.ndarray
    xy: np.ndarray


def _travel(u: np.ndarray, lag_s: float) -> np.ndarray:
    """g(u) of the module docstring: distance per unit speed after a step at u = 0 (s)."""
    u = np.maximum(u, 0.0)
    return u - lag_s * -np.expm1(-u / lag_s)


def _fit(t: np.ndarray, xy: np.ndarray, edges: np.ndarray,
         lag_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The residual (S,) of the least-squares fit for each row of `edges` (S, E), the edges'
    times as the frames see them (s), to the positions `xy` (K, 2) m at the stamps `t` (K,)
    s: a start position, the creep velocity and each segment's velocity over it (m/s, x and
    y). Inf where the back segment does not go against the forward one. Also the residuals
    themselves (S, K, 2) m."""
    g = _travel(t[None, None, :] - edges[:, :, None], lag_s)  # (S, E, K)
    steady = np.broadcast_to(np.stack([np.ones_like(t), t - t.mean()]),
                             (edges.shape[0], 2, t.size))
    basis = np.concatenate([g[:, :-1, :] - g[:, 1:, :], steady], axis=1)  # (S, J + 2, K)
    normal = np.einsum("sjk,sik->sji", basis, basis)
    normal += 1e-12 * np.eye(basis.shape[1])  # an edge no frame has seen yet: speed 0
    speeds = np.linalg.solve(normal, np.einsum("sjk,kc->sjc", basis, xy))  # (S, J + 2, 2)
    r = xy[None] - np.einsum("sjc,sjk->skc", speeds, basis)
    residual = np.einsum("skc,skc->s", r, r)
    if edges.shape[1] > 2:
        residual[np.einsum("sc,sc->s", speeds[:, 0], speeds[:, 1]) >= 0] = np.inf
    return residual, r


@dataclass(frozen=True)
class StepFit:
    """The robot step's fit: the joint latency (s), each edge's own (s), the RMS residual
    (m), the farthest travel from rest (m) and the frames' median interval (s)."""

    latency_s: float
    samples: tuple[float, ...]
    residual_m: float
    travel_m: float
    frame_s: float

    @property
    def spread_s(self) -> float:
        """The standard deviation of the edges' own estimates (s)."""
        return float(np.std(self.samples, ddof=1)) if len(self.samples) > 1 else 0.0

    def doubt(self) -> str | None:
        """Why the fit cannot be trusted, in a few words, or None."""
        if self.residual_m > MAX_RESIDUAL * self.travel_m:
            return (f"it explains the track badly, {1e3 * self.residual_m:.1f} mm RMS off "
                    f"over {1e3 * self.travel_m:.0f} mm of travel")
        if self.spread_s > MAX_SPREAD_FRAMES * self.frame_s:
            return ("its edges disagree: " + ", ".join(f"{1e3 * x:.0f}" for x in self.samples)
                    + " ms")
        if not PLAUSIBLE_S[0] <= self.latency_s <= PLAUSIBLE_S[1]:
            return (f"{1e3 * self.latency_s:.0f} ms is outside what a webcam gives "
                    f"({1e3 * PLAUSIBLE_S[0]:.0f} to {1e3 * PLAUSIBLE_S[1]:.0f} ms)")
        return None


def step_fit(trace: StepTrace, servo_lag_s: float) -> StepFit | None:
    """The robot step's fit, or None if the step was not seen (too few frames at rest or
    after the first command, or too little travel)."""
    c = np.asarray(trace.t_wheels, dtype=float)
    t = np.asarray(trace.t, dtype=float)
    xy = np.asarray(trace.xy, dtype=float).reshape(-1, 2)
    ok = np.isfinite(xy).all(axis=1)
    t, xy = t[ok], xy[ok]
    rest = t < c[0]  # exposed before the wheels moved, whatever the latency
    if c.size < 2 or rest.sum() < 2 or (~rest).sum() < MIN_FRAMES:
        return None
    offset = xy - np.median(xy[rest], axis=0)
    travel = float(np.max(np.hypot(offset[:, 0], offset[:, 1])))
    if travel < MIN_MOTION_M:
        return None
    lags = np.arange(SEARCH_S[0], SEARCH_S[1], GRID_S)
    residual, r = _fit(t, offset, c[None, :] + lags[:, None], servo_lag_s)
    best = int(np.argmin(residual))
    if not math.isfinite(residual[best]):
        return None
    joint = float(lags[best])
    own = []
    for e in range(c.size):
        edges = np.repeat(c[None, :] + joint, lags.size, axis=0)
        edges[:, e] = c[e] + lags
        own.append(float(lags[int(np.argmin(_fit(t, offset, edges, servo_lag_s)[0]))]))
    return StepFit(joint, tuple(own), float(np.sqrt(np.mean(np.sum(r[best] ** 2, axis=1)))),
                   travel, float(np.median(np.diff(t))))


def robot_step_latency(trace: StepTrace, servo_lag_s: float) -> LatencyEstimate:
    """The latency the robot step gives, and its spread over the edges; raises
    `LatencyError` when the step was not seen, or its fit cannot be trusted
    (`StepFit.doubt`)."""
    fit = step_fit(trace, servo_lag_s)
    if fit is None:
        raise LatencyError(f"the robot's latency step was not seen moving (fewer than "
                           f"{MIN_FRAMES} frames found it, or it travelled under "
                           f"{1e3 * MIN_MOTION_M:.0f} mm)")
    doubt = fit.doubt()
    if doubt is not None:
        raise LatencyError(f"the robot's latency step cannot be trusted ({doubt}): trim the "
                           f"servos with gpibot calibrate servos, or set camera.latency_s "
                           f"(measure it with gpibot camera latency)")
    return LatencyEstimate(max(fit.latency_s, 0.0), fit.spread_s, ROBOT_STEP, fit.samples)


def configured(latency_s: float, source: str = CONFIGURED) -> LatencyEstimate:
    """A latency the configuration gives (s), found as `source` says
    (camera.latency_source)."""
    return LatencyEstimate(float(latency_s), 0.0, source)
