"""What a recording shows, computed from bus messages: pure geometry, no I/O.

Footprints and the support polygon come from the URDF's sole (model.robot.sole_geometry); the capture
point is the Linear Inverted Pendulum's instantaneous capture point (Pratt et al. 2006, "Capture Point: A Step
toward Humanoid Push Recovery"): the CoM's ground projection plus its horizontal velocity over omega =
sqrt(g / z_com).
"""

from __future__ import annotations

import numpy as np

from interfaces import FootstepPlan, GroundTruth, StepEvent
from model.robot import FOOT_SEPARATION, sole_geometry

GRAVITY = 9.81  # m/s^2
#: the ankle point (foot frame origin) above the sole, m
ANKLE_HEIGHT = float(-sole_geometry()[0][2])


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def sole_outline(side: str, ankle_xy, yaw: float, z: float = 0.001) -> np.ndarray:
    """The sole's 4 corners (then the first again: a closed strip), world x, y, z in m, of the ``side`` foot
    whose ankle point is at ``ankle_xy`` with heading ``yaw`` rad; drawn ``z`` m above the floor."""
    _, corners = sole_geometry()
    xy = corners[[0, 1, 3, 2, 0], :2] * ([1.0, 1.0] if side == "left" else [1.0, -1.0])
    world = np.asarray(ankle_xy, dtype=float)[:2] + xy @ _yaw_matrix(yaw).T
    return np.column_stack([world, np.full(len(world), z)])


def foot_pose(g: GroundTruth, side: str) -> tuple[np.ndarray, float]:
    """(ankle point x, y, z in m, heading rad) of one foot in the ground truth."""
    return (np.asarray(g.left_foot), g.left_yaw) if side == "left" else (np.asarray(g.right_foot), g.right_yaw)


def support_polygon(g: GroundTruth) -> np.ndarray:
    """Convex hull (closed, counter-clockwise, on the floor) of the soles in contact; empty (0, 3) in flight."""
    pts = [sole_outline(side, *foot_pose(g, side))[:4, :2] for side, on in zip(("left", "right"), g.contacts) if on]
    if not pts:
        return np.zeros((0, 3))
    hull = convex_hull(np.vstack(pts))
    hull = np.vstack([hull, hull[:1]])
    return np.column_stack([hull, np.full(len(hull), 0.002)])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (Andrew's monotone chain)."""
    pts = sorted(map(tuple, np.asarray(points, dtype=float)))
    if len(pts) < 3:
        return np.array(pts)

    def half(seq):
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0.0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def capture_point(g: GroundTruth) -> np.ndarray:
    """The instantaneous capture point on the floor (x, y, 0), m, from the ground-truth CoM."""
    com, vel = np.asarray(g.com), np.asarray(g.com_vel)
    omega = np.sqrt(GRAVITY / max(com[2], 1e-3))
    return np.array([com[0] + vel[0] / omega, com[1] + vel[1] / omega, 0.0])


def planned_landing(plan: FootstepPlan, g: GroundTruth) -> tuple[str, np.ndarray, float]:
    """(swing side, ankle point x, y in m, heading rad) where the plan puts the swing foot: its ``footstep``
    relative to the support foot, in the support foot's frame."""
    swing = "right" if plan.support == "left" else "left"
    (p, yaw) = foot_pose(g, plan.support)
    xy = p[:2] + _yaw_matrix(yaw) @ np.asarray(plan.footstep[:2])
    return swing, xy, yaw + plan.footstep[2]


def step_error(step: StepEvent) -> tuple[float, float]:
    """(sagittal, lateral) step-size error of a finished step, m: the measured step minus the commanded one,
    laterally also minus the feet's nominal separation (FOOT_SEPARATION, toward the side that stepped)."""
    side = 1.0 if step.new_support == "left" else -1.0
    return (step.step_size[0] - step.commanded[0],
            step.step_size[1] - side * FOOT_SEPARATION - step.commanded[1])
