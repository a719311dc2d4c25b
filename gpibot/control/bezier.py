"""The rest-to-rest Bezier interpolation of section 3.4.1, with exact derivatives.

``rho(tau) = tau^8 (r1 - r2 tau + r3 tau^2 - ... + r9 tau^8)``, ``tau = (t - t1)/(t2 - t1)``,
with the paper's r = 12870, 91520, ..., 6435. rho rises from 0 at tau = 0 to 1 at tau = 1,
its derivatives 1 to 7 vanish at tau = 0 and 1 to 8 at tau = 1, so any controller of order
up to 7 sees a smooth start and stop. Derivatives are polynomial derivatives, exact to
rounding: no finite differences.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import Polynomial

from gpibot.errors import DesignError

PAPER_R = (12870, 91520, 288288, 524160, 600600, 443520, 205920, 54912, 6435)
SMOOTH_ORDER = 7
"""Derivatives 1..SMOOTH_ORDER of rho vanish at both ends (checked by the tests)."""


def _rho() -> Polynomial:
    coeffs = np.zeros(8 + len(PAPER_R))
    for i, r in enumerate(PAPER_R):
        coeffs[8 + i] = r * (-1) ** i
    return Polynomial(coeffs)


class RestToRest:
    """``y*(t) = start + rho((t - t1)/(t2 - t1)) (end - start)``, constant outside [t1, t2].

    t1, t2 in s; start and end in the output's unit (rad for the generator, m for a robot).
    """

    def __init__(self, t1: float, t2: float, start: float, end: float) -> None:
        if not (np.isfinite(t1) and np.isfinite(t2)) or t2 <= t1:
            raise DesignError(f"rest-to-rest move needs t2 > t1, got t1={t1}, t2={t2}")
        self.t1, self.t2, self.start, self.end = float(t1), float(t2), float(start), float(end)
        rho = _rho()
        self._derivs = [rho] + [rho.deriv(k) for k in range(1, len(rho.coef))]
        self._integral = rho.integ()

    def derivatives(self, t: float | np.ndarray, order: int) -> np.ndarray:
        """``[y*, y*', ..., y*^(order)]`` at time(s) t: shape (*t.shape, order + 1)."""
        t = np.asarray(t, dtype=float)
        T = self.t2 - self.t1
        tau = np.clip((t - self.t1) / T, 0.0, 1.0)
        inside = (t > self.t1) & (t < self.t2)
        out = np.empty((*t.shape, order + 1))
        span = self.end - self.start
        out[..., 0] = self.start + span * self._derivs[0](tau)
        for k in range(1, order + 1):
            dk = self._derivs[k](tau) if k < len(self._derivs) else np.zeros_like(tau)
            out[..., k] = np.where(inside, span * dk / T**k, 0.0)
        return out

    def integral(self, t: float | np.ndarray) -> np.ndarray:
        """``integral_{t1}^{t} (y*(s) - start) ds`` at time(s) t, exact: shape t.shape.

        Zero before t1; grows by ``(end - start)`` per second after t2. A speed profile built
        as a rest-to-rest move from 0 to 1 integrates to the distance (or phase) travelled.
        """
        t = np.asarray(t, dtype=float)
        T = self.t2 - self.t1
        tau = np.clip((t - self.t1) / T, 0.0, 1.0)
        span = self.end - self.start
        return span * (T * self._integral(tau) + np.maximum(t - self.t2, 0.0))
