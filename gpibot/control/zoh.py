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
    """Exact discretisation of ``x' = F x + G w``, cached by system and step length.

    Camera frames arrive with jitter, so every step may differ; the cache only saves work
    when steps repeat exactly (simulations, replays of fixed-rate logs, controller times
    rounded to a quantum). It is shared by every `ExactHold` of the same F and G: a group's
    robots, whose controllers are alike, compute each step length's exponential once among
    them. Shapes: F (N, N), G (N, M); `__call__` returns Phi (N, N), Gamma (N, M) and Ramp
    (N, M), `step` applies them (read-only: they are shared).
    """

    def __init__(self, F: np.ndarray, G: np.ndarray) -> None:
        self.F = np.array(F, dtype=float)
        self.G = np.array(G, dtype=float).reshape(len(self.F), -1)
        n, m = self.G.shape
        aug = np.zeros((n + 2 * m, n + 2 * m))
        aug[:n, :n] = self.F
        aug[:n, n:n + m] = self.G
        aug[n:n + m, n + m:] = np.eye(m)
        self._system = (aug.tobytes(), n, m)

    def __call__(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Phi, Gamma, Ramp)`` for a step of `dt` seconds."""
        Phi, Gamma, Ramp, _, _ = _discretised(self._system, float(dt))
        return Phi, Gamma, Ramp

    def step(self, dt: float, x: np.ndarray, w0: np.ndarray,
             w1: np.ndarray | None = None) -> np.ndarray:
        """The state `dt` seconds on, from states x (..., N), with the input moving linearly
        from w0 to w1 (..., M) over the step; w1 None holds w0. Returns shape (..., N).

        One matrix product per call: ``[x, w0, w1] @ [Phi^T; (Gamma - Ramp)^T; Ramp^T]``
        (a controller step makes several of these, and each numpy call costs about a
        microsecond whatever its size).
        """
        _, _, _, foh, zoh = _discretised(self._system, float(dt))
        if w1 is None:
            return np.concatenate((x, w0), axis=-1) @ zoh
        return np.concatenate((x, w0, w1), axis=-1) @ foh


@functools.lru_cache(maxsize=4096)
def _discretised(system: tuple[bytes, int, int], dt: float) -> tuple[np.ndarray, ...]:
    """Phi, Gamma, Ramp and the stacked forms `ExactHold.step` multiplies by, for the
    augmented matrix `system` (its bytes, N, M) over `dt` (s). Only called on a cache miss,
    which every invalid dt is (NaN equals nothing, and a step that raised was never
    cached)."""
    dt = check_dt(dt)
    raw, n, m = system
    aug = np.frombuffer(raw).reshape(n + 2 * m, n + 2 * m)
    e = expm(aug * dt)
    Phi, Gamma, Ramp = e[:n, :n], e[:n, n:n + m], e[:n, n + m:] / dt
    out = (Phi, Gamma, Ramp, np.vstack((Phi.T, (Gamma - Ramp).T, Ramp.T)),
           np.vstack((Phi.T, Gamma.T)))
    for a in out:
        a.setflags(write=False)
    return out
