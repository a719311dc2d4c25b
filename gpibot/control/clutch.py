"""The clutch of eq. 12, which hides the high-gain observer's initial peaking.

``s_f(t) = sin^q(pi t / (2 eps))`` for ``0 <= t <= eps`` and 1 after, with q even. It rises
smoothly from 0 to 1 with its first q-1 derivatives zero at t = 0 and its first derivative
zero at t = eps.
"""

from __future__ import annotations

import numpy as np

from gpibot.errors import DesignError


class Clutch:
    """`s_f(t)` for a closing time `eps` (s) and an even exponent `q` >= 2."""

    def __init__(self, eps: float, q: int = 8) -> None:
        if not np.isfinite(eps) or eps <= 0:
            raise DesignError(f"clutch: closing time eps must be > 0 s, got {eps}")
        if int(q) != q or q < 2 or q % 2:
            raise DesignError(f"clutch: exponent q must be an even integer >= 2, got {q}")
        self.eps, self.q = float(eps), int(q)

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        """The clutch factor in [0, 1] at time(s) `t` (s since the loop started)."""
        t = np.asarray(t, dtype=float)
        rising = np.sin(np.pi * np.clip(t, 0.0, self.eps) / (2.0 * self.eps)) ** self.q
        return np.where(t >= self.eps, 1.0, rising)
