"""Pure unicycle kinematics for N robots: the lean plant of the safety layer's tests and
its side-by-side (tools/barrier_compare.py), where the point is the geometry, not the
servos."""

from __future__ import annotations

import numpy as np


def unicycle_step(poses: np.ndarray, inputs: np.ndarray, dt: float) -> np.ndarray:
    """Poses (N, 3) [x m, y m, theta rad] after dt (s) with inputs (N, 2) [u1 m/s, u2 rad/s]
    held: the exact arc ``x' = u1 cos th, y' = u1 sin th, th' = u2``."""
    x, y, th = np.asarray(poses, dtype=float).T
    u1, u2 = np.asarray(inputs, dtype=float).T
    turn = u2 * dt
    # sin(a + b) - sin(a) = 2 cos(a + b/2) sin(b/2), with sin(b/2)/(b/2) -> 1 as b -> 0.
    chord = u1 * dt * np.sinc(turn / (2 * np.pi))
    mid = th + turn / 2
    return np.column_stack((x + chord * np.cos(mid), y + chord * np.sin(mid), th + turn))
