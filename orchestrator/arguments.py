"""What the user of a command line can get wrong: argparse types that refuse meaningless numbers, and
``UsageError`` for a bad argument found later (`biped` prints it as one line and exits with code 2).

Its own module, not orchestrator.cli: `python -m orchestrator.cli` runs that file as ``__main__``, whose
``UsageError`` would not be the one the commands raise.
"""

from __future__ import annotations

import argparse
import math


class UsageError(Exception):
    """A bad argument found when a command runs (a ``--params`` value, say): `biped` prints
    "<command>: <message>" on one line and exits with code 2."""


def _number(text: str, convert, valid, expected: str):
    """``convert(text)`` if that works and is ``valid``, else the argparse error "'<text>': expected <expected>"."""
    try:
        value = convert(text)
    except ValueError:
        value = None
    if value is None or not valid(value):
        raise argparse.ArgumentTypeError(f"{text!r}: expected {expected}")
    return value


def positive_float(text: str) -> float:
    """argparse type of a duration (s), a rate or a factor: a finite number > 0."""
    return _number(text, float, lambda v: math.isfinite(v) and v > 0, "a number > 0")


def positive_int(text: str) -> int:
    """argparse type of a count: a whole number > 0."""
    return _number(text, int, lambda v: v > 0, "a whole number > 0")


def non_negative_int(text: str) -> int:
    """argparse type of a seed (numpy refuses negative ones): a whole number >= 0."""
    return _number(text, int, lambda v: v >= 0, "a whole number >= 0")
