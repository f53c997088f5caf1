"""Messages between the plant (simulator or robot gateway) and the controllers.

Frames: world x forward, y left, z up; the trunk (IMU) frame is fixed to the
trunk with the same axes when upright. Joint vectors follow ``interfaces.robot.JOINT_NAMES``.
"""

from __future__ import annotations

import math
from typing import Annotated

import msgspec

from interfaces.base import Count, JointRates, Joints, Message, Quat, bounded, vector

MAX_PREVIEW_ROWS = 10  # rows a PreviewedTargets preview may hold


class SensorFrame(Message, kw_only=True):
    """Plant -> all. Published every control tick k; in lockstep the plant then waits for JointTargets(k).

    episode     int        incremented by every Reset; a service resets its state when it changes
    joint_pos   12 floats  measured joint angles, rad
    joint_vel   12 floats  measured joint velocities, rad/s
    imu_quat    4 floats   trunk orientation w, x, y, z (trunk -> world), a unit quaternion (norm 0.9-1.1)
    imu_gyro    3 floats   angular velocity in the trunk frame, rad/s
    imu_acc     3 floats   specific force (acceleration minus gravity) in the trunk frame, m/s^2;
                           reads (0, 0, +9.81) at rest upright
    """

    episode: Count
    joint_pos: Joints
    joint_vel: JointRates
    imu_quat: Quat
    imu_gyro: vector(3, -100.0, 100.0, "rad/s")
    imu_acc: vector(3, -1000.0, 1000.0, "m/s^2")

    def __post_init__(self) -> None:
        norm = math.sqrt(sum(q * q for q in self.imu_quat))
        if not 0.9 <= norm <= 1.1:
            raise ValueError(f"invalid: imu_quat is not a unit quaternion (norm {norm:.3g}) - at `$.imu_quat`")


class JointTargets(Message, kw_only=True):
    """Motion -> plant. Joint position targets for tick k (the reply that lets the plant step). On the bus the
    motion service sends them as ``PreviewedTargets``; the robot's UDP protocol carries these fields only.

    positions   12 floats  target joint angles, rad
    phase       float      gait phase of the CPG at this tick, rad in [0, 2 pi)
    support     str        support leg the CPG is standing on: 'left' | 'right' | 'double'
    """

    positions: Joints
    phase: bounded(0.0, 6.2832, "rad") = 0.0
    support: Annotated[str, msgspec.Meta(pattern="^(left|right|double)$")] = "double"


class PreviewedTargets(JointTargets, kw_only=True):
    """Motion -> plant, on the bus: JointTargets and what comes after them. A receiver that decodes them as
    JointTargets (the gateway, a recorder) ignores the preview.

    preview        rows of 12 floats: the targets of ticks k + preview_every * (i + 1), rad, the CPG run on with
                   this tick's inputs held; a realtime plant plays them while the next targets are late (at most
                   ``MAX_PREVIEW_ROWS``; none in lockstep)
    preview_every  int: ticks between preview rows (1-50)
    """

    preview: Annotated[list[Joints], msgspec.Meta(max_length=MAX_PREVIEW_ROWS)] = []
    preview_every: Annotated[int, msgspec.Meta(ge=1, le=50)] = 1


class Hold(Message, kw_only=True):
    """Gateway -> robot (UDP only). Stop walking: hold the joints stiffly at their measured angles and ignore
    JointTargets until the next RobotReset. Re-sent with every SensorFrame while the gateway holds.

    tick, t     the robot's last SensorFrame tick and time
    reason      why: 'command_timeout' | 'link_lost' | 'fallen' | 'robot_restarted' | 'unsafe_targets'
    """

    reason: Annotated[str, msgspec.Meta(pattern="^(command_timeout|link_lost|fallen|robot_restarted|unsafe_targets)$")]


class RobotReset(Message, kw_only=True):
    """Gateway -> robot (UDP only). A bus Reset as the robot executes it: go to the standing pose, drop any
    Hold and start ``episode`` (its SensorFrames carry it from then on). Re-sent until a SensorFrame of
    ``episode`` arrives; the robot applies a given episode once and ignores the repeats.

    seed        seed of the plant's noise (a simulator's; firmware ignores it)
    episode     the new episode: one more than the robot's current one
    """

    seed: Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)] = 0
    episode: Count


class SafetyEvent(Message, kw_only=True):
    """Gateway -> bus (``biped/<robot>/plant/safety``). A safety mechanism acted: the robot was told to Hold
    (``kind`` as Hold.reason), or a Reset was not answered ('reset_unanswered').

    detail      human-readable detail, e.g. how long the link was silent
    episode     the robot's episode at the event
    """

    kind: Annotated[str, msgspec.Meta(
        pattern="^(command_timeout|link_lost|fallen|robot_restarted|unsafe_targets|reset_unanswered)$")]
    detail: Annotated[str, msgspec.Meta(max_length=500)] = ""
    episode: Count = 0
