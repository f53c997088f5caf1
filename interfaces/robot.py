"""Facts about the robot that every service and the wire format share.

Joint order of every 12-vector on the bus (JointTargets, SensorFrame): left leg
first, then right leg, each from hip to ankle.

Angle conventions (x forward, y left, z up, right-handed):

============  =====================================================
pitch         rotation about +y; positive = trunk leaning forward
roll (lean)   positive = trunk leaning left (toward +y), i.e. the
              *negative* right-handed rotation about +x, so that a
              positive lean angle puts the CoM on the positive axis
              in both planes (x = h tan pitch, y = h tan roll)
yaw           rotation about +z; positive = turning left
============  =====================================================

Joint angles themselves follow the URDF axes (right-handed about each axis).
"""

from __future__ import annotations

SIDES: tuple[str, str] = ("left", "right")
LEG_JOINTS: tuple[str, ...] = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
JOINT_NAMES: tuple[str, ...] = tuple(f"{s[0]}_{j}" for s in SIDES for j in LEG_JOINTS)
N_JOINTS: int = len(JOINT_NAMES)
#: control tick of every plant, s (100 Hz); messages carry tick and t = tick * CONTROL_DT
CONTROL_DT: float = 0.01
#: the largest commanded step the legs reach: sagittal x (m/step), lateral y (m/step, beyond the nominal
#: separation), yaw (rad/step); the CPG's default step clips (services/motion/cpg.py CPGParams)
STEP_REACH: tuple[float, float, float] = (0.25, 0.2, 0.3)
