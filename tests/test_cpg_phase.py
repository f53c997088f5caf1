"""Regression: the CPG phase stays in [0, 2 pi) when time_remaining = 0 drives it at freq_max.

Without the snap of a step progress within 1e-9 of 1 to the exchange, the phase
could round to exactly 2 pi without an exchange; the next tick then started a
"new" step at 2 pi and JointTargets(phase > 2 pi) failed to encode. Seen in the
analytic stack with lift = 0.12 at t = 2.29 s, seed 0.
"""

import numpy as np

from orchestrator.inproc import InProcessStack
from orchestrator.params import resolve


def test_phase_stays_below_two_pi_in_the_analytic_stack():
    stack = InProcessStack(mode="analytic", params=resolve({"cpg": {"lift": 0.12}}), learning=False)
    rec = stack.episode(0, 2.5)
    assert len(rec.truth) > 200
    assert 0.0 <= stack.motion.cpg.phase < 2 * np.pi
