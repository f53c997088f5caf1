"""The robot: ``biped.urdf`` (data sheet: README.md in this folder) and the geometry read from it.

Every length here comes from the URDF, so a changed robot file changes every user at once:
``SEGMENT`` (thigh = shank length, m), ``FOOT_SEPARATION`` (lateral distance of the hip
yaw axes, the feet's distance when stepping in place, m), ``sole_geometry()`` (sole centre
and corners in the foot frame, m) and ``joint_limits()``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

import numpy as np

from interfaces.robot import JOINT_NAMES

FOOT_LINK = "l_foot"  # the left foot; the right one is its mirror image (y negated)


def urdf_path() -> Path:
    """Absolute path of the biped URDF."""
    return Path(__file__).with_name("biped.urdf")


@lru_cache(maxsize=1)
def load_urdf_text() -> str:
    """The URDF as a string (what DartLoader.parseSkeletonString takes)."""
    return urdf_path().read_text()


@lru_cache(maxsize=1)
def _root() -> ET.Element:
    return ET.fromstring(load_urdf_text())


def _joint_origin(name: str) -> np.ndarray:
    joint = next(j for j in _root().iter("joint") if j.get("name") == name)
    return np.array([float(v) for v in joint.find("origin").get("xyz").split()])


@lru_cache(maxsize=1)
def joint_limits() -> dict[str, np.ndarray]:
    """URDF limits as 12-vectors in JOINT_NAMES order: lower, upper (rad), velocity (rad/s), effort (N m)."""
    by_name = {j.get("name"): j.find("limit") for j in _root().iter("joint")}
    keys = ("lower", "upper", "velocity", "effort")
    out = {k: np.array([float(by_name[n].get(k)) for n in JOINT_NAMES]) for k in keys}
    for v in out.values():
        v.setflags(write=False)
    return out


@lru_cache(maxsize=1)
def sole_geometry() -> tuple[np.ndarray, np.ndarray]:
    """Left foot's sole centre (3,) and its 4 sole corners (4, 3) in the foot frame (m), from the collision box.

    The right foot is the mirror image (y negated).
    """
    link = next(l for l in _root().iter("link") if l.get("name") == FOOT_LINK)
    box = link.find("collision")
    origin = np.array([float(v) for v in box.find("origin").get("xyz").split()])
    size = np.array([float(v) for v in box.find("geometry/box").get("size").split()])
    centre = origin - [0.0, 0.0, 0.5 * size[2]]
    corners = np.array([centre + [sx * 0.5 * size[0], sy * 0.5 * size[1], 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    for a in (centre, corners):
        a.setflags(write=False)
    return centre, corners


#: thigh = shank length (m): hip pitch to knee, knee to ankle
SEGMENT: float = float(-_joint_origin("l_knee")[2])
#: lateral distance of the two hip yaw axes (m): the feet's distance when stepping in place
FOOT_SEPARATION: float = float(_joint_origin("l_hip_yaw")[1] - _joint_origin("r_hip_yaw")[1])
