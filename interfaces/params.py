"""The base of every parameter set: a frozen, strict msgspec Struct.

Each core owns its parameter Struct (``CPGParams``, ``CaptureStepParams``, ...); the
orchestrator composes them into one tree (``orchestrator.params.StackParams``), stores the
resolved tree with every result and hands it to the services as JSON in ``BIPED_PARAMS``
(``services.runtime.params``). Unknown fields and values outside a field's range are errors
that name the field.
"""

from __future__ import annotations

from typing import Annotated

import msgspec


class Params(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Parameters of one part; fields carry their units in the owner's docstring."""


Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
