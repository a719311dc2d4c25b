"""Exact discretisation of a linear system over a step of any length.

For ``x' = F x + G w`` with the input moving linearly from ``w0`` to ``w1`` over a step of
`dt` seconds (a first-order hold; ``w1 = w0`` is the zero-order hold),

    x(t + dt) = Phi x(t) + Gamma w0 + Ramp (w1 - w0)

with ``Phi = e^(F dt)``, ``Gamma = integral_0^dt e^(F s) ds G`` and
``Ramp = (1/dt) integral_0^dt e^(F (dt - s)) s ds G``. All three come from one matrix
exponential of the augmented matrix ``[[F, G, 0], [0, 0, I], [0, 0, 0]] dt`` (Van Loan), which
stays exact when F has repeated or zero eigenvalues, as GPI observers designed with repeated
poles do.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.linalg import expm

from gpibot.errors import SignalError


def check_dt(dt: float) -> float:
    """Return `dt` as a float, or raise `SignalError` if it is not finite and positive."""
    dt = float(dt)
    if not math.isfinite(dt) or dt <= 0.0:
        raise SignalError(f"time step dt must be a finite number of seconds > 0, got {dt!r}")
    return dt


class ExactHold:
    """Exact discretisation of ``x' = F x + G w``, cached by step length.

    Camera frames arrive with jitter, so every step may differ; the cache only saves work
    when steps repeat exactly (simulations, replays of fixed-rate logs, controller times
    rounded to a quantum). Shapes: F (N, N), G (N, M); `__call__` returns Phi (N, N), Gamma
    (N, M) and Ramp (N, M), `step` applies them.
    """

    def __init__(self, F: np.ndarray, G: np.ndarray, cache_size: int = 64) -> None:
        self.F = np.array(F, dtype=float)
        self.G = np.array(G, dtype=float).reshape(len(self.F), -1)
        n, m = self.G.shape
        self._aug = np.zeros((n + 2 * m, n + 2 * m))
        self._aug[:n, :n] = self.F
        self._aug[:n, n:n + m] = self.G
        self._aug[n:n + m, n + m:] = np.eye(m)
        self._entry = functools.lru_cache(maxsize=cache_size)(self._discretise)

    def __call__(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Phi, Gamma, Ramp)`` for a step of `dt` seconds."""
        Phi, Gamma, Ramp, _, _ = self._entry(float(dt))
        return Phi, Gamma, Ramp

    def step(self, dt: float, x: np.ndarray, w0: np.ndarray,
             w1: np.ndarray | None = None) -> np.ndarray:
        """The state `dt` seconds on, from states x (..., N), with the input moving linearly
        from w0 to w1 (..., M) over the step; w1 None holds w0. Returns shape (..., N).

        One matrix product per call: ``[x, w0, w1] @ [Phi^T; (Gamma - Ramp)^T; Ramp^T]``
        (a controller step makes several of these, and each numpy call costs about a
        microsecond whatever its size).
        """
        _, _, _, foh, zoh = self._entry(float(dt))
        if w1 is None:
            return np.concatenate((x, w0), axis=-1) @ zoh
        return np.concatenate((x, w0, w1), axis=-1) @ foh

    def _discretise(self, dt: float) -> tuple[np.ndarray, ...]:
        # Only called on a cache miss, which every invalid dt is (NaN equals nothing, and a
        # step that raised was never cached). The cache holds a reference to self: a cycle
        # the garbage collector takes care of, for a handful of objects per controller.
        dt = check_dt(dt)
        n, m = self.G.shape
        e = expm(self._aug * dt)
        Phi, Gamma, Ramp = e[:n, :n], e[:n, n:n + m], e[:n, n + m:] / dt
        return (Phi, Gamma, Ramp, np.vstack((Phi.T, (Gamma - Ramp).T, Ramp.T)),
                np.vstack((Phi.T, Gamma.T)))
