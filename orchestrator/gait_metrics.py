"""Gait metrics from the simulator's ground truth (evaluation only; pure numpy).

Steps are found from the sole heights: the support foot is the lower one, with a
hysteresis of ``HYSTERESIS`` m; each change of support is a step. A step's
length is the new support foot's position relative to the old one's (world
x, y). Foot clearance of a step: the highest the swing foot's lowest sole
corner rises during it. Creep: how far the support foot moves while it supports
(between its touchdown and the next exchange); a walk in place drifts by the
steps plus the creep, and the creep is invisible to step sizes measured
relative to the old support foot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HYSTERESIS = 0.003  # m


@dataclass(frozen=True)
class Steps:
    """Support exchanges found in a trajectory."""

    index: np.ndarray  # sample index of each exchange
    length: np.ndarray  # (n, 2) new support foot relative to the old, world x, y, m
    clearance: np.ndarray  # (n,) max swing-foot sole height during the step that ended, m
    support: np.ndarray  # (n,) the foot that supports after each exchange (0 left, 1 right)


def find_steps(sole_heights: np.ndarray, left_foot: np.ndarray, right_foot: np.ndarray) -> Steps:
    """Support exchanges from (n, 2) sole heights and (n, 3) foot positions."""
    support = 0 if sole_heights[0, 0] <= sole_heights[0, 1] else 1
    feet = (left_foot, right_foot)
    idx, length, clearance, new_support = [], [], [], []
    peak = 0.0
    for i in range(1, len(sole_heights)):
        swing = 1 - support
        peak = max(peak, float(sole_heights[i, swing]))
        if sole_heights[i, swing] < sole_heights[i, support] - HYSTERESIS:
            idx.append(i)
            length.append(feet[swing][i, :2] - feet[support][i, :2])
            clearance.append(peak)
            new_support.append(swing)
            support, peak = swing, 0.0
    return Steps(np.array(idx, dtype=int), np.array(length).reshape(-1, 2), np.array(clearance),
                 np.array(new_support, dtype=int))


def support_creep(steps: Steps, left_foot: np.ndarray, right_foot: np.ndarray) -> np.ndarray:
    """(n - 1, 2) world x, y the support foot moved from each exchange to the next, m."""
    feet = (left_foot, right_foot)
    return np.array([feet[f][b - 1, :2] - feet[f][a, :2]
                     for a, b, f in zip(steps.index[:-1], steps.index[1:], steps.support[:-1])]).reshape(-1, 2)


def drift(left_foot: np.ndarray, right_foot: np.ndarray) -> float:
    """Horizontal distance the mid-point of the feet moved from first to last sample, m."""
    mid = 0.5 * (left_foot[:, :2] + right_foot[:, :2])
    return float(np.linalg.norm(mid[-1] - mid[0]))
