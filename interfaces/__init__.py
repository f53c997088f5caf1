"""Typed bus messages (msgspec Structs = MessagePack maps), their codec and key catalog.

No Zenoh here: this package is the contract a robot's firmware or a C++ gateway
implements too.
"""

from interfaces import keys
from interfaces.admin import ServiceHealth
from interfaces.base import SCHEMA_VERSION, Message
from interfaces.codec import DecodeError, decode, encode
from interfaces.control import (LEARNING_MODES, MODE_CONTROLLERS, MODES, FootstepPlan, LearnedOffsets, Mode, WalkCommand,
                                mode_services, mode_uses)
from interfaces.estimation import StateEstimate, StepEvent
from interfaces.experiment import FallEvent, GroundTruth, Push, Reset
from interfaces.plant import JointTargets, SensorFrame

#: every message type: the Message subclasses of the modules imported above (a new one is listed by defining it)
ALL_MESSAGES: tuple[type[Message], ...] = tuple(Message.__subclasses__())

__all__ = [
    "ALL_MESSAGES", "LEARNING_MODES", "MODE_CONTROLLERS", "MODES", "SCHEMA_VERSION", "DecodeError", "FallEvent", "FootstepPlan",
    "GroundTruth", "JointTargets", "LearnedOffsets", "Message", "Mode", "Push", "Reset",
    "SensorFrame", "ServiceHealth", "StateEstimate", "StepEvent", "WalkCommand",
    "decode", "encode", "keys", "mode_services", "mode_uses",
]
