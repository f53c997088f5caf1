"""Common base of all bus messages and the field types they are built from.

Every float of every message is bounded (``ge``/``le``), so decoding rejects NaN, inf and
physically meaningless values as well as wrong types: a message that decodes makes sense.
``unbounded_fields`` finds a float field without bounds; ``interfaces`` refuses to import
with one (the rule holds for every message, present and future).
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import msgspec

#: Bumped on any incompatible change of a message; decode() rejects other versions.
SCHEMA_VERSION = 1

#: the largest tick any message may carry (100 Hz for ~350 years); keeps tick arithmetic in int64
MAX_TICK = 2**40


def bounded(lo: float, hi: float, description: str = "") -> Any:
    """A float within [lo, hi] (NaN and inf fail the bounds)."""
    return Annotated[float, msgspec.Meta(ge=lo, le=hi, description=description)]


def vector(n: int, lo: float, hi: float, description: str = "") -> Any:
    """A list of ``n`` floats, each within [lo, hi]."""
    return Annotated[list[bounded(lo, hi)], msgspec.Meta(min_length=n, max_length=n, description=description)]


Tick = Annotated[int, msgspec.Meta(ge=0, le=MAX_TICK, description="control tick of the plant (100 Hz)")]
Count = Annotated[int, msgspec.Meta(ge=0, le=2**62)]
Seconds = bounded(0.0, MAX_TICK * 0.01, "plant time, s")
Duration = bounded(0.0, 3600.0, "a duration, s")
Angle = bounded(-math.pi, math.pi, "rad")
Rate = bounded(-100.0, 100.0, "angular rate, rad/s")
Quat = vector(4, -1.001, 1.001, "w, x, y, z")
#: joint angles and targets, rad (every URDF limit lies within)
Joints = vector(12, -math.pi, math.pi, "JOINT_NAMES order, rad")
JointRates = vector(12, -200.0, 200.0, "JOINT_NAMES order, rad/s")
Robot = Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_\-]{1,32}$")]


class Message(msgspec.Struct, kw_only=True, forbid_unknown_fields=False):
    """Every message carries the plant's control tick and time, and the schema version.

    tick    int    control tick of the plant (100 Hz), monotonic over resets
    t       float  plant time at that tick, s
    schema  int    SCHEMA_VERSION of the sender
    """

    tick: Tick
    t: Seconds
    schema: int = SCHEMA_VERSION


def unbounded_fields(msg_type: type[Message]) -> list[str]:
    """``Type.field`` of every float (alone or in a list) without both a lower and an upper bound."""
    out = []
    for f in msgspec.inspect.type_info(msg_type).fields:
        t = f.type
        while isinstance(t, (msgspec.inspect.ListType, msgspec.inspect.DictType)):
            t = t.item_type if isinstance(t, msgspec.inspect.ListType) else t.value_type
        if isinstance(t, msgspec.inspect.FloatType) and (
                (t.ge is None and t.gt is None) or (t.le is None and t.lt is None)):
            out.append(f"{msg_type.__name__}.{f.name}")
    return out
