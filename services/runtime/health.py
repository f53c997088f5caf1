"""Whether one service is healthy, over its health queryable; a container's healthcheck.

``python -m services.runtime.health NAME [--timeout S]`` (what docker-compose runs; `biped health NAME`
is the same check behind the full command line) exits 0 if service NAME of ``BIPED_ROBOT`` answers
within the timeout (default 2 s) and is not stalled, else prints one line and exits 1.

Stalled: the service handled ticks once but none for ``STALLED_AFTER_S`` wall seconds (a dead or
stuck peer upstream). A service that has not handled a tick yet, e.g. one waiting for its inputs,
is healthy: this checks the process and its bus session, not the whole stack (`biped status` does).
The session logs in as the service's own role when credentials are configured (its role may query
its own health and nothing else's). Kept light (no command-line parser, no orchestrator), as a
healthcheck runs every few seconds in every container.
"""

from __future__ import annotations

import sys

import zenoh

from interfaces import DecodeError, ServiceHealth, decode, keys
from services.runtime.config import RuntimeConfig
from services.runtime.security import CredentialsError, one_line

STALLED_AFTER_S = 2.0  # wall seconds without a handled tick


def state_of(h: ServiceHealth) -> str:
    """'stalled' if the service handled ticks once but none for STALLED_AFTER_S, else 'alive'."""
    return "stalled" if h.since_last_tick_s > STALLED_AFTER_S else "alive"


def ask(session: zenoh.Session, robot: str, service: str, timeout: float = 1.0) -> ServiceHealth | None:
    """The health a service answers, or None (no answer within ``timeout`` s, or not a ServiceHealth)."""
    for reply in session.get(keys.health(robot, service), timeout=timeout):
        if reply.ok is None:
            continue
        try:
            return decode(reply.ok.payload.to_bytes(), ServiceHealth)
        except DecodeError:
            return None
    return None


def check(name: str, config: RuntimeConfig, timeout: float = 2.0) -> tuple[bool, str]:
    """(healthy, one line saying why) for service ``name`` of ``config.robot`` (module docstring)."""
    where = f"{name} of {config.robot}"
    try:
        session = zenoh.open(config.zenoh_config("client", role=name))
    except (CredentialsError, zenoh.ZError) as exc:
        return False, f"health: {where}: cannot open a session to {', '.join(config.endpoints)}: {one_line(exc)}"
    try:
        health = ask(session, config.robot, name, timeout)
    finally:
        session.close()
    if health is None:
        return False, f"health: {where}: no answer within {timeout:g} s"
    if state_of(health) == "stalled":
        return False, f"health: {where}: stalled, no tick handled for {health.since_last_tick_s:.1f} s (last {health.tick})"
    return True, f"health: {where}: alive, tick {health.tick}, {health.tick_rate:.0f} ticks/s"


def main(argv: list[str]) -> int:
    if not argv or argv[0].startswith("-") or len(argv) not in (1, 3) or (len(argv) == 3 and argv[1] != "--timeout"):
        print("usage: python -m services.runtime.health NAME [--timeout S]", file=sys.stderr)
        return 2
    try:
        timeout = float(argv[2]) if len(argv) == 3 else 2.0
        config = RuntimeConfig.from_env()
    except ValueError as exc:
        print(f"health: {exc}", file=sys.stderr)
        return 2
    healthy, line = check(argv[0], config, timeout)
    print(line)
    return 0 if healthy else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
