"""LWPR model files: MessagePack (msgspec) with a format name, a version and a CRC-32 of the payload.

For models after Vijayakumar, D'Souza and Schaal, "Incremental online learning in high
dimensions", Neural Computation 17 (2005). ``write`` replaces the file atomically (temp file in
the same directory + ``os.replace``); ``read`` raises ``LWPRFileError`` naming the file and the
problem. The payload holds the model's settings and, per output, every field quantity as
little-endian float64 bytes (field axis first).
"""

from __future__ import annotations

import os
import tempfile
import zlib
from collections.abc import Callable
from typing import TypeVar

import msgspec

FORMAT_NAME = "biped-lwpr"
FORMAT_VERSION = 1

Built = TypeVar("Built")


class LWPRFileError(Exception):
    """A model file is missing, truncated, corrupt, foreign or of an unsupported version."""


class FileSub(msgspec.Struct):
    """The fields of one output: count, pruned count and each quantity of ``FIELD_NAMES``."""

    n_rf: int
    n_pruned: int
    fields: dict[str, bytes]


class FilePayload(msgspec.Struct):
    """A whole model: sizes, settings and the fields of each output."""

    n_in: int
    n_out: int
    n_data: int
    params: dict[str, float]  # the LWPRParams fields, in their order, all as floats
    init_D: list[float]  # n_in x n_in, row-major
    init_M: list[float]  # ditto
    norm_in: list[float]
    norm_out: list[float]
    subs: list[FileSub]


class _FileEnvelope(msgspec.Struct):
    format: str
    version: int
    crc32: int
    payload: bytes


def write(path, payload: FilePayload) -> None:
    """Write ``payload`` to ``path`` atomically."""
    body = msgspec.msgpack.encode(payload)
    data = msgspec.msgpack.encode(_FileEnvelope(FORMAT_NAME, FORMAT_VERSION, zlib.crc32(body), body))
    path = os.fspath(path)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), prefix=".lwpr-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read(path, build: Callable[[FilePayload], Built]) -> Built:
    """``build(payload)`` of the file at ``path``; any problem, including a ``ValueError``,
    ``KeyError`` or ``TypeError`` of ``build`` (content that does not fit), is an ``LWPRFileError``."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise LWPRFileError(f"{path}: cannot read LWPR model file ({exc.strerror})") from exc
    try:
        env = msgspec.msgpack.decode(data, type=_FileEnvelope)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise LWPRFileError(f"{path}: not an LWPR model file or truncated ({exc})") from exc
    if env.format != FORMAT_NAME:
        raise LWPRFileError(f"{path}: foreign file format {env.format!r}, expected {FORMAT_NAME!r}")
    if env.version != FORMAT_VERSION:
        raise LWPRFileError(f"{path}: unsupported {FORMAT_NAME} version {env.version} (supported: {FORMAT_VERSION})")
    if zlib.crc32(env.payload) != env.crc32:
        raise LWPRFileError(f"{path}: corrupt LWPR model file (checksum mismatch)")
    try:
        return build(msgspec.msgpack.decode(env.payload, type=FilePayload))
    except (msgspec.DecodeError, msgspec.ValidationError, ValueError, KeyError, TypeError) as exc:
        raise LWPRFileError(f"{path}: inconsistent LWPR model content ({exc})") from exc
