import numpy as np
import pytest

from gpibot.control.polynomials import (
    first_order,
    format_poly,
    hurwitz_gains,
    product,
    second_order,
)
from gpibot.errors import DesignError


def test_second_order_factor_has_the_stated_roots():
    zeta, wn = 0.5, 4.0
    roots = np.roots(second_order(zeta, wn))
    assert np.allclose(np.abs(roots), wn)
    assert np.allclose(roots.real, -zeta * wn)


def test_product_of_paper_observer_factors():
    # (s^2 + 40 s + 400)^3 = (s + 20)^6: the generator observer of section 3.4.1.
    poly = product(*[second_order(1.0, 20.0)] * 3)
    expected = np.poly(np.full(6, -20.0))
    assert np.allclose(poly, expected, rtol=1e-12)


def test_gains_are_lowest_power_first():
    poly = product(first_order(1.0), first_order(2.0), first_order(3.0))  # s^3+6s^2+11s+6
    assert hurwitz_gains(poly, 3, "test").tolist() == [6.0, 11.0, 6.0]


@pytest.mark.parametrize(
    ("poly", "message"),
    [
        (np.array([1.0, -1.0, 2.0]), "not Hurwitz"),
        (np.array([1.0, 0.0, 4.0]), "not Hurwitz"),  # roots on the imaginary axis
        (np.array([1.0, 3.0, 0.0]), "not Hurwitz"),  # a root at zero
        (np.array([2.0, 3.0, 1.0]), "monic"),
        (np.array([1.0, 3.0]), "degree 2"),
        (np.array([1.0, np.nan, 1.0]), "finite"),
    ],
)
def test_bad_designs_are_refused_by_name(poly, message):
    with pytest.raises(DesignError, match=message) as info:
        hurwitz_gains(poly, 2, "observer of x1")
    assert "observer of x1" in str(info.value)


@pytest.mark.parametrize("args", [(0.0, 1.0), (1.0, -2.0), (np.nan, 1.0)])
def test_bad_second_order_factor(args):
    with pytest.raises(DesignError, match="zeta > 0 and wn > 0"):
        second_order(*args)


def test_bad_first_order_factor():
    with pytest.raises(DesignError, match="p > 0"):
        first_order(-1.0)


def test_format_poly_reads_like_the_paper():
    assert format_poly(np.array([1.0, 6.0, 11.0, 6.0])) == "s^3 + 6 s^2 + 11 s + 6"
