"""A service's parameters: its section of the parameter tree in ``BIPED_PARAMS``.

``BIPED_PARAMS`` holds the JSON of the tree (``orchestrator.params.StackParams``): one object
per section, each a partial or full set of that part's Struct fields; what is missing takes the
default. The orchestrator resolves and stores the full tree and hands it to every service it
starts; `biped up --params` and docker-compose set the same variable. A section or field that
does not exist, or a value outside its range, is a ``ParamsError`` naming it.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from typing import TypeVar

import msgspec

VARIABLE = "BIPED_PARAMS"
#: the sections of the tree, one per part (orchestrator.params.StackParams has one field each)
SECTIONS = ("sim", "cpg", "capture_step", "estimator", "learner")

P = TypeVar("P", bound=msgspec.Struct)


class ParamsError(ValueError):
    """Parameters that cannot be used; the message is one line: where: what."""


def convert(obj: object, cls: type[P], where: str) -> P:
    """``obj`` (builtins) as ``cls``, strictly; ParamsError "where.field: reason" otherwise."""
    try:
        return msgspec.convert(obj, cls)
    except msgspec.ValidationError as exc:
        reason, _, path = str(exc).partition(" - at `$")
        raise ParamsError(f"{where}{path.rstrip('`')}: {reason}") from None


def decode_tree(text: str, where: str = VARIABLE) -> dict:
    """The JSON text of a (partial) tree as a dict whose keys are known sections."""
    try:
        tree = msgspec.json.decode(text or "{}")
    except msgspec.DecodeError as exc:
        raise ParamsError(f"{where}: not JSON: {exc}") from None
    if not isinstance(tree, dict):
        raise ParamsError(f"{where}: expected a JSON object of sections {SECTIONS}")
    unknown = sorted(set(tree) - set(SECTIONS))
    if unknown:
        raise ParamsError(f"{where}: unknown sections {unknown}; known {list(SECTIONS)}")
    return tree


def digest(params: msgspec.Struct) -> str:
    """A short fingerprint (16 hex digits) of a part's resolved parameters; a service reports it in its health
    (``info["params"]``), so that a campaign on a running stack can check the stack runs its parameters."""
    return hashlib.sha256(msgspec.json.encode(params)).hexdigest()[:16]


def section_from_env(section: str, cls: type[P], env: Mapping[str, str] = os.environ) -> P:
    """This service's parameters: section ``section`` of ``$BIPED_PARAMS`` as ``cls`` (defaults if absent)."""
    tree = decode_tree(env.get(VARIABLE, ""))
    return convert(tree.get(section, {}), cls, f"{VARIABLE}: {section}")
