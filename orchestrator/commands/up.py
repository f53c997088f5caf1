"""`biped up`: start the router (unless one runs) and a robot's services in the background."""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestrator.params import add_params_argument, params_from_args, service_env
from orchestrator.stack import DEFAULT_STACK, PLANTS, SERVICES, LocalStack, available_services, default_run_dir
from services.runtime.config import RuntimeConfig


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    parser.add_argument("--plant", choices=sorted(PLANTS), default="sim", help="which plant: the simulation or the real-robot gateway")
    parser.add_argument("--services", nargs="+", choices=sorted(SERVICES), help="services to start (default: all available)")
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default=None)
    parser.add_argument("--run-dir", default=None, help="logs and pid files (default BIPED_RUN_DIR or runs/local)")
    add_params_argument(parser)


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
    stack = LocalStack(config, services, run_dir, extra_env)
    stack.start()
    print(f"up: robot {config.robot}: {', '.join(services)} (logs in {run_dir / config.robot})")
    return 0
