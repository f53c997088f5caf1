"""`biped demo`: the main job. Runs campaigns/quick.toml (a short push campaign on the service
processes) and prints where its figure and report are."""

from __future__ import annotations

import argparse
from pathlib import Path

QUICK = Path(__file__).resolve().parents[2] / "campaigns" / "quick.toml"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="runs/demo", help="output folder of the campaign")


def main(args: argparse.Namespace) -> int:
    from orchestrator.campaign_cli import run_and_report

    return run_and_report(QUICK, Path(args.out))
