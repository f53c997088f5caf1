"""`biped router`: a Zenoh router on BIPED_ZENOH_CONNECT (default tcp/127.0.0.1:7447).

``--join ENDPOINT``: also link to another router (another host's), so that the stacks of both share
one bus (`biped campaign run FILE --attach r0,r1` from either side); not with ``--secure``.

``--secure``: only the users of a credentials file may connect, each limited to its role
(services/runtime/security.py): fresh per-stack credentials in ``<run dir>/credentials.txt``
(mode 0600) unless ``--credentials FILE`` is given. BIPED_ZENOH_CREDENTIALS set: secure too.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import zenoh

from services.runtime import security
from services.runtime.config import RuntimeConfig
from services.runtime.router import run_router


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", help="endpoint to listen on (default: BIPED_ZENOH_CONNECT)")
    parser.add_argument("--join", metavar="ENDPOINT", action="append", default=[],
                        help="link to the router at ENDPOINT (another host's: one bus for both stacks); repeatable; "
                             "not with --secure")
    parser.add_argument("--secure", action="store_true",
                        help="auth + per-role ACL, with fresh per-stack credentials unless BIPED_ZENOH_CREDENTIALS is set")
    parser.add_argument("--credentials", metavar="FILE", help="use this credentials file (implies --secure)")
    parser.add_argument("--run-dir", default=None, help="where --secure writes credentials.txt (default BIPED_RUN_DIR "
                                                        "or runs/local)")


def main(args: argparse.Namespace) -> int:
    config = RuntimeConfig.from_env()
    if args.listen:
        config = dataclasses.replace(config, endpoints=(args.listen,))
    if args.join and (args.secure or args.credentials or config.secure):
        print("biped router: --join links routers without login: the ACL is per role and has no role for a "
              "router, so a secure router cannot be joined yet", file=sys.stderr)
        return 2
    try:
        if args.credentials:
            config = dataclasses.replace(config, credentials=Path(args.credentials))
        elif args.secure and config.credentials is None:
            run_dir = Path(args.run_dir or os.environ.get("BIPED_RUN_DIR", "runs/local"))
            config = dataclasses.replace(config, credentials=security.write_credentials(security.stack_credentials(run_dir)))
        if config.credentials is not None:
            security.read_credentials(config.credentials)
            print(f"biped router: secure, users of {config.credentials} (clients: "
                  f"export BIPED_ZENOH_CREDENTIALS={config.credentials})", flush=True)
        joined = f", joined to {', '.join(args.join)}" if args.join else ""
        print(f"biped router listening on {', '.join(config.endpoints)}{joined}", flush=True)
        run_router(config, tuple(args.join))
    except (security.CredentialsError, zenoh.ZError) as exc:
        print(f"biped router: {security.one_line(exc)}", file=sys.stderr)
        return 2
    return 0
