"""The exact hold's cache, shared by the holds of one system (a group's alike controllers)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from gpibot.control.zoh import ExactHold

F = np.array([[0.0, 1.0], [-2.0, -3.0]])
G = np.array([[0.0], [1.0]])


def test_holds_of_one_system_share_each_step():
    a, b = ExactHold(F, G), ExactHold(F.copy(), G.copy())
    assert all(x is y for x, y in zip(a(0.0332), b(0.0332), strict=True))
    Phi, _, _ = a(0.0332)
    assert np.allclose(Phi, expm(F * 0.0332), rtol=0, atol=1e-14)
    with pytest.raises(ValueError):
        Phi[0, 0] = 1.0  # shared, so read-only


def test_other_systems_are_not_confused():
    slow = ExactHold(F / 2, G)
    Phi, _, _ = slow(0.0332)
    assert np.allclose(Phi, expm(F / 2 * 0.0332), rtol=0, atol=1e-14)
    assert not np.allclose(Phi, ExactHold(F, G)(0.0332)[0])
    wide = ExactHold(F, np.hstack([G, G]))
    assert wide.step(0.0332, np.zeros(2), np.ones(2)).shape == (2,)
