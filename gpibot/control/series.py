"""Evaluating derivative series on one time or on many.

The controller asks for a reference at one time per frame; plots, feasibility checks and
replays ask for it at thousands of times at once. numpy is the right tool for the second and
costs microseconds per call for the first, which at one call per arithmetic operation is most
of a controller step. The trajectories therefore compute with Python operators, which work
on floats and arrays alike, and `to_array` packs the result once at the end.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Value = float | np.ndarray
"""One time (a float) or many (an array); every operation here works on both."""


def horner(coeffs: Sequence[float], x: Value) -> Value:
    """``sum_i coeffs[i] x^i`` (lowest power first) by Horner's rule, the same arithmetic as
    ``numpy.polynomial.polynomial.polyval``."""
    acc: Value = 0.0
    for c in reversed(coeffs):
        acc = acc * x + c
    return acc


def to_array(values: Sequence[Value] | Sequence[Sequence[Value]]) -> np.ndarray:
    """Pack a list (or a list of lists) of floats or same-shape arrays so that the list axes
    come last: floats give shape (len,) or (rows, cols); arrays of shape S give (*S, len) or
    (*S, rows, cols)."""
    nested = isinstance(values[0], (list, tuple))
    flat = [v for row in values for v in row] if nested else list(values)
    tail = (len(values), len(values[0])) if nested else (len(values),)
    if all(isinstance(v, float) for v in flat):
        return np.array(flat).reshape(tail)
    arrays = np.broadcast_arrays(*flat)
    return np.stack(arrays, axis=-1).reshape(*arrays[0].shape, *tail)
