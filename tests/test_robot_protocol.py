"""docs/robot-protocol.md cannot drift from the code: every example datagram in it decodes, with the
project's decoder and with plain msgpack + struct, to the message printed under it, and re-encodes to
the same bytes."""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import msgpack
import msgspec

import interfaces
from plant.gateway.protocol import MAGIC, VERSION, Datagram, pack, unpack

DOC = Path(__file__).resolve().parents[1] / "docs" / "robot-protocol.md"
EXAMPLE = re.compile(r"#### (\w+) \((robot|gateway) -> (robot|gateway), sequence number (\d+), (\d+) bytes\)\s*"
                     r"```hex\n(.*?)```\s*```json\n(.*?)```", re.S)


def examples() -> list[tuple[str, int, int, bytes, dict]]:
    found = [(name, int(seq), int(size), bytes.fromhex(hexdump), json.loads(body))
             for name, _, _, seq, size, hexdump, body in EXAMPLE.findall(DOC.read_text())]
    assert len(found) == 6, "the protocol document lost its examples"
    return found


def test_every_example_decodes_to_its_message_and_back():
    kinds = set()
    for name, seq, size, data, body in examples():
        kind, got_seq, msg = unpack(data)
        assert type(msg).__name__ == name and got_seq == seq and len(data) == size
        assert msgspec.to_builtins(msg) == body
        assert pack(msg, seq) == data
        kinds.add(kind)
    assert kinds == set(Datagram) - {Datagram.GROUND_TRUTH}


def test_the_examples_read_with_plain_msgpack_as_the_document_says():
    for name, seq, _, data, body in examples():
        magic, version, kind, number = struct.unpack(">2sBBI", data[:8])
        assert (magic, version, number) == (MAGIC, VERSION, seq)
        assert Datagram(kind).name.replace("_", "") == name.upper()
        assert msgpack.unpackb(data[8:]) == body


def test_the_documented_joint_order_and_sizes_are_the_code():
    text = DOC.read_text()
    assert ", ".join(interfaces.robot.JOINT_NAMES) in " ".join(text.split())
    frame = next(e for e in examples() if e[0] == "SensorFrame")
    targets = next(e for e in examples() if e[0] == "JointTargets")
    assert f"a SensorFrame with float 64 is {frame[2]} bytes, JointTargets {targets[2]}" in text
