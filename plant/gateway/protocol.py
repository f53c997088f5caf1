"""The robot's UDP wire protocol: an 8-byte header, then one MessagePack map (docs/robot-protocol.md).

==========  =====  =====================================================
offset      bytes  field
==========  =====  =====================================================
0           2      magic ``b"BP"`` (0x42 0x50)
2           1      protocol version (``VERSION``)
3           1      datagram type (``Datagram``)
4           4      sequence number, uint32 big-endian, +1 per datagram of a sender, wraps
8           ...    body: the message of the type as a MessagePack map (interfaces/)
==========  =====  =====================================================

Pure encoding and decoding, no sockets: ``plant.gateway.core`` and the robot emulator use it,
and the examples of the protocol document are decoded by the tests.
"""

from __future__ import annotations

import enum
import struct
from typing import NamedTuple

from interfaces import (DecodeError, GroundTruth, Hold, JointTargets, Message, Push, PushApplied, RobotReset,
                        SensorFrame, decode, encode)

MAGIC = b"BP"
VERSION = 1
HEADER = struct.Struct(">2sBBI")  # magic, version, type, sequence number
MAX_DATAGRAM = 1400  # bytes: below an Ethernet MTU, so a datagram is never fragmented
SEQ_MOD = 2**32
#: datagrams in a row not newer than the last one taken, after which a receiver takes the next one as its
#: new base: the sender restarted and counts from the start again (a replay can at most cause that)
RESYNC_AFTER = 10


class Datagram(enum.IntEnum):
    """Datagram types; robot -> gateway below 16, gateway -> robot from 16."""

    SENSOR_FRAME = 1  # every control tick
    PUSH_APPLIED = 2  # a push device applied a Push (robots without one never send it)
    GROUND_TRUTH = 3  # evaluation only: from a simulator or a motion-capture system, optional
    JOINT_TARGETS = 16  # the controllers' answer to a SensorFrame
    HOLD = 17  # stop walking, hold the measured pose until a RobotReset
    ROBOT_RESET = 18  # go to the standing pose, start a new episode
    PUSH = 19  # for a push device, if the robot has one


BODY: dict[Datagram, type[Message]] = {
    Datagram.SENSOR_FRAME: SensorFrame, Datagram.PUSH_APPLIED: PushApplied, Datagram.GROUND_TRUTH: GroundTruth,
    Datagram.JOINT_TARGETS: JointTargets, Datagram.HOLD: Hold, Datagram.ROBOT_RESET: RobotReset,
    Datagram.PUSH: Push,
}
FROM_ROBOT = frozenset(d for d in Datagram if d < 16)
TYPE_OF: dict[type[Message], Datagram] = {body: kind for kind, body in BODY.items()}


class ProtocolError(ValueError):
    """A datagram that is not one of this protocol's; ``reason`` is the health counter it goes to."""

    def __init__(self, text: str, reason: str) -> None:
        super().__init__(text)
        self.reason = reason


class Decoded(NamedTuple):
    kind: Datagram
    seq: int
    msg: Message


def pack(msg: Message, seq: int) -> bytes:
    """``msg`` as a datagram with sequence number ``seq`` (taken modulo 2^32)."""
    return HEADER.pack(MAGIC, VERSION, TYPE_OF[type(msg)], seq % SEQ_MOD) + encode(msg)


def unpack(data: bytes) -> Decoded:
    """The datagram's type, sequence number and message; ProtocolError (with its reason) if it is none."""
    if len(data) > MAX_DATAGRAM:
        raise ProtocolError(f"{len(data)} bytes, more than {MAX_DATAGRAM}", "too_long")
    if len(data) < HEADER.size:
        raise ProtocolError(f"{len(data)} bytes, shorter than the {HEADER.size}-byte header", "no_header")
    magic, version, kind, seq = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f"magic {magic!r}, not {MAGIC!r}", "no_header")
    if version != VERSION:
        raise ProtocolError(f"protocol version {version}, this gateway speaks {VERSION}", "version")
    try:
        kind = Datagram(kind)
    except ValueError:
        raise ProtocolError(f"unknown datagram type {kind}", "type") from None
    try:
        msg = decode(data[HEADER.size:], BODY[kind])
    except DecodeError as exc:
        raise ProtocolError(f"{kind.name} body: {exc}", "body") from None
    return Decoded(kind, seq, msg)


def newer(seq: int, last: int) -> bool:
    """``seq`` comes after ``last`` in uint32 serial-number arithmetic (RFC 1982): up to 2^31 ahead."""
    return 0 < (seq - last) % SEQ_MOD < SEQ_MOD // 2


class SequenceCheck:
    """A receiver's view of one sender's sequence numbers: ``take(seq)`` says whether to act on the datagram.
    Late, duplicated or replayed datagrams are refused; after ``RESYNC_AFTER`` refusals in a row the next one is
    taken as a new base (``restarted`` is then True until the next ``take``)."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.refused_in_row = 0
        self.lost = 0  # sequence numbers skipped by the sender's datagrams that were taken
        self.restarted = False

    def take(self, seq: int) -> bool:
        self.restarted = False
        if self.last is not None and not newer(seq, self.last):
            self.refused_in_row += 1
            if self.refused_in_row <= RESYNC_AFTER:
                return False
            self.restarted = True
        elif self.last is not None:
            self.lost += (seq - self.last - 1) % SEQ_MOD
        self.last, self.refused_in_row = seq, 0
        return True
