"""`biped reset`: see orchestrator/operate.py."""

from __future__ import annotations

import argparse

from orchestrator.operate import configure_reset as configure, run

__all__ = ["configure", "main"]


def main(args: argparse.Namespace) -> int:
    return run(args, "reset")
