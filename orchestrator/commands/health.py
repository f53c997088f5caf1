"""`biped health NAME`: whether one service of a robot is healthy; a container's healthcheck.

Healthy (exit 0): the service answers its health queryable within ``--timeout`` s and is not
stalled (it handled ticks once but none for ``status.STALLED_AFTER_S`` s). A service that has
not handled a tick yet, e.g. one waiting for its inputs, is healthy: this checks the process
and its bus session, not the whole stack (``biped status`` does). Unhealthy: one line, exit 1.
Logs in as the service's own role when credentials are configured (the ACL lets a service
query its own health and nothing else's).
"""

from __future__ import annotations

import argparse

import zenoh

from orchestrator.commands.status import state_of
from orchestrator.stack import SERVICES, BusClient
from services.runtime.config import RuntimeConfig
from services.runtime.security import CredentialsError, one_line


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(SERVICES), help="service to check")
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    parser.add_argument("--timeout", type=float, default=2.0, help="s to wait for the answer (default %(default)s)")


def main(args: argparse.Namespace) -> int:
    config = RuntimeConfig.from_env(robot=args.robot)
    where = f"{args.name} of {config.robot}"
    try:
        client = BusClient(config, role=args.name)
    except (CredentialsError, zenoh.ZError) as exc:
        print(f"health: {where}: cannot open a session to {', '.join(config.endpoints)}: {one_line(exc)}")
        return 1
    try:
        health = client.health(config.robot, args.name, timeout=args.timeout)
    finally:
        client.close()
    if health is None:
        print(f"health: {where}: no answer within {args.timeout:g} s")
        return 1
    if state_of(health) == "stalled":
        print(f"health: {where}: stalled, no tick handled for {health.since_last_tick_s:.1f} s (last {health.tick})")
        return 1
    print(f"health: {where}: alive, tick {health.tick}, {health.tick_rate:.0f} ticks/s")
    return 0
