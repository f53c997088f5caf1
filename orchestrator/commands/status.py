"""`biped status`: which services of a robot are alive (liveliness), with their health.

A service that handled ticks but none for ``health.STALLED_AFTER_S`` is shown ``stalled`` (a stack that
stopped stepping: a dead or stuck peer upstream); messages dropped as malformed or rejected
are counted in ``bad`` and listed per key and reason below the table.
"""

from __future__ import annotations

import argparse
import json

import msgspec
import zenoh

from orchestrator.stack import SERVICES, BusClient, endpoint_reachable
from interfaces.robot import CONTROL_DT
from services.runtime.config import RuntimeConfig
from services.runtime.health import state_of
from services.runtime.security import CredentialsError, one_line

def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def main(args: argparse.Namespace) -> int:
    config = RuntimeConfig.from_env(robot=args.robot)
    if not endpoint_reachable(config.endpoints[0]):
        print(f"status: no router on {config.endpoints[0]}")
        return 1
    try:  # as the orchestrator's user when BIPED_ZENOH_CREDENTIALS is set (services/runtime/security.py)
        client = BusClient(config)
    except (CredentialsError, zenoh.ZError) as exc:
        hint = "" if config.secure else " (a secure router needs BIPED_ZENOH_CREDENTIALS)"
        print(f"status: cannot log in on {config.endpoints[0]}: {one_line(exc)}{hint}")
        return 1
    try:
        alive = client.alive(config.robot)
        health = {name: client.health(config.robot, name) for name in sorted(alive)}
    finally:
        client.close()
    if args.json:
        out = {"robot": config.robot, "alive": sorted(alive),
               "stalled": sorted(k for k, v in health.items() if v is not None and state_of(v) == "stalled"),
               "health": {k: (msgspec.to_builtins(v) if v else None) for k, v in health.items()}}
        print(json.dumps(out))
        return 0
    print(f"robot {config.robot} on {config.endpoints[0]}")
    print(f"{'service':<12} {'state':<7} {'tick':>8} {'in':>9} {'out':>9} {'bad':>5} {'p50 ms':>7} {'p99 ms':>7} {'miss':>5} {'uptime s':>9}")
    for name in sorted(set(SERVICES) | alive):
        h = health.get(name)
        if name not in alive:
            print(f"{name:<12} {'down':<7}")
        elif h is None:
            print(f"{name:<12} {'alive':<7} (no health answer)")
        else:
            print(f"{name:<12} {state_of(h):<7} {h.tick:>8} {sum(h.msgs_in.values()):>9} {sum(h.msgs_out.values()):>9} "
                  f"{h.total_decode_errors + h.total_rejected:>5} {h.handler_p50_ms:>7.3f} {h.handler_p99_ms:>7.3f} "
                  f"{h.deadline_misses:>5} {h.uptime:>9.1f}")
    plant = health.get("plant")
    if plant is not None:
        rate = plant.tick_rate
        print(f"plant: {plant.info.get('plant', '?')}, {plant.info.get('state', '?')}, episode "
              f"{plant.info.get('episode', '?')}, {rate:.0f} ticks/s ({rate * CONTROL_DT:.2f}x real time), "
              f"{plant.deadline_misses} deadline misses")
        if plant.info.get("plant") == "gateway":
            i = plant.info
            print(f"gateway: robot {i.get('robot') or 'not seen yet'}, link {i.get('link', '?')}, last datagram "
                  f"{i.get('since_datagram_s') or '-'} s ago, watchdog trips: {i.get('watchdog_trips', '?')}; "
                  f"clamped {i.get('clamped', '?')}, rate-limited {i.get('rate_limited', '?')}, "
                  f"datagrams lost {i.get('datagrams_lost', '?')}, pushes forwarded {i.get('pushes_forwarded', '?')}")
    for name, h in health.items():
        if h is None:
            continue
        if state_of(h) == "stalled":
            print(f"{name}: no tick handled for {h.since_last_tick_s:.1f} s (last {h.tick})")
        for key, n in h.decode_errors.items():
            print(f"{name}: {n} malformed on {key}")
        for key, reasons in h.rejected.items():
            print(f"{name}: rejected on {key}: " + ", ".join(f"{r} {n}" for r, n in sorted(reasons.items())))
        for key, n in h.rejected_out.items():
            print(f"{name}: {n} invalid outputs not published on {key}")
    return 0
