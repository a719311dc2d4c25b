"""Exact zero-order-hold discretisation of a linear system, for any step.

For ``x' = F x + G w`` with `w` held constant over a step of `dt` seconds,
``x(t + dt) = Phi x(t) + Gamma w`` with ``Phi = e^(F dt)`` and
``Gamma = integral_0^dt e^(F s) ds G``. Both come from one matrix exponential of the
augmented matrix ``[[F, G], [0, 0]] dt`` (Van Loan), which stays exact when F has repeated
or zero eigenvalues, as GPI observers designed with repeated poles do.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
from scipy.linalg import expm

from gpibot.errors import SignalError


def check_dt(dt: float) -> float:
    """Return `dt` as a float, or raise `SignalError` if it is not finite and positive."""
    dt = float(dt)
    if not math.isfinite(dt) or dt <= 0.0:
        raise SignalError(f"time step dt must be a finite number of seconds > 0, got {dt!r}")
    return dt


class ZeroOrderHold:
    """ZOH discretisation of ``x' = F x + G w``, cached by step length.

    Camera frames arrive with jitter, so every step may differ; the cache only saves work
    when steps repeat exactly (simulations, replays of fixed-rate logs). Shapes: F (N, N),
    G (N, M).
    """

    def __init__(self, F: np.ndarray, G: np.ndarray, cache_size: int = 64) -> None:
        self.F = np.array(F, dtype=float)
        self.G = np.array(G, dtype=float).reshape(len(self.F), -1)
        n, m = self.G.shape
        self._aug = np.zeros((n + m, n + m))
        self._aug[:n, :n] = self.F
        self._aug[:n, n:] = self.G
        self._cache: OrderedDict[float, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._cache_size = cache_size

    def __call__(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi, Gamma)`` for a step of `dt` seconds: shapes (N, N) and (N, M)."""
        dt = check_dt(dt)
        hit = self._cache.get(dt)
        if hit is not None:
            self._cache.move_to_end(dt)
            return hit
        n = len(self.F)
        e = expm(self._aug * dt)
        pair = (e[:n, :n], e[:n, n:])
        self._cache[dt] = pair
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return pair
