"""Typed bus messages (msgspec Structs = MessagePack maps), their codec and key catalog.

No Zenoh here: this package is the contract a robot's firmware or a C++ gateway
implements too.
"""

from interfaces import keys
from interfaces.admin import ServiceHealth
from interfaces.base import SCHEMA_VERSION, Message, unbounded_fields
from interfaces.codec import DecodeError, InvalidMessage, decode, encode
from interfaces.control import (LEARNING_MODES, MODE_CONTROLLERS, MODES, FootstepPlan, LearnedOffsets, Mode, WalkCommand,
                                mode_services, mode_uses)
from interfaces.estimation import StateEstimate, StepEvent
from interfaces.experiment import FallEvent, GroundTruth, Push, PushApplied, Reset
from interfaces.plant import Hold, JointTargets, PreviewedTargets, RobotReset, SafetyEvent, SensorFrame

#: every message type: the Message subclasses of the modules imported above (a new one is listed by defining it)
ALL_MESSAGES: tuple[type[Message], ...] = tuple(Message.__subclasses__())
#: the rule of interfaces.base: no message may carry a float without physical bounds
_UNBOUNDED = [name for m in ALL_MESSAGES for name in unbounded_fields(m)]
if _UNBOUNDED:
    raise TypeError(f"message fields without bounds (interfaces.base.bounded): {', '.join(_UNBOUNDED)}")

__all__ = [
    "ALL_MESSAGES", "LEARNING_MODES", "MODE_CONTROLLERS", "MODES", "SCHEMA_VERSION", "DecodeError", "FallEvent", "FootstepPlan",
    "GroundTruth", "Hold", "InvalidMessage", "JointTargets", "LearnedOffsets", "Message", "Mode", "PreviewedTargets", "Push", "PushApplied", "Reset",
    "RobotReset", "SafetyEvent", "SensorFrame", "ServiceHealth", "StateEstimate", "StepEvent", "WalkCommand",
    "decode", "encode", "keys", "mode_services", "mode_uses",
]
