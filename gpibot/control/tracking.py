"""The observer-based linear tracking law of eq. 6 (and eq. 24 for the generator).

``v = y*^(n) - sum_j kappa_j (y_{j+1} - y*^(j)) - xi_hat``, which, with ``v = phi(t, y) u``,
gives the tracking-error dynamics ``e^(n) + kappa_{n-1} e^(n-1) + ... + kappa_0 e = xi - xi_hat``
(eq. 10) with characteristic polynomial eq. 11. Dividing by the known input gain `phi` is the
plant's business, not this law's.
"""

from __future__ import annotations

import numpy as np

from gpibot.control.polynomials import hurwitz_gains


class TrackingLaw:
    """``v`` from phase variables, reference derivatives and a disturbance estimate.

    `poly` is the monic tracking-error polynomial of degree n, highest power first.
    """

    def __init__(self, poly: np.ndarray, name: str = "tracking law") -> None:
        self.poly = np.asarray(poly, dtype=float)
        self.n = len(self.poly) - 1
        self.kappa = hurwitz_gains(self.poly, self.n, name)

    def __call__(self, phase: np.ndarray, ref: np.ndarray,
                 xi_hat: float | np.ndarray = 0.0) -> np.ndarray:
        """The auxiliary input v.

        phase: ``[y, y', ..., y^(n-1)]`` (measured or estimated), shape (..., n).
        ref: ``[y*, y*', ..., y*^(n)]``, shape (..., n + 1).
        xi_hat: the disturbance estimate, shape (...).
        """
        phase = np.asarray(phase, dtype=float)
        ref = np.asarray(ref, dtype=float)
        error = phase - ref[..., :self.n]
        return ref[..., self.n] - error @ self.kappa - xi_hat
