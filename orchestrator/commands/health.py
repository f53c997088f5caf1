"""`biped health NAME`: whether one service of a robot is healthy (services/runtime/health.py: it answers
its health and is not stalled); exit 0, or one line and exit 1. Containers run the same check as
``python -m services.runtime.health NAME``, which starts faster."""

from __future__ import annotations

import argparse

from orchestrator.arguments import positive_float
from orchestrator.stack import SERVICES
from services.runtime.config import RuntimeConfig
from services.runtime.health import check


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(SERVICES), help="service to check")
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    parser.add_argument("--timeout", type=positive_float, default=2.0,
                        help="s to wait for the answer (default %(default)s)")


def main(args: argparse.Namespace) -> int:
    healthy, line = check(args.name, RuntimeConfig.from_env(robot=args.robot), args.timeout)
    print(line)
    return 0 if healthy else 1
