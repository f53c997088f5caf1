"""`biped up`: start the router (unless one runs) and a robot's services in the background.

``--secure``: the router admits only the stack's users, each limited to its role, and every
service logs in as its own (services/runtime/security.py). The credentials are made fresh
into ``<run dir>/credentials.txt`` (0600) when this starts the router, reused when a router
already runs, or taken from ``--credentials FILE`` / BIPED_ZENOH_CREDENTIALS.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import zenoh

from orchestrator.params import add_params_argument, params_from_args, service_env
from orchestrator.stack import (DEFAULT_STACK, PLANTS, SERVICES, LocalStack, available_services, default_run_dir,
                                endpoint_reachable)
from services.runtime import security
from services.runtime.config import RuntimeConfig


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    parser.add_argument("--plant", choices=sorted(PLANTS), default="sim", help="which plant: the simulation or the real-robot gateway")
    parser.add_argument("--services", nargs="+", choices=sorted(SERVICES), help="services to start (default: all available)")
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default=None,
                        help="lockstep (the plant waits for each tick's targets) or realtime (default BIPED_TIMING or lockstep)")
    parser.add_argument("--run-dir", default=None, help="logs and pid files (default BIPED_RUN_DIR or runs/local)")
    parser.add_argument("--secure", action="store_true", help="authenticated bus with per-role ACL (per-stack credentials)")
    parser.add_argument("--credentials", metavar="FILE", help="credentials file to use (implies --secure)")
    add_params_argument(parser)


def secure_config(config: RuntimeConfig, args: argparse.Namespace, run_dir: Path) -> RuntimeConfig:
    """``config`` with the credentials file of ``--credentials``, or of ``--secure`` (module docstring)."""
    if args.credentials:
        config = dataclasses.replace(config, credentials=Path(args.credentials))
    elif args.secure and config.credentials is None:
        path = security.stack_credentials(run_dir)
        if not endpoint_reachable(config.endpoints[0]):
            security.write_credentials(path)
        elif not path.exists():
            raise security.CredentialsError(f"a router already runs on {config.endpoints[0]} without this stack's "
                                            f"credentials ({path}): give --credentials FILE, or stop it first")
        config = dataclasses.replace(config, credentials=path)
    if config.credentials is not None:
        security.read_credentials(config.credentials)
    return config


def main(args: argparse.Namespace) -> int:
    config = RuntimeConfig.from_env(robot=args.robot, timing=args.timing)
    available = set(available_services())
    services = tuple(args.services or [s for s in DEFAULT_STACK if s in available])
    missing = [s for s in services if s not in available]
    if missing:
        print(f"biped up: not available in this build: {', '.join(missing)}")
        return 2
    extra_env = {"BIPED_PLANT": args.plant}
    if args.params:  # else the services read BIPED_PARAMS of this environment, as `biped service` does
        extra_env.update(service_env(params_from_args(args)))
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir()
    try:
        config = secure_config(config, args, run_dir)
    except security.CredentialsError as exc:
        print(f"biped up: {exc}", file=sys.stderr)
        return 2
    stack = LocalStack(config, services, run_dir, extra_env)
    try:
        stack.start()
    except (security.CredentialsError, zenoh.ZError) as exc:
        stack.stop()
        print(f"biped up: cannot log in on {config.endpoints[0]}: {security.one_line(exc)}", file=sys.stderr)
        return 2
    print(f"up: robot {config.robot}: {', '.join(services)} (logs in {run_dir / config.robot})")
    if config.credentials is not None:
        print(f"up: secure bus; for `biped status` and other clients: export BIPED_ZENOH_CREDENTIALS={config.credentials}")
    return 0
