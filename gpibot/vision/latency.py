"""The camera's latency, measured: the age a frame already has when the host stamps it.

A pure function of what was recorded:

- **the robot step** (`robot_step_latency`): the robot at rest is given a few constant
  wheel speeds in turn along one line (forward, back, stop). Its wheels get command e at
  `c_e` (host clock; the link's acknowledgement less the reply's trip back), each servo
  then follows its speed through a first-order lag `servo_lag_s`, so the distance
  travelled along the line is

      d(t) = sum_j V_j (g(t - c_j) - g(t - c_{j+1})),
      g(u) = u - lag (1 - exp(-u / lag)) for u > 0, else 0,

  with V_j the speed between commands j and j + 1 (the last command stops the robot). The
  frames see it at their host stamps, later than their exposures by the camera's latency L,
  so against the stamps every edge is L late. The fit takes the speeds by least squares for
  each candidate L on a 1 ms grid and keeps the best. It uses every frame, from rest to rest,
  so the frame interval does not quantise it, and every edge (the reversal counts twice,
  its speed change being twice a start's).

The step gives a `LatencyEstimate`: the joint fit's L, and as its spread the standard
deviation of the edges' own estimates (each edge's L fitted with the others held at the
joint L), and how it was found (`SOURCES`: `config`, `robot step`, or `screen flash` for a
number measured by `gpibot camera latency` and configured with that source).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpibot.errors import GpibotError

GRID_S = 0.001
SEARCH_S = (-0.05, 0.6)
"""Where the latency may lie (s)."""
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


def _fit(t: np.ndarray, d: np.ndarray, edges: np.ndarray, lag_s: float) -> np.ndarray:
    """The residual (S,) of the least-squares speeds for each row of `edges` (S, E): the
    edges' times as the frames see them (s). Inf where the first speed is not forward."""
    g = _travel(t[None, None, :] - edges[:, :, None], lag_s)  # (S, E, K)
    basis = g[:, :-1, :] - g[:, 1:, :]  # (S, J, K), a speed between two edges each
    normal = np.einsum("sjk,sik->sji", basis, basis)
    normal += 1e-12 * np.eye(basis.shape[1])  # an edge no frame has seen yet: speed 0
    speeds = np.linalg.solve(normal, np.einsum("sjk,k->sj", basis, d)[..., None])[..., 0]
    r = d[None, :] - np.einsum("sj,sjk->sk", speeds, basis)
    residual = np.einsum("sk,sk->s", r, r)
    residual[speeds[:, 0] <= 0] = np.inf
    return residual


def step_fit(trace: StepTrace, servo_lag_s: float) -> tuple[float, tuple[float, ...]] | None:
    """The camera latency (s) the step gives, with each edge's own (s), or None if the step
    was not seen (too few frames at rest or after the first command, or too little
    travel)."""
    c = np.asarray(trace.t_wheels, dtype=float)
    t = np.asarray(trace.t, dtype=float)
    xy = np.asarray(trace.xy, dtype=float).reshape(-1, 2)
    ok = np.isfinite(xy).all(axis=1)
    t, xy = t[ok], xy[ok]
    rest = t < c[0]  # exposed before the wheels moved, whatever the latency
    if c.size < 2 or rest.sum() < 2 or (~rest).sum() < MIN_FRAMES:
        return None
    offset = xy - np.median(xy[rest], axis=0)
    reach = np.hypot(offset[:, 0], offset[:, 1])
    far = int(np.argmax(reach))
    if reach[far] < MIN_MOTION_M:
        return None
    d = offset @ (offset[far] / reach[far])
    lags = np.arange(SEARCH_S[0], SEARCH_S[1], GRID_S)
    residual = _fit(t, d, c[None, :] + lags[:, None], servo_lag_s)
    best = int(np.argmin(residual))
    if not math.isfinite(residual[best]):
        return None
    joint = float(lags[best])
    own = []
    for e in range(c.size):
        edges = np.repeat(c[None, :] + joint, lags.size, axis=0)
        edges[:, e] = c[e] + lags
        own.append(float(lags[int(np.argmin(_fit(t, d, edges, servo_lag_s)))]))
    return joint, tuple(own)


def robot_step_latency(trace: StepTrace, servo_lag_s: float) -> LatencyEstimate:
    """The latency the robot step gives, and its spread over the edges; raises
    `LatencyError` when the step was not seen."""
    fit = step_fit(trace, servo_lag_s)
    if fit is None:
        raise LatencyError(f"the robot's latency step was not seen moving (fewer than "
                           f"{MIN_FRAMES} frames found it, or it travelled under "
                           f"{1e3 * MIN_MOTION_M:.0f} mm)")
    joint, own = fit
    spread = float(np.std(own, ddof=1)) if len(own) > 1 else 0.0
    return LatencyEstimate(max(joint, 0.0), spread, ROBOT_STEP, own)


def configured(latency_s: float, source: str = CONFIGURED) -> LatencyEstimate:
    """A latency the configuration gives (s), found as `source` says
    (camera.latency_source)."""
    return LatencyEstimate(float(latency_s), 0.0, source)
