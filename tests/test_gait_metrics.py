"""Tests of orchestrator.gait_metrics on synthetic trajectories (ground truth that is known by construction)."""

from __future__ import annotations

import numpy as np

from orchestrator import gait_metrics


def _walk(n_steps: int, step_x: float, creep_x: float, samples_per_step: int = 40, swing_start: float = 0.0):
    """Feet walking in x: the swing foot lands ``step_x`` ahead of where the support foot stands, and the
    support foot slides ``creep_x`` forward, evenly, while it supports. Before each exchange the old support
    foot lifts for 3 samples and, with ``swing_start``, already moves that far forward (the start of its
    swing, which happens before its rise is seen). Returns sole heights, foot positions and contacts."""
    n = n_steps * samples_per_step + 1
    sole = np.zeros((n, 2))
    contact = np.ones((n, 2), bool)
    feet = np.zeros((2, n, 3))
    feet[1, :, 1] = -0.1
    support = 0
    for k in range(n_steps):
        a, b = k * samples_per_step, (k + 1) * samples_per_step
        swing = 1 - support
        lift = np.sin(np.linspace(0, np.pi, b - a)) * 0.02
        sole[a:b, swing] = lift + 0.005
        contact[a:b, swing] = False
        stand = b - 3  # the support foot's last sample on the floor
        feet[support, a:stand + 1, 0] = feet[support, a, 0] + np.linspace(0, creep_x, stand - a + 1)
        feet[support, stand + 1:, 0] = feet[support, stand, 0] + swing_start
        feet[swing, a:b, 0] = feet[swing, a, 0]
        feet[swing, b:, 0] = feet[support, stand, 0] + step_x  # lands at b, stays until it swings again
        sole[b, swing] = 0.0
        sole[stand + 1:b, support] = 0.001  # lifting, still within the hysteresis
        contact[stand + 1:b + 1, support] = False
        support = swing
    return sole, feet[0], feet[1], contact


def test_steps_and_support_creep_are_recovered():
    sole, lf, rf, contact = _walk(n_steps=12, step_x=0.002, creep_x=0.003)
    steps = gait_metrics.find_steps(sole, lf, rf, contact)
    assert len(steps.index) == 11  # an exchange is seen when the old support foot lifts: not the last one
    np.testing.assert_array_equal(steps.support[:4], [1, 0, 1, 0])
    creep = gait_metrics.support_creep(steps, lf, rf)
    assert creep.shape == (10, 2)
    np.testing.assert_allclose(creep[:, 0], 0.003, atol=1e-12)
    np.testing.assert_allclose(creep[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(steps.length[:, 0], 0.002, atol=1e-12)  # from where the crept foot stood
    assert gait_metrics.drift(lf, rf) > 11 * 0.004  # the feet moved by the steps and the creep


def test_the_swing_start_before_the_exchange_is_neither_creep_nor_a_shorter_step():
    sole, lf, rf, contact = _walk(n_steps=12, step_x=0.006, creep_x=0.0, swing_start=0.004)
    steps = gait_metrics.find_steps(sole, lf, rf, contact)
    np.testing.assert_allclose(gait_metrics.support_creep(steps, lf, rf), 0.0, atol=1e-12)
    np.testing.assert_allclose(steps.length[:, 0], 0.006, atol=1e-12)
    # measured at the exchange itself, the lifted foot would have shortened every step by the swing start
    at_exchange = np.where(steps.support[:, None] == 0, lf[steps.index, :2] - rf[steps.index, :2],
                           rf[steps.index, :2] - lf[steps.index, :2])
    np.testing.assert_allclose(at_exchange[:, 0], 0.002, atol=1e-12)


def test_no_creep_without_sliding():
    sole, lf, rf, contact = _walk(n_steps=6, step_x=0.0, creep_x=0.0)
    steps = gait_metrics.find_steps(sole, lf, rf, contact)
    np.testing.assert_allclose(gait_metrics.support_creep(steps, lf, rf), 0.0, atol=1e-12)
    assert gait_metrics.drift(lf, rf) < 1e-12
