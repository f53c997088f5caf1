"""Experiment control and evaluation: Push, PushApplied, Reset, FallEvent, GroundTruth."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from interfaces.base import Angle, Count, Message, bounded, vector

Position3 = vector(3, -1e4, 1e4, "m, world frame")


class Push(Message, kw_only=True):
    """Orchestrator -> plant. A constant force at the trunk CoM.

    tick        plant tick at which the force starts (the next tick if that is past);
                scheduling ahead keeps lockstep trials deterministic

    push_id     caller's id, echoed in logs
    impulse     magnitude of the impulse, N s (force = impulse / duration)
    direction   horizontal direction in the world frame (x, y), not zero; normalised by the plant
    duration    duration of the force, s

    A plant applies at most its configured maximum impulse (SimConfig.max_push_impulse) and
    acknowledges every push it applies with a PushApplied.
    """

    push_id: Count = 0
    impulse: bounded(0.0, 100.0, "N s")
    direction: vector(2, -1e3, 1e3) = msgspec.field(default_factory=lambda: [1.0, 0.0])
    duration: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.1

    def __post_init__(self) -> None:
        if self.direction[0] == 0.0 and self.direction[1] == 0.0:
            raise ValueError("invalid: push direction must not be zero - at `$.direction`")


class PushApplied(Message, kw_only=True):
    """Plant -> orchestrator. The acknowledgement of a push the plant applied: the force started at
    ``tick``. A push without one did not happen (rejected, or dropped by a Reset).

    push_id     the Push's id
    impulse     applied impulse, N s
    direction   applied direction, a unit vector in the world frame (x, y)
    duration    duration of the force, s
    episode     SensorFrame episode it was applied in
    """

    push_id: Count
    impulse: bounded(0.0, 100.0, "N s")
    direction: vector(2, -1.0, 1.0)
    duration: bounded(0.0, 2.0, "s")
    episode: Count = 0


class Reset(Message, kw_only=True):
    """Orchestrator -> plant. Back to the standing pose after the current tick; new noise seed.

    seed    seed of the plant's noise generators for the new episode
    """

    seed: Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)] = 0


class FallEvent(Message, kw_only=True):
    """Plant -> orchestrator. The trial ended: the robot fell, or the simulation broke.

    reason      'tilt' (trunk tilt > 45 deg), 'height' (trunk below 60 % of standing height)
                or 'numerical' (NaN / exploding state)
    detail      human-readable detail
    tilt        trunk tilt from vertical at the event, rad
    episode     SensorFrame episode that ended
    """

    reason: Literal["tilt", "height", "numerical"]
    detail: Annotated[str, msgspec.Meta(max_length=500)] = ""
    tilt: bounded(0.0, 10.0, "rad") = 0.0
    episode: Count = 0


class GroundTruth(Message, kw_only=True):
    """Plant (simulation) -> evaluation only. No controller may subscribe to it.

    com, com_vel          whole-body CoM in the world, m, m/s
    trunk_pos             trunk origin in the world, m
    trunk_rpy             trunk roll (+ = lean left), pitch (+ = lean forward), yaw, rad
    left_foot, right_foot foot frame origin (ankle point, 0.04 m above the sole) x, y, z, m
    left_yaw, right_yaw   foot headings, rad
    sole_heights          lowest sole-corner height of (left, right) foot above the floor, m
    contacts              (left, right) foot in contact with the floor
    episode               SensorFrame episode
    """

    com: Position3
    com_vel: vector(3, -50.0, 50.0, "m/s")
    trunk_pos: Position3
    trunk_rpy: vector(3, -3.1416, 3.1416, "rad")
    left_foot: Position3
    right_foot: Position3
    left_yaw: Angle = 0.0
    right_yaw: Angle = 0.0
    sole_heights: vector(2, -1e4, 1e4, "m") = msgspec.field(default_factory=lambda: [0.0, 0.0])
    contacts: Annotated[list[bool], msgspec.Meta(min_length=2, max_length=2)] = msgspec.field(
        default_factory=lambda: [False, False]
    )
    episode: Count = 0
