"""Abstract leg interface <-> the 6 joint angles of one leg (Behnke, ICRA 2006).

The abstract leg (Behnke, "Online trajectory generation for omnidirectional
biped walking", ICRA 2006) describes a leg by quantities that are meaningful for
walking instead of by joint angles:

=================  =========  ==============================================
quantity           unit       meaning
=================  =========  ==============================================
extension (eta)    1          leg shortening, 0 = stretched, 1 = hip on ankle;
                              hip-ankle distance l = 2 L (1 - eta)
leg_roll (rho)     rad        roll of the hip-ankle line (about +x, right-handed:
                              + moves the foot to +y)
leg_pitch (theta)  rad        pitch of the hip-ankle line (about +y, right-
                              handed: + moves the foot backward, -x)
leg_yaw (psi)      rad        yaw of the leg (about +z, + turns the foot left)
foot_roll          rad        foot roll relative to the trunk (right-handed)
foot_pitch         rad        foot pitch relative to the trunk (right-handed)
=================  =========  ==============================================

All angles are relative to the trunk and follow the URDF joint axes (hip
yaw z -> hip roll x -> hip pitch y -> knee y -> ankle pitch y -> ankle roll x;
hip axes intersect at the hip point, ankle axes at the ankle point; thigh and
shank both L = 0.2 m). Mapping (exact for this kinematic structure, with the
foot angles measured in the yawed and rolled leg frame):

    knee        = 2 acos(1 - eta)
    hip_yaw     = psi
    hip_roll    = rho
    hip_pitch   = theta - knee / 2
    ankle_pitch = foot_pitch - theta - knee / 2
    ankle_roll  = foot_roll - rho

The foot is then parallel to the trunk's sole plane when foot_roll =
foot_pitch = 0. ``ankle_from_leg`` / ``leg_from_ankle`` convert between the
abstract leg and the ankle position relative to the hip (trunk frame, m).
"""

from __future__ import annotations

import numpy as np

from model.robot import SEGMENT


# Abstract-leg vector layout (one leg): eta, rho, theta, psi, foot_roll, foot_pitch.
N_ABSTRACT = 6


def joints_from_leg(leg: np.ndarray) -> np.ndarray:
    """Abstract leg(s) (..., 6) -> joint angles (..., 6) in LEG_JOINTS order."""
    leg = np.asarray(leg, dtype=float)
    eta, rho, theta, psi, f_roll, f_pitch = np.moveaxis(leg, -1, 0)
    knee = 2.0 * np.arccos(np.clip(1.0 - eta, -1.0, 1.0))
    return np.stack([psi, rho, theta - 0.5 * knee, knee, f_pitch - theta - 0.5 * knee, f_roll - rho], axis=-1)


def leg_from_joints(q: np.ndarray) -> np.ndarray:
    """Inverse of ``joints_from_leg``: joint angles (..., 6) -> abstract leg (..., 6)."""
    q = np.asarray(q, dtype=float)
    yaw, roll, h_pitch, knee, a_pitch, a_roll = np.moveaxis(q, -1, 0)
    theta = h_pitch + 0.5 * knee
    return np.stack([1.0 - np.cos(0.5 * knee), roll, theta, yaw, a_roll + roll, a_pitch + theta + 0.5 * knee], axis=-1)


def ankle_from_leg(leg: np.ndarray) -> np.ndarray:
    """Ankle position relative to the hip point, trunk frame (m): Rz(psi) Rx(rho) Ry(theta) (0, 0, -l)."""
    eta, rho, theta, psi = leg[0], leg[1], leg[2], leg[3]
    ell = 2.0 * SEGMENT * (1.0 - eta)
    v = np.array([-ell * np.sin(theta), 0.0, -ell * np.cos(theta)])
    v = np.array([v[0], -np.sin(rho) * v[2], np.cos(rho) * v[2]])
    c, s = np.cos(psi), np.sin(psi)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def leg_from_ankle(p: np.ndarray, psi: float = 0.0) -> np.ndarray:
    """Inverse of ``ankle_from_leg`` for a given leg yaw: ankle position (m) -> (eta, rho, theta, psi, 0, 0)."""
    c, s = np.cos(psi), np.sin(psi)
    x, y, z = c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]
    ell = float(np.sqrt(x * x + y * y + z * z))
    rho = np.arctan2(y, -z)
    theta = np.arcsin(np.clip(-x / ell, -1.0, 1.0))
    return np.array([1.0 - ell / (2.0 * SEGMENT), rho, theta, psi, 0.0, 0.0])
