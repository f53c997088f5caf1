"""Forward kinematics of the biped's visual boxes, from ``biped.urdf`` alone (numpy, no simulator).

``BoxModel.pose(trunk_pos, trunk_rpy, joint_pos)`` gives every visual box of the robot in the world:
centre (m), half size (m) and orientation (unit quaternion x, y, z, w), given the trunk pose (ground truth
or motion capture) and the 12 joint angles (rad, ``JOINT_NAMES`` order) the robot measured. Recordings
and replays draw the robot with it, so a real robot behind the gateway is drawn the same way as the
simulated one. The URDF's revolute joints rotate about their axis after their origin transform (URDF
spec: ``T_parent_child = T_origin * R(axis, q)``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from interfaces.robot import JOINT_NAMES
from model.robot import load_urdf_text


def rpy_matrix(roll_rh: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix Rz(yaw) Ry(pitch) Rx(roll_rh) (URDF's fixed-axis rpy; roll right-handed)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll_rh), np.sin(roll_rh), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def trunk_rotation(trunk_rpy) -> np.ndarray:
    """The trunk's rotation (trunk -> world) from the bus's (roll, pitch, yaw), roll + = lean left
    (interfaces.robot): the right-handed roll is its negative."""
    roll, pitch, yaw = trunk_rpy
    return rpy_matrix(-roll, pitch, yaw)


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` rad about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, w >= 0."""
    w = 0.5 * np.sqrt(max(1.0 + R[0, 0] + R[1, 1] + R[2, 2], 0.0))
    if w > 1e-6:
        q = np.array([(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w])
    else:  # a half turn: the axis from the largest diagonal element
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        v = np.zeros(3)
        v[i] = 0.5 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 0.0))
        v[j] = (R[j, i] + R[i, j]) / (4 * v[i])
        v[k] = (R[k, i] + R[i, k]) / (4 * v[i])
        q = np.array([*v, w])
    return q / np.linalg.norm(q)


def _origin(el: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    """(translation, rotation) of a URDF ``<origin>`` (identity when absent)."""
    if el is None:
        return np.zeros(3), np.eye(3)
    xyz = np.array([float(v) for v in el.get("xyz", "0 0 0").split()])
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    return xyz, rpy_matrix(*rpy)


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    origin: tuple[np.ndarray, np.ndarray]
    axis: np.ndarray
    index: int | None  # position in JOINT_NAMES; None for a fixed joint


@dataclass(frozen=True)
class Box:
    link: str
    origin: tuple[np.ndarray, np.ndarray]  # box centre in the link frame
    half_size: np.ndarray  # m


@dataclass(frozen=True)
class BoxModel:
    """The robot's visual boxes and the joint tree that carries them (root: the trunk)."""

    root: str
    joints: tuple[Joint, ...]  # parents before children
    boxes: tuple[Box, ...]

    @property
    def links(self) -> tuple[str, ...]:
        """The link of each box, in box order."""
        return tuple(b.link for b in self.boxes)

    @property
    def half_sizes(self) -> np.ndarray:
        """(n_boxes, 3) half sizes, m."""
        return np.array([b.half_size for b in self.boxes])

    def link_transforms(self, trunk_pos, trunk_rpy, joint_pos) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World (position m, rotation) of every link."""
        frames = {self.root: (np.asarray(trunk_pos, dtype=float), trunk_rotation(trunk_rpy))}
        for j in self.joints:
            p, R = frames[j.parent]
            t, Ro = j.origin
            Rc = R @ Ro
            if j.index is not None:
                Rc = Rc @ axis_rotation(j.axis, float(joint_pos[j.index]))
            frames[j.child] = (p + R @ t, Rc)
        return frames

    def pose(self, trunk_pos, trunk_rpy, joint_pos) -> tuple[np.ndarray, np.ndarray]:
        """Every box's world centre (n, 3) in m and orientation (n, 4) as x, y, z, w."""
        frames = self.link_transforms(trunk_pos, trunk_rpy, joint_pos)
        centres, quats = [], []
        for b in self.boxes:
            p, R = frames[b.link]
            t, Ro = b.origin
            centres.append(p + R @ t)
            quats.append(quaternion_xyzw(R @ Ro))
        return np.array(centres), np.array(quats)


@lru_cache(maxsize=1)
def box_model() -> BoxModel:
    """The biped's BoxModel, read from ``biped.urdf`` (visual boxes only)."""
    root_el = ET.fromstring(load_urdf_text())
    unordered = []
    for j in root_el.iter("joint"):
        axis = j.find("axis")
        a = np.array([float(v) for v in axis.get("xyz").split()]) if axis is not None else np.array([1.0, 0.0, 0.0])
        name = j.get("name")
        unordered.append(Joint(name, j.find("parent").get("link"), j.find("child").get("link"), _origin(j.find("origin")),
                               a / np.linalg.norm(a), JOINT_NAMES.index(name) if j.get("type") != "fixed" else None))
    children = {j.child for j in unordered}
    root = next(link.get("name") for link in root_el.iter("link") if link.get("name") not in children)
    ordered, known = [], {root}
    while len(ordered) < len(unordered):
        ready = [j for j in unordered if j.parent in known and j.child not in known]
        if not ready:
            raise ValueError("biped.urdf: the joints do not form a tree rooted at " + root)
        ordered += ready
        known |= {j.child for j in ready}
    boxes = []
    for link in root_el.iter("link"):
        for vis in link.iter("visual"):
            geom = vis.find("geometry/box")
            if geom is not None:
                size = np.array([float(v) for v in geom.get("size").split()])
                boxes.append(Box(link.get("name"), _origin(vis.find("origin")), 0.5 * size))
    return BoxModel(root, tuple(ordered), tuple(boxes))
