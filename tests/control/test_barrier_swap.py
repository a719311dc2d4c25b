"""Symmetric swaps through the centre, the deadlock-prone case of barrier certificates: the
real controllers on pure unicycles (gpibot/sims/swap.py) with the safety layer between."""

from dataclasses import replace

import pytest

from gpibot.control.barrier import BarrierConfig
from gpibot.sims.swap import SwapSetup, run_swap

# 25 s moves across a 0.575 m circle (the group's swap radius in a 1.5 m arena).
SETUP = SwapSetup(radius_m=0.575, t1_s=1.0, t2_s=26.0, duration_s=34.0, goal_m=0.03)


@pytest.mark.parametrize("n", [2, 4])
def test_a_symmetric_swap_completes_without_collision(n):
    safety = BarrierConfig()
    run = run_swap(replace(SETUP, n=n), safety)
    assert run.min_distance_m >= safety.safety_distance_m
    assert run.reached == n
    assert run.time_to_goal_s < SETUP.duration_s - SETUP.t1_s
    assert run.interventions > 0 and run.solve_s.size > 0


def test_without_the_layer_the_swap_collides():
    run = run_swap(replace(SETUP, n=2), BarrierConfig(method="off"))
    assert run.min_distance_m < 0.05  # through each other at the centre
    assert run.interventions == 0 and run.solve_s.size == 0
