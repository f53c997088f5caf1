"""Gait metrics from the simulator's ground truth (evaluation only; pure numpy).

Steps are found from the sole heights: the support foot is the lower one, with a
hysteresis of ``HYSTERESIS`` m; each change of support is a step. The exchange
is seen only once the old support foot has lifted ``HYSTERESIS`` m, when it has
already left the floor and swings forward, so a foot's place on the floor is
taken at its last sample in contact before the exchange (its lift-off). A step's
length is the new support foot's position at the exchange relative to where the
old one stood at its lift-off (world x, y): summed over a walk, the lengths and
the creep are how far the feet went. Foot clearance of a step: the highest the
swing foot's lowest sole corner rises during it. Creep: how far the support foot
moves on the floor while it supports (from the exchange that made it the support
foot to its lift-off): slip.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

HYSTERESIS = 0.003  # m


@dataclass(frozen=True)
class Steps:
    """Support exchanges found in a trajectory."""

    index: np.ndarray  # sample index of each exchange
    length: np.ndarray  # (n, 2) new support foot relative to where the old one stood, world x, y, m
    clearance: np.ndarray  # (n,) max swing-foot sole height during the step that ended, m
    support: np.ndarray  # (n,) the foot that supports after each exchange (0 left, 1 right)
    lift_off: np.ndarray  # (n,) sample index of the old support foot's last contact before each exchange


def find_steps(sole_heights: np.ndarray, left_foot: np.ndarray, right_foot: np.ndarray,
               contacts: np.ndarray) -> Steps:
    """Support exchanges from (n, 2) sole heights, (n, 3) foot positions and (n, 2) foot contacts."""
    support = 0 if sole_heights[0, 0] <= sole_heights[0, 1] else 1
    feet = (left_foot, right_foot)
    idx, length, clearance, new_support, lift_off = [], [], [], [], []
    peak, stood = 0.0, 0
    for i in range(1, len(sole_heights)):
        swing = 1 - support
        peak = max(peak, float(sole_heights[i, swing]))
        if contacts[i, support]:
            stood = i
        if sole_heights[i, swing] < sole_heights[i, support] - HYSTERESIS:
            idx.append(i)
            length.append(feet[swing][i, :2] - feet[support][stood, :2])
            clearance.append(peak)
            new_support.append(swing)
            lift_off.append(stood)
            support, peak, stood = swing, 0.0, i
    return Steps(np.array(idx, dtype=int), np.array(length).reshape(-1, 2), np.array(clearance),
                 np.array(new_support, dtype=int), np.array(lift_off, dtype=int))


def feet(truth: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) world positions of the left and the right foot of a ground-truth sequence (GroundTruth), m."""
    return np.array([g.left_foot for g in truth]), np.array([g.right_foot for g in truth])


def steps_of(truth: Sequence) -> Steps:
    """``find_steps`` of a ground-truth sequence (GroundTruth: sole heights, feet, contacts)."""
    return find_steps(np.array([g.sole_heights for g in truth]), *feet(truth), np.array([g.contacts for g in truth]))


def support_creep(steps: Steps, left_foot: np.ndarray, right_foot: np.ndarray) -> np.ndarray:
    """(n - 1, 2) world x, y the support foot moved on the floor from each exchange to its lift-off, m."""
    feet = (left_foot, right_foot)
    return np.array([feet[f][b, :2] - feet[f][a, :2]
                     for a, b, f in zip(steps.index[:-1], steps.lift_off[1:], steps.support[:-1])]).reshape(-1, 2)


def drift(left_foot: np.ndarray, right_foot: np.ndarray) -> float:
    """Horizontal distance the mid-point of the feet moved from first to last sample, m."""
    mid = 0.5 * (left_foot[:, :2] + right_foot[:, :2])
    return float(np.linalg.norm(mid[-1] - mid[0]))
