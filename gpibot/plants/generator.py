"""The single synchronous generator on an infinite bus, eq. 18 of the paper.

    x1' = x2
    x2' = Pm - b1 x2 - b2 x3 sin x1
    x3' = b3 (-x3 + x3* + u + zeta(t))

x1 is the load angle (rad, the measured flat output), x2 the shaft speed deviation (rad/s),
x3 the line admittance (p.u.), u the thyristor-controlled input. A three-phase short circuit
sets the mechanical power Pm to zero for a while. States may carry any leading batch shape,
shape (..., 3), so that many parameter variations run at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gpibot.config import bounds


@dataclass(frozen=True)
class GeneratorParams:
    """Physical parameters (section 3.4.1). Pm follows from the equilibrium (eq. 19)."""

    b1: float = field(default=1.0, metadata=bounds(ge=0, doc="damping (1/s)"))
    b2: float = field(default=21.3360, metadata=bounds(gt=0, doc="coupling gain"))
    b3: float = field(default=20.0, metadata=bounds(gt=0, doc="admittance time constant (1/s)"))
    x1_eq: float = field(default=1.0, metadata=bounds(gt=0, lt=np.pi,
                                                       doc="initial equilibrium load angle (rad)"))
    x3_eq: float = field(default=0.8912, metadata=bounds(gt=0, doc="equilibrium admittance"))
    zeta_amplitude: float = field(default=0.005, metadata=bounds(
        ge=0, doc="amplitude of the external perturbation zeta(t)"))
    fault_start_s: float = field(default=2.0, metadata=bounds(ge=0, doc="short circuit start (s)"))
    fault_duration_s: float = field(default=0.2, metadata=bounds(
        ge=0, doc="short circuit length (s); 0 for none"))

    @property
    def pm(self) -> float:
        """Mechanical power at the initial equilibrium: ``b2 sin(x1_eq) x3_eq`` (eq. 19)."""
        return self.b2 * np.sin(self.x1_eq) * self.x3_eq


class SynchronousGenerator:
    """Right-hand side of eq. 18, its input gain, and the true lumped disturbance (eq. 22)."""

    def __init__(self, params: GeneratorParams, fault: bool = False) -> None:
        self.params = params
        self.fault = fault and params.fault_duration_s > 0
        self._pm = params.pm

    def initial_state(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """The equilibrium ``(x1_eq, 0, x3_eq)``, shape (*batch, 3)."""
        x = np.empty((*batch, 3))
        x[...] = (self.params.x1_eq, 0.0, self.params.x3_eq)
        return x

    def mechanical_power(self, t: float) -> float:
        """Pm at time t (s): zero during the short circuit when the fault is enabled."""
        p = self.params
        if self.fault and p.fault_start_s <= t < p.fault_start_s + p.fault_duration_s:
            return 0.0
        return self._pm

    def zeta(self, t: float | np.ndarray) -> float | np.ndarray:
        """External perturbation ``0.005 exp(sin^2(3t) cos(3t)) cos(0.3t)``."""
        if isinstance(t, float):
            # The simulation calls this with scalar times many times per sample.
            return self.params.zeta_amplitude * math.exp(math.sin(3 * t) ** 2
                                                         * math.cos(3 * t)) * math.cos(0.3 * t)
        t = np.asarray(t, dtype=float)
        return self.params.zeta_amplitude * np.exp(np.sin(3 * t) ** 2 * np.cos(3 * t)) \
            * np.cos(0.3 * t)

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``x'`` for state x (..., 3) and input u (...) at time t (s)."""
        p = self.params
        x1, x2, x3 = x[..., 0], x[..., 1], x[..., 2]
        dx = np.empty_like(x)
        dx[..., 0] = x2
        dx[..., 1] = self.mechanical_power(t) - p.b1 * x2 - p.b2 * x3 * np.sin(x1)
        dx[..., 2] = p.b3 * (-x3 + p.x3_eq + u + self.zeta(t))
        return dx

    def input_gain(self, x1: np.ndarray) -> np.ndarray:
        """phi in ``y''' = phi u + xi``: ``-b3 b2 sin(y)`` (eq. 21)."""
        return -self.params.b3 * self.params.b2 * np.sin(x1)

    def lumped_disturbance(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The true ``xi = y''' - phi u`` (eq. 22) from the state: what z1 should track."""
        p = self.params
        dx = self.derivative(t, x, u)
        x1, x2, x3 = x[..., 0], x[..., 1], x[..., 2]
        y3 = -p.b1 * dx[..., 1] - p.b2 * np.sin(x1) * dx[..., 2] - p.b2 * x3 * np.cos(x1) * x2
        return y3 - self.input_gain(x1) * u

