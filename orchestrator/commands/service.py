"""`biped service NAME`: run one service in the foreground (what docker-compose calls).

Configuration from the environment (services/runtime/config.py): BIPED_ZENOH_CONNECT,
BIPED_ROBOT, BIPED_TIMING, BIPED_LEASE_MS, BIPED_PLANT (sim | gateway: which plant `plant` is);
its parameters from its section of BIPED_PARAMS (services/runtime/params.py).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

import zenoh

from orchestrator.stack import PLANTS, SERVICES
from plant.gateway.core import GatewaySettingsError
from services.runtime.config import RuntimeConfig
from services.learning.store import ModelStoreError
from services.runtime.params import ParamsError
from services.runtime.security import CredentialsError, one_line


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(SERVICES), help="service to run")
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default=None,
                        help="lockstep (the plant waits for each tick's targets) or realtime (default BIPED_TIMING or lockstep)")


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {args.name} %(levelname)s %(message)s")
    config = RuntimeConfig.from_env(robot=args.robot, timing=args.timing)
    module = PLANTS[os.environ.get("BIPED_PLANT", "sim")] if args.name == "plant" else SERVICES[args.name]
    try:
        importlib.import_module(module).serve(config)
    except (ParamsError, ModelStoreError, CredentialsError, GatewaySettingsError) as exc:
        print(f"biped service {args.name}: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:
        print(f"biped service {args.name}: cannot open a session to {', '.join(config.endpoints)} "
              f"(is a router up, are the credentials right?): {one_line(exc)}", file=sys.stderr)
        return 2
    return 0
