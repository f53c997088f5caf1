"""`biped down`: stop the services and the router that `biped up` started (and the router's
per-stack credentials that `biped up --secure` made in the run dir)."""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestrator.stack import default_run_dir, stop_pid_file
from services.runtime import security


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", default=None, help="as given to `biped up`")
    parser.add_argument("--keep-router", action="store_true", help="stop the services only")


def main(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir()
    stopped = [p.parent.name + "/" + p.stem for p in sorted(run_dir.glob("*/*.pid")) if stop_pid_file(p)]
    if not args.keep_router and stop_pid_file(run_dir / "router.pid"):
        stopped.append("router")
        security.stack_credentials(run_dir).unlink(missing_ok=True)  # per-stack credentials end with their router
    print(f"down: stopped {', '.join(stopped) if stopped else 'nothing'}")
    return 0
