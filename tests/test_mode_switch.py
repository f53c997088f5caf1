"""A robot already walking, switched to another mode (in-process stack, `biped bench mode_switch`'s episodes)."""

import pytest

from bench.mode_switch import switched
from orchestrator.params import StackParams


@pytest.mark.parametrize("tick", [650, 950])
def test_a_robot_switched_from_open_loop_to_analytic_forward_walks_forward(tick):
    """Without the analytic runaway guard these two switches (plant seed 0) settled into walking 6 m backwards
    in 20 s (docs/experiments/analytic.md)."""
    got = switched(("open_loop", "analytic", 0.05, StackParams(), tick, 10.0))
    assert not got["fell"] and got["travel_m"] > 1.0, got
