"""Tests of orchestrator.gait_metrics on synthetic trajectories (ground truth that is known by construction)."""

from __future__ import annotations

import numpy as np

from orchestrator import gait_metrics


def _walk(n_steps: int, step_x: float, creep_x: float, samples_per_step: int = 40):
    """Feet walking in x: the swing foot lands ``step_x`` ahead of the support foot, and the support foot
    moves ``creep_x`` forward, evenly, while it supports. Returns sole heights and foot positions."""
    n = n_steps * samples_per_step + 1
    sole = np.zeros((n, 2))
    feet = np.zeros((2, n, 3))
    feet[1, :, 1] = -0.1
    support = 0
    for k in range(n_steps):
        a, b = k * samples_per_step, (k + 1) * samples_per_step
        swing = 1 - support
        lift = np.sin(np.linspace(0, np.pi, b - a)) * 0.02
        sole[a:b, swing] = lift + 0.005
        feet[support, a:b + 1, 0] = feet[support, a, 0] + np.linspace(0, creep_x, b - a + 1)
        feet[swing, a:b, 0] = feet[swing, a, 0]
        feet[swing, b:, 0] = feet[support, b, 0] + step_x  # lands at b, stays until it swings again
        sole[b, swing] = 0.0
        support = swing
    return sole, feet[0], feet[1]


def test_steps_and_support_creep_are_recovered():
    sole, lf, rf = _walk(n_steps=12, step_x=0.002, creep_x=0.003)
    steps = gait_metrics.find_steps(sole, lf, rf)
    assert len(steps.index) == 11  # an exchange is seen when the old support foot lifts: not the last one
    np.testing.assert_array_equal(steps.support[:4], [1, 0, 1, 0])
    creep = gait_metrics.support_creep(steps, lf, rf)
    assert creep.shape == (10, 2)
    np.testing.assert_allclose(creep[:, 0], 0.003 * (39 / 40), atol=1e-12)  # up to the sample before the exchange
    np.testing.assert_allclose(creep[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(steps.length[:, 0], 0.002, atol=1e-12)  # relative to the crept support foot
    assert gait_metrics.drift(lf, rf) > 11 * 0.004  # the feet moved by the steps and the creep


def test_no_creep_without_sliding():
    sole, lf, rf = _walk(n_steps=6, step_x=0.0, creep_x=0.0)
    steps = gait_metrics.find_steps(sole, lf, rf)
    np.testing.assert_allclose(gait_metrics.support_creep(steps, lf, rf), 0.0, atol=1e-12)
    assert gait_metrics.drift(lf, rf) < 1e-12
