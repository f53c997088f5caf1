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


def non_negative_float(text: str) -> float:
    """argparse type of a delay, s: a finite number >= 0."""
    return _number(text, float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")


def finite_float(text: str) -> float:
    """argparse type of a signed quantity (a step size, m): a finite number."""
    return _number(text, float, math.isfinite, "a finite number")


def impulse(text: str) -> float:
    """argparse type of a push impulse, N s: a number in [0, 100] (the Push message's range)."""
    return _number(text, float, lambda v: 0.0 <= v <= 100.0, "an impulse in [0, 100] N s")


def comma_separated(item, allow_empty: bool = False):
    """argparse type of a comma-separated list whose values each pass the argparse type ``item``; at least one
    value unless ``allow_empty``."""
    def parse(text: str) -> list:
        values = [item(v.strip()) for v in text.split(",") if v.strip()]
        if not values and not allow_empty:
            raise argparse.ArgumentTypeError(f"{text!r}: expected at least one comma-separated value")
        return values
    return parse
