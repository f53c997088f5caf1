"""One codec for every message on the bus: MessagePack via msgspec.

``encode(msg) -> bytes`` and ``decode(data, Type) -> msg``. Messages are encoded
as MessagePack maps keyed by the field names, so any MessagePack library (a
robot's C firmware, a C++ gateway, Python's ``msgpack``) reads and writes them.
Decoding validates types, lengths, ranges and enum values; every failure —
garbage bytes, truncation, a wrong type, an unknown enum value, a foreign
schema version — raises :class:`DecodeError`. A message that is well formed but
makes no sense (a float out of its physical bounds, NaN, inf, a zero push direction)
raises its subclass :class:`InvalidMessage`, whose ``reason`` names the field
(``range:$.step_size``), so consumers count the two apart.
"""

from __future__ import annotations

import re
from typing import TypeVar

import msgspec

from interfaces.base import SCHEMA_VERSION, Message

__all__ = ["DecodeError", "InvalidMessage", "decode", "encode"]

M = TypeVar("M", bound=Message)

_encoder = msgspec.msgpack.Encoder()
_decoders: dict[type, msgspec.msgpack.Decoder] = {}


_BOUND = re.compile(r"^Expected `(float|int)` [<>]=? ")
_WHERE = re.compile(r" - at `(\$[^`]*)`")


class DecodeError(ValueError):
    """Bytes that are not a valid message of the expected type."""


class InvalidMessage(DecodeError):
    """A well-formed message whose values make no sense; ``reason`` is ``range:<field path>``."""

    def __init__(self, text: str, reason: str) -> None:
        super().__init__(text)
        self.reason = reason


def _rejection(msg_type: type, exc: msgspec.ValidationError) -> DecodeError:
    text = str(exc)
    if _BOUND.match(text) or text.startswith("invalid: "):
        where = _WHERE.search(text)
        return InvalidMessage(f"{msg_type.__name__}: {text}", f"range:{where.group(1) if where else '$'}")
    return DecodeError(f"{msg_type.__name__}: {text}")


def encode(msg: Message) -> bytes:
    """Serialize a message to MessagePack bytes."""
    return _encoder.encode(msg)


def decode(data: bytes | bytearray | memoryview, msg_type: type[M]) -> M:
    """Deserialize and validate ``data`` as ``msg_type``; raise DecodeError on any problem."""
    decoder = _decoders.get(msg_type)
    if decoder is None:
        decoder = _decoders[msg_type] = msgspec.msgpack.Decoder(msg_type)
    try:
        msg = decoder.decode(data)
    except msgspec.ValidationError as exc:
        raise _rejection(msg_type, exc) from None
    except msgspec.DecodeError as exc:
        raise DecodeError(f"{msg_type.__name__}: {exc}") from None
    except Exception as exc:  # anything else msgspec may raise on hostile input
        raise DecodeError(f"{msg_type.__name__}: {type(exc).__name__}: {exc}") from None
    if msg.schema != SCHEMA_VERSION:
        raise DecodeError(f"{msg_type.__name__}: schema version {msg.schema}, expected {SCHEMA_VERSION}")
    return msg

