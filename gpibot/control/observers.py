"""GPI observers: Theorem 3 (eq. 7) and its integral-injection form (Proposition 6, eq. 14).

One class covers both. The plant seen by the observer is ``y^(n) = v + xi(t)``, with `v` known
and `xi` modelled as a self-updating polynomial of degree p-1 (states z1..zp). With ``m = 0``
the observer is driven by the output error ``y - y1`` (eq. 7). With ``m >= 1`` it is driven by
the error between the m-fold iterated integral of the measurement and its estimate (eq. 14,
34, 35), which low-passes measurement noise.

State layout, shape (..., N) with ``N = m + n + p``::

    [ d_1 .. d_m | y_1 .. y_n | z_1 .. z_p ]

``y_{j+1}`` estimates ``y^(j)`` and ``z_k`` estimates ``xi^(k-1)``. For ``m >= 1`` the
iterated integrals are not kept as states: they grow without bound (the integral of a
position over an hour), so the observer keeps only their estimation errors
``d_j = Y_{m-j+1} - Yhat_{m-j+1}`` (Y_k is the k-fold integral of y), whose dynamics follow
from eq. 14 by subtracting the integrator chain. They are bounded, exactly equivalent, and the
injection error is ``d_1``.

The error dynamics have characteristic polynomial ``s^N + l_{N-1} s^(N-1) + ... + l_0``
(eq. 9, 16), the polynomial passed in, and the discrete transition matrix has eigenvalues
``exp(root dt)`` exactly, for any `dt`.

Sampling. `step(dt, v, y)` advances from t to t + dt with the known input `v` held over the
step (the actuator really holds it) and `y` the sample taken at t + dt. Between samples the
measurement must be assumed to do something:

- ``hold="foh"`` (default): it moves linearly from the previous sample to `y`. Exact for a
  signal linear between samples, with an O(dt^2) error otherwise, and it uses each sample the
  moment it arrives.
- ``hold="zoh"``: the previous sample is held over the step, `y` is used from the next step
  on. This is the classical zero-order hold; it delays the measurement by dt/2 on average,
  which the high-gain observer turns into a large loss of margin at camera rates
  (docs/math/discretisation.md measures it: at 30 fps a loop that is stable with "foh" is
  unstable with "zoh").

A missing measurement (``y=None``) predicts without correcting: the chain runs open-loop on
`v` and the injection errors are frozen, which is the same as assuming the unseen
measurement equalled its prediction. The next sample is then interpolated from the
prediction.

Any leading batch shape is allowed, so many scenarios can run at once.
"""

from __future__ import annotations

import numpy as np

from gpibot.control.polynomials import hurwitz_gains
from gpibot.control.zoh import ExactHold
from gpibot.errors import DesignError, SignalError


class GPIObserver:
    """A GPI observer for ``y^(n) = v + xi`` with a degree p-1 model of xi and m injections.

    Parameters
    ----------
    n: plant order (number of integrators from `v` to `y`), >= 1.
    p: number of disturbance states z1..zp, >= 0.
    poly: the desired monic error polynomial of degree ``m + n + p``, highest power first.
    m: number of iterated integrations of the measurement, >= 0 (0 is eq. 7).
    batch: leading batch shape of the state; ``()`` for a single observer.
    hold: how the measurement is assumed to move between samples, "foh" or "zoh".
    name: used in error messages ("observer of x1").
    """

    def __init__(self, n: int, p: int, poly: np.ndarray, m: int = 0,
                 batch: tuple[int, ...] = (), hold: str = "foh",
                 name: str = "GPI observer") -> None:
        if n < 1 or p < 0 or m < 0:
            raise DesignError(f"{name}: needs n >= 1, p >= 0 and m >= 0, got n={n}, p={p}, m={m}")
        if hold not in ("foh", "zoh"):
            raise DesignError(f"{name}: hold must be 'foh' or 'zoh', got {hold!r}")
        self.n, self.p, self.m, self.hold, self.name = n, p, m, hold, name
        self.order = m + n + p
        self.poly = np.asarray(poly, dtype=float)
        self.gains = hurwitz_gains(self.poly, self.order, name)
        self.F, self.G = self._closed_loop()
        self.F_open, self.G_open = self._open_loop()
        self._exact = ExactHold(self.F, self.G)
        self._exact_open = ExactHold(self.F_open, self.G_open)
        self.state = np.zeros((*batch, self.order))
        # The sample at the start of the next step, unless the observer's own prediction
        # stands in for it (before the first sample, and after a missing measurement).
        self._last = np.zeros(batch)
        self._predicted = True

    def _closed_loop(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``x' = F x + G [v, y]`` of the observer with its injection."""
        N, m, n = self.order, self.m, self.n
        L = self.gains[::-1]  # row i of the chain is injected with l_{N-1-i}
        F = np.eye(N, k=1)
        G = np.zeros((N, 2))
        G[m + n - 1, 0] = 1.0
        if m == 0:
            F[:, 0] -= L
            G[:, 1] = L
        else:
            # d_m' = y - y_1 - l d_1: the last integral error sees the raw measurement.
            F[m - 1, m] = -1.0
            G[m - 1, 1] = 1.0
            F[:m, 0] -= L[:m]
            F[m:, 0] += L[m:]
        return F, G

    def _open_loop(self) -> tuple[np.ndarray, np.ndarray]:
        """The chain alone, for prediction: integral errors frozen, no injection."""
        N, m, n = self.order, self.m, self.n
        F = np.eye(N, k=1)
        F[:m, :] = 0.0
        G = np.zeros((N, 2))
        G[m + n - 1, 0] = 1.0
        return F, G

    def reset(self, y0: float | np.ndarray = 0.0) -> None:
        """Start from ``y_1 = y0``, every other state zero, `y0` taken as the last sample."""
        self.state[...] = 0.0
        self.state[..., self.m] = y0
        self._last[...] = y0
        self._predicted = False

    def transition(self, dt: float) -> np.ndarray:
        """The closed-loop transition matrix ``Phi = e^(F dt)`` for a step of `dt` s, (N, N)."""
        return self._exact(dt)[0]

    @property
    def outputs(self) -> np.ndarray:
        """Estimates of ``y, y', ..., y^(n-1)``: a view of shape (..., n)."""
        return self.state[..., self.m:self.m + self.n]

    @property
    def disturbance(self) -> np.ndarray:
        """Estimates of ``xi, xi', ..., xi^(p-1)``: a view of shape (..., p)."""
        return self.state[..., self.m + self.n:]

    def derivative(self, state: np.ndarray, v: float | np.ndarray,
                   y: float | np.ndarray) -> np.ndarray:
        """Continuous-time right-hand side ``x' = F x + G [v, y]``, for ODE solvers."""
        w = np.stack(np.broadcast_arrays(np.asarray(v, float), np.asarray(y, float)), axis=-1)
        return state @ self.F.T + w @ self.G.T

    def step(self, dt: float, v: float | np.ndarray = 0.0,
             y: float | np.ndarray | None = None) -> np.ndarray:
        """Advance the state by `dt` seconds: `v` held over the step, `y` sampled at its end.

        `y` None means the measurement is missing (a dropped frame): predict only. A NaN or
        infinite `y` is an error, so a bad pixel never becomes a wrong estimate silently.
        Returns the new state, shape (..., N).
        """
        # [v, y] at the start of the step, then at its end: one buffer, one finiteness check
        # of the caller's inputs (columns 1 and 2 are filled after it, where needed).
        w = np.empty((*self._last.shape, 4))
        w[..., 0] = v
        w[..., 3] = 0.0 if y is None else y
        if not np.isfinite(w[..., ::3]).all():
            if not np.isfinite(w[..., 0]).all():
                raise SignalError(f"{self.name}: known input v must be finite, got {v}")
            raise SignalError(f"{self.name}: measurement must be finite, got {y}; "
                              "pass None for a missing measurement")
        if y is None:
            w[..., 1] = 0.0  # the open chain has no measurement input
            self.state = self._exact_open.step(dt, self.state, w[..., :2])
            self._predicted = True
            return self.state
        w[..., 1] = self.state[..., self.m] if self._predicted else self._last
        if self.hold == "foh":
            w[..., 2] = w[..., 0]  # v is held over the step
            self.state = self._exact.step(dt, self.state, w[..., :2], w[..., 2:])
        else:
            self.state = self._exact.step(dt, self.state, w[..., :2])
        self._last[...] = y
        self._predicted = False
        return self.state

    def predict(self, dt: float, v: float | np.ndarray = 0.0) -> np.ndarray:
        """Advance `dt` seconds without a measurement. Same as ``step(dt, v, None)``."""
        return self.step(dt, v, None)
