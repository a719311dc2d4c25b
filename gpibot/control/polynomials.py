"""Characteristic polynomials from their factors, and the gains that match them.

Polynomials are numpy coefficient arrays, highest power first (numpy's ``polyval`` order),
always monic. Gains are returned lowest power first, because that is how the paper indexes
them: ``s^N + l[N-1] s^(N-1) + ... + l[1] s + l[0]`` gives ``l = [l0, l1, ..., l(N-1)]``
(eq. 9, 11, 16, 27 and 29 all have this form).
"""

from __future__ import annotations

from functools import reduce

import numpy as np

from gpibot.errors import DesignError


def second_order(zeta: float, wn: float) -> np.ndarray:
    """The factor ``s^2 + 2 zeta wn s + wn^2`` (wn in rad/s). Shape (3,)."""
    if not (np.isfinite(zeta) and np.isfinite(wn)) or zeta <= 0 or wn <= 0:
        raise DesignError(f"second-order factor needs zeta > 0 and wn > 0, got zeta={zeta}, "
                          f"wn={wn}")
    return np.array([1.0, 2.0 * zeta * wn, wn * wn])


def first_order(pole: float) -> np.ndarray:
    """The factor ``s + pole`` (pole in rad/s, its root is at -pole). Shape (2,)."""
    if not np.isfinite(pole) or pole <= 0:
        raise DesignError(f"first-order factor s + p needs p > 0, got p={pole}")
    return np.array([1.0, float(pole)])


def product(*factors: np.ndarray) -> np.ndarray:
    """The product of monic factors, highest power first."""
    if not factors:
        raise DesignError("a characteristic polynomial needs at least one factor")
    return reduce(np.polymul, (np.asarray(f, dtype=float) for f in factors))


def hurwitz_gains(poly: np.ndarray, degree: int, what: str) -> np.ndarray:
    """Gains ``[c0, ..., c(N-1)]`` of the monic polynomial `poly` of the given degree.

    Raises `DesignError`, naming `what` (for instance "observer of x1"), if the polynomial
    has the wrong degree, is not monic, or has a root with a non-negative real part.
    """
    poly = np.atleast_1d(np.asarray(poly, dtype=float))
    if poly.ndim != 1 or len(poly) != degree + 1:
        raise DesignError(f"{what}: needs a polynomial of degree {degree}, got degree "
                          f"{len(poly) - 1}")
    if not np.all(np.isfinite(poly)):
        raise DesignError(f"{what}: polynomial coefficients must be finite, got {poly.tolist()}")
    if poly[0] != 1.0:
        raise DesignError(f"{what}: polynomial must be monic (leading coefficient 1), "
                          f"got {poly[0]}")
    roots = np.roots(poly)
    # Positive coefficients are necessary; they also catch a root exactly at 0, where
    # np.roots may return a tiny number of either sign.
    if np.any(poly[1:] <= 0) or np.any(roots.real >= 0):
        worst = roots[np.argmax(roots.real)]
        raise DesignError(f"{what}: polynomial {format_poly(poly)} is not Hurwitz "
                          f"(root {worst:.4g} is not in the open left half-plane)")
    return poly[1:][::-1].copy()


def format_poly(poly: np.ndarray) -> str:
    """Human-readable ``s^3 + 6 s^2 + ...`` for error messages and docs."""
    n = len(poly) - 1
    terms = []
    for k, c in enumerate(poly):
        power = n - k
        s = "" if power == 0 else ("s" if power == 1 else f"s^{power}")
        coeff = f"{c:.6g}"
        terms.append(s if (c == 1.0 and s) else (f"{coeff} {s}".strip()))
    return " + ".join(terms)
