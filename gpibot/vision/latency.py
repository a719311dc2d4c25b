"""The camera's latency, measured: the age a frame already has when the host stamps it.

A pure function of what was recorded:

- **the robot step** (`step_latency`, `robot_step_latency`): the robot at rest is given a
  short constant wheel speed. Its wheels get the command at `t_wheels` (host clock; the
  link's acknowledgement less the reply's trip back), each servo then follows through a
  first-order lag `servo_lag_s`, so the distance travelled is

      d(t) = V g(t - t0),   g(u) = u - lag (1 - exp(-u / lag)) for u > 0, else 0,

  with t0 the true start. The frames see it at their host stamps, which are later than
  their exposures by the camera's latency L, so fitted against the stamps the start is at
  t0 + L. The fit takes V by least squares for each candidate start on a 1 ms grid and
  keeps the best; L is that start less `t_wheels`. It uses every frame from rest to the
  stop command, so the frame interval does not quantise it.

The step gives a `LatencyEstimate`: the median over the steps and their spread (the
standard deviation), and how it was found (`config` or `robot step`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gpibot.errors import GpibotError

GRID_S = 0.001
SEARCH_S = (-0.05, 0.6)
"""Where the fitted start may lie, relative to `t_wheels` (s)."""
MIN_MOTION_M = 0.005
"""A step whose fitted travel at the stop is less than this was not seen (m)."""
MIN_FRAMES = 6


class LatencyError(GpibotError):
    """The latency could not be measured (the robot or the flips were not seen)."""


@dataclass(frozen=True)
class LatencyEstimate:
    """The camera's latency (s), its spread (s, standard deviation over `samples`; 0 for a
    configured value), how it was found, and the single measurements (s)."""

    latency_s: float
    spread_s: float
    source: str
    samples: tuple[float, ...] = ()

    def describe(self) -> str:
        """One line for the user: ``118 ms (robot step, 4 steps, spread 3.1 ms)``."""
        if self.source == "config":
            return f"{1e3 * self.latency_s:.0f} ms (config)"
        return (f"{1e3 * self.latency_s:.0f} ms ({self.source}, {len(self.samples)} steps, "
                f"spread {1e3 * self.spread_s:.1f} ms)")


@dataclass(frozen=True)
class StepTrace:
    """One robot step as recorded: `t_wheels` and `t_stop` (s, host clock), when the step's
    command and the stop after it reached the wheels; the frames' host stamps `t` (K,) s
    and measured positions `xy` (K, 2) m (NaN where the robot was not found)."""

    t_wheels: float
    t_stop: float
    t: np.ndarray
    xy: np.ndarray


def _travel(u: np.ndarray, lag_s: float) -> np.ndarray:
    """g(u) of the module docstring: distance per unit speed after a step at u = 0 (s)."""
    u = np.maximum(u, 0.0)
    return u - lag_s * -np.expm1(-u / lag_s)


def step_latency(trace: StepTrace, servo_lag_s: float) -> float | None:
    """The camera latency (s) one step gives, or None if the step was not seen (too few
    frames at rest or moving, or too little travel)."""
    t = np.asarray(trace.t, dtype=float)
    xy = np.asarray(trace.xy, dtype=float).reshape(-1, 2)
    ok = np.isfinite(xy).all(axis=1) & (t <= trace.t_stop)
    t, xy = t[ok], xy[ok]
    rest = t < trace.t_wheels  # exposed before the wheels moved, whatever the latency
    if rest.sum() < 2 or (~rest).sum() < MIN_FRAMES:
        return None
    p0 = np.median(xy[rest], axis=0)
    direction = xy[-1] - p0
    if float(np.hypot(*direction)) < MIN_MOTION_M:
        return None
    d = (xy - p0) @ (direction / np.hypot(*direction))
    starts = trace.t_wheels + np.arange(SEARCH_S[0], SEARCH_S[1], GRID_S)
    g = _travel(t[None, :] - starts[:, None], servo_lag_s)  # (S, K)
    gg = np.einsum("sk,sk->s", g, g)
    speed = np.divide(g @ d, gg, out=np.zeros_like(gg), where=gg > 0)
    residual = np.einsum("sk,sk->s", d[None, :] - speed[:, None] * g,
                         d[None, :] - speed[:, None] * g)
    residual[speed <= 0] = np.inf
    best = int(np.argmin(residual))
    if not math.isfinite(residual[best]):
        return None
    return float(starts[best] - trace.t_wheels)


def robot_step_latency(traces: Sequence[StepTrace], servo_lag_s: float) -> LatencyEstimate:
    """The median latency over the steps that were seen, and its spread; raises
    `LatencyError` when none was."""
    samples = [x for tr in traces if (x := step_latency(tr, servo_lag_s)) is not None]
    if not samples:
        raise LatencyError(f"the robot's {len(traces)} latency steps were not seen moving "
                           f"(fewer than {MIN_FRAMES} frames found it, or it travelled under "
                           f"{1e3 * MIN_MOTION_M:.0f} mm)")
    return _estimate(samples, "robot step")


def configured(latency_s: float) -> LatencyEstimate:
    """A latency the configuration gives (s)."""
    return LatencyEstimate(float(latency_s), 0.0, "config")


def _estimate(samples: list[float], source: str) -> LatencyEstimate:
    a = np.asarray(samples)
    spread = float(np.std(a, ddof=1)) if a.size > 1 else 0.0
    return LatencyEstimate(max(float(np.median(a)), 0.0), spread, source, tuple(samples))
