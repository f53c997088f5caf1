"""`biped params`: the resolved parameter tree (defaults, a campaign file's tables, --params) as TOML or JSON."""

from __future__ import annotations

import argparse
import json


def configure(parser: argparse.ArgumentParser) -> None:
    from orchestrator.params import add_params_argument

    parser.add_argument("--campaign", default=None, metavar="FILE", help="start from this campaign file's [params]")
    parser.add_argument("--json", action="store_true", help="print JSON instead of TOML")
    add_params_argument(parser)


def _toml(tree: dict, prefix: str = "") -> list[str]:
    """TOML tables of a nested dict of scalars and lists."""
    scalars = [f"{k} = {json.dumps(v)}" for k, v in tree.items() if not isinstance(v, dict)]
    lines = ([f"[{prefix}]"] if prefix and scalars else []) + scalars
    for k, v in tree.items():
        if isinstance(v, dict):
            lines += ([""] if lines else []) + _toml(v, f"{prefix}.{k}" if prefix else k)
    return lines


def main(args: argparse.Namespace) -> int:
    from orchestrator.params import campaign_params, params_from_args, to_builtins

    tree = to_builtins(params_from_args(args, campaign_params(args.campaign)))
    print(json.dumps(tree) if args.json else "\n".join(_toml({"params": tree})))
    return 0
