"""`biped campaign run|report|validate`: push campaigns and their figures."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from orchestrator import campaign as campaign_file
from orchestrator.results import DB_NAME, ResultStore


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    run = sub.add_parser("run", help="run a campaign file, then write its report")
    run.add_argument("file", type=Path)
    run.add_argument("--out", type=Path, help="output folder (default runs/<name>)")
    run.add_argument("--workers", type=int, help="parallel stacks (default: the file's)")
    run.add_argument("--resume", action="store_true", help="continue the campaign stored in --out")
    run.add_argument("--modes", nargs="+", metavar="MODE",
                     help="run only these of the file's modes now (the others can follow with --resume)")
    run.add_argument("--in-process", action="store_true",
                     help="run the stacks in process (no bus): the same protocol and outcomes, faster")
    rep = sub.add_parser("report", help="write the figure(s) and report.md of a campaign folder")
    rep.add_argument("dir", type=Path)
    rep.add_argument("--json", action="store_true",
                     help="also print the summary (per mode J50, falls, walking falls, per-step profile ...) as JSON")
    val = sub.add_parser("validate", help="check a campaign file, start nothing")
    val.add_argument("file", type=Path)


def run_and_report(file: Path, out: Path | None = None, workers: int | None = None, resume: bool = False,
                   modes: list[str] | None = None, in_process: bool = False) -> int:
    import msgspec

    from interfaces import LEARNING_MODES
    from orchestrator.campaign_runner import run_campaign
    from orchestrator.results import code_version
    from orchestrator.params import to_builtins
    from orchestrator.report import write_report

    try:
        c, file_hash = campaign_file.load(file)
    except campaign_file.CampaignError as exc:
        print(f"biped campaign: {exc}", file=sys.stderr)
        return 2
    if workers is not None and workers < 1:
        print("biped campaign: --workers: must be >= 1", file=sys.stderr)
        return 2
    unknown = set(modes or ()) - set(c.modes)
    if unknown:
        print(f"biped campaign: --modes: {sorted(unknown)} not in the file's modes {c.modes}", file=sys.stderr)
        return 2
    out = out or Path("runs") / c.name
    if (out / DB_NAME).exists() and not resume:
        print(f"biped campaign: {out / DB_NAME} exists: pass --resume to continue it, or another --out", file=sys.stderr)
        return 2
    store = ResultStore(out)
    params, backend = to_builtins(c.params), "in-process" if in_process else "services"
    stored = store.campaign_record()
    if stored is not None:
        problem = ("another campaign (file hash differs)" if stored[0] != file_hash else
                   "other parameters (the resolved tree differs)" if stored[1] != params else
                   f"a run with the {stored[2]} backend" if stored[2] != backend else None)
        if problem:
            print(f"biped campaign: {out / DB_NAME} holds {problem}; use another --out", file=sys.stderr)
            store.close()
            return 2
    else:
        store.write_campaign(c.name, str(file), file_hash, code_version(), msgspec.to_builtins(c), params, backend)
    done = store.done()
    pending = [p for p in campaign_file.plan(c) if (p.mode, p.repeat, p.index) not in done
               and (modes is None or p.mode in modes)]
    started_runs = {(m, r) for m, r, _ in done if m in LEARNING_MODES}
    if in_process and any((p.mode, p.repeat) in started_runs for p in pending):
        print(f"biped campaign: {out / DB_NAME} holds a learning run cut short, and --in-process saves no learner to "
              "go on with; run the campaign again into another --out", file=sys.stderr)
        store.close()
        return 2
    n_workers = workers or c.workers
    print(f"campaign {c.name}: {len(pending)} pushes to run ({len(done)} already stored), {n_workers} workers -> {out}",
          flush=True)
    try:
        if pending:
            started = time.monotonic()
            progress = run_campaign(c, pending, store, out, n_workers, in_process=in_process)
            minutes = (time.monotonic() - started) / 60
            print(f"{progress.done} pushes in {minutes:.1f} min: {progress.done / minutes:.1f} pushes/min "
                  f"with {n_workers} workers ({progress.falls} falls, {progress.invalid} invalid)", flush=True)
    finally:
        store.close()
    summary = write_report(out)
    print(f"figure: {summary['figure']}\nreport: {summary['report']}")
    return 0


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.action == "validate":
        try:
            c, _ = campaign_file.load(args.file)
        except campaign_file.CampaignError as exc:
            print(f"biped campaign: {exc}", file=sys.stderr)
            return 2
        print(f"{args.file}: ok ({len(c.modes)} modes x {c.push.count} pushes)")
        return 0
    if args.action == "report":
        from orchestrator.report import write_report

        if not (args.dir / DB_NAME).exists():
            print(f"biped campaign: {args.dir / DB_NAME}: no campaign database", file=sys.stderr)
            return 2
        summary = write_report(args.dir)
        print(json.dumps(summary) if args.json else f"figure: {summary['figure']}\nreport: {summary['report']}")
        return 0
    return run_and_report(args.file, args.out, args.workers, args.resume, args.modes, args.in_process)
