"""`biped campaign run|report|validate`: push campaigns and their figures."""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
import time
from pathlib import Path

from orchestrator import campaign as campaign_file
from orchestrator.arguments import positive_int
from orchestrator.results import DB_NAME, ResultStore, ResultStoreError, verify

RUNS = Path("runs")  # the default output folders: runs/<campaign name>


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    run = sub.add_parser("run", help="run a campaign file, then write its report")
    run.add_argument("file", type=Path, help="campaign file (TOML), e.g. campaigns/quick.toml")
    run.add_argument("--out", type=Path, help="output folder (default runs/<name>)")
    run.add_argument("--workers", type=positive_int, help="parallel stacks (default: the file's)")
    run.add_argument("--resume", action="store_true", help="continue the campaign stored in --out")
    run.add_argument("--modes", nargs="+", metavar="MODE",
                     help="run only these of the file's modes now (the others can follow with --resume)")
    run.add_argument("--in-process", action="store_true",
                     help="run the stacks in process (no bus): the same protocol and outcomes, faster")
    run.add_argument("--attach", metavar="R0[,R1...]", type=lambda text: [r.strip() for r in text.split(",") if r.strip()],
                     help="run on the stacks of these robots that are already up (compose, `biped up`, a gateway, "
                          "other hosts), in their own timing, one worker each; default: start local stacks")
    run.add_argument("--record", metavar="P0[,P1...]", type=_push_indices,
                     help="record these pushes (indices in the file's plan, 0 = first) of every mode and run as "
                          "Rerun .rrd files in <out>/recordings (`biped replay` renders them); not with --in-process")
    rep = sub.add_parser("report", help="write the figure(s) and report.md of a campaign folder")
    rep.add_argument("dir", type=Path, help="campaign output folder (holds results.sqlite)")
    rep.add_argument("--json", action="store_true",
                     help="also print the summary (per mode J50, falls, walking falls, per-step profile ...) as JSON")
    cmp = sub.add_parser("compare", help="one campaign run on two stacks: fall rates per mode side by side")
    cmp.add_argument("first", type=Path, help="a campaign folder (e.g. on the simulated plant)")
    cmp.add_argument("second", type=Path, help="a folder of the same campaign file (e.g. through the robot gateway)")
    cmp.add_argument("--json", action="store_true", help="print the comparison as JSON")
    val = sub.add_parser("validate", help="check a campaign file, start nothing")
    val.add_argument("file", type=Path, help="campaign file (TOML)")


def _push_indices(text: str) -> set[int]:
    try:
        out = {int(v) for v in text.split(",") if v.strip()}
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected push indices such as 0,5,12") from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected push indices >= 0 such as 0,5,12")
    return out


def run_and_report(file: Path, out: Path | None = None, workers: int | None = None, resume: bool = False,
                   modes: list[str] | None = None, in_process: bool = False, attach: list[str] | None = None,
                   record: set[int] | None = None) -> int:
    """`biped campaign run`: check the file and the folder, run the pending pushes, write the report; exit code.
    ``record``: push indices to record (orchestrator.campaign_runner.PushRecordings)."""
    try:
        c, file_hash = campaign_file.load(file)
    except campaign_file.CampaignError as exc:
        print(f"biped campaign: {exc}", file=sys.stderr)
        return 2
    if workers is not None and workers < 1:
        print("biped campaign: --workers: must be >= 1", file=sys.stderr)
        return 2
    if attach is not None and (in_process or workers is not None or not attach):
        print("biped campaign: --attach: give robot names, and neither --in-process nor --workers (one worker "
              "per attached stack)", file=sys.stderr)
        return 2
    if record:
        from orchestrator.recording import ViewerMissing, require_rerun

        if in_process:
            print("biped campaign: --record: recordings are made on the bus; not with --in-process", file=sys.stderr)
            return 2
        if c.train.pushes:
            print("biped campaign: --record: not with [train] pushes (a training push and a measured push share "
                  "their numbers)", file=sys.stderr)
            return 2
        if max(record) >= c.push.count:
            print(f"biped campaign: --record: push {max(record)} is beyond the file's {c.push.count} pushes per run",
                  file=sys.stderr)
            return 2
        try:
            require_rerun()
        except ViewerMissing as exc:
            print(f"biped campaign: --record: {exc}", file=sys.stderr)
            return 2
    unknown = set(modes or ()) - set(c.modes)
    if unknown:
        print(f"biped campaign: --modes: {sorted(unknown)} not in the file's modes {c.modes}", file=sys.stderr)
        return 2
    if out is None:
        out = RUNS / c.name
        if not _inside(out, RUNS) or out.resolve() == RUNS.resolve():
            print(f"biped campaign: {file}: name: {c.name!r} leads outside {RUNS}/ ({out.resolve()})", file=sys.stderr)
            return 2
    if not _inside(out / DB_NAME, out) or not _inside(out / "models", out):
        print(f"biped campaign: {out}: its {DB_NAME} or models/ resolves outside it (a symlink?)", file=sys.stderr)
        return 2
    if (out / DB_NAME).exists() and not resume:
        print(f"biped campaign: {out / DB_NAME} exists: pass --resume to continue it, or another --out", file=sys.stderr)
        return 2
    backend = "in-process" if in_process else "services"
    if attach:  # before anything is written: a stack that cannot measure the campaign as it says leaves no trace
        from orchestrator.campaign_runner import CampaignFailed, survey_attached
        from services.runtime.config import RuntimeConfig

        try:
            backend = survey_attached(c, attach, modes or c.modes, RuntimeConfig.from_env())
        except CampaignFailed as exc:
            print(f"biped campaign: {exc}", file=sys.stderr)
            return 2
    try:
        return _run(c, file, file_hash, out, workers, resume, modes, backend, attach, record)
    except ResultStoreError as exc:
        print(f"biped campaign: {exc}", file=sys.stderr)
        return 2


def _inside(path: Path, folder: Path) -> bool:
    """``path`` resolves (symlinks followed) to ``folder`` or below it."""
    return path.resolve().is_relative_to(folder.resolve())


def discard_cut_short(c: campaign_file.Campaign, store: ResultStore, modes: list[str] | None = None) -> list[str]:
    """On --resume: move every work block (``protocol.blocks``) of ``modes`` (default: all) stored incomplete
    (fewer valid pushes than planned, or any invalid) out of ``pushes`` (ResultStore.discard_run): neither its
    trials nor a learning run's learner can go on identically, so it re-runs from its first push. One line
    per discarded block."""
    from interfaces import LEARNING_MODES
    from orchestrator.protocol import block_parts, blocks

    lines = []
    stored = store.stored()
    planned = [p for p in campaign_file.plan(c) if modes is None or p.mode in modes]
    for block in blocks(planned, c.workers):
        mode, repeat = block.pushes[0].mode, block.pushes[0].repeat
        indexes = {p.index for p in block.pushes}
        kept = [stored[(mode, repeat, i)] for i in indexes if (mode, repeat, i) in stored]
        valid, invalid = sum(kept), len(kept) - sum(kept)
        if not kept or valid == len(indexes):
            continue
        what = "learning run" if mode in LEARNING_MODES else f"block {block.part} of {block_parts(mode, c.workers)}"
        reason = (f"{what} cut short ({valid} of {len(indexes)} pushes valid, {invalid} invalid): it re-runs "
                  "from its first push")
        moved = store.discard_run(mode, repeat, reason, indexes)
        lines.append(f"discarded {mode}/r{repeat}: {moved} stored pushes moved to discarded_pushes, {reason}")
    return lines


def reset_learners(out: Path, runs: set[tuple[str, int]]) -> list[Path]:
    """Delete the saved learner ``<out>/models/<mode>-r<repeat>`` of each learning run that starts from its
    first push (ServiceBackend's BIPED_LEARNING_DIR), only inside ``<out>/models``; the folders deleted."""
    models = (out / "models").resolve()
    gone = []
    for mode, repeat in sorted(runs):
        folder = campaign_file.learner_folder(out / "models", mode, repeat)
        if folder.is_symlink() or not folder.exists():
            continue
        if folder.resolve().parent != models:
            raise ResultStoreError(f"{folder}: resolves outside {models}; not deleted")
        try:
            shutil.rmtree(folder)
        except OSError as exc:
            raise ResultStoreError(f"{folder}: cannot delete the saved learner: {exc.strerror}") from None
        gone.append(folder)
    return gone


def _run(c: campaign_file.Campaign, file: Path, file_hash: str, out: Path, workers: int | None, resume: bool,
         modes: list[str] | None, backend: str, attach: list[str] | None, record: set[int] | None = None) -> int:
    """run_and_report once the arguments are checked; ResultStoreError on a database fault."""
    from orchestrator.report import write_report

    store = ResultStore(out, check=resume)
    try:
        code = _measure(c, store, file, file_hash, out, workers, resume, modes, backend, attach, record)
    finally:
        store.close()
    if code:
        return code
    try:
        summary = write_report(out)
    except OSError as exc:
        print(f"biped campaign: {out}: cannot write the report: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"figure: {summary['figure']}\nreport: {summary['report']}")
    return 0


def _measure(c: campaign_file.Campaign, store: ResultStore, file: Path, file_hash: str, out: Path,
             workers: int | None, resume: bool, modes: list[str] | None, backend: str,
             attach: list[str] | None, record: set[int] | None = None) -> int:
    """Check the stored campaign record, discard learning runs cut short, run the pending pushes; exit code.
    ``backend``: 'services', 'in-process' or the attached stacks' description (stored; compared on --resume)."""
    import msgspec

    from interfaces import LEARNING_MODES
    from orchestrator.campaign_runner import CampaignFailed, PushRecordings, run_campaign
    from orchestrator.params import to_builtins
    from orchestrator.provenance import code_version

    params = to_builtins(c.params)
    stored = store.campaign_record()
    if stored is not None:
        problem = ("another campaign (file hash differs)" if stored[0] != file_hash else
                   "other parameters (the resolved tree differs)" if stored[1] != params else
                   f"a run with the {stored[2]} backend" if stored[2] != backend else None)
        if problem:
            print(f"biped campaign: {out / DB_NAME} holds {problem}; use another --out", file=sys.stderr)
            return 2
    else:
        store.write_campaign(c.name, str(file), file_hash, code_version(), msgspec.to_builtins(c), params, backend)
    # attached stacks run in real time, where no trial is replayed identically: only their missing pushes run
    for line in discard_cut_short(c, store, modes) if resume and not attach else ():
        print(line, flush=True)
    done = store.done()
    pending = [p for p in campaign_file.plan(c) if (p.mode, p.repeat, p.index) not in done
               and (modes is None or p.mode in modes)]
    reset_learners(out, {(p.mode, p.repeat) for p in pending if p.mode in LEARNING_MODES})
    n_workers = len(attach) if attach else workers or c.workers
    runs = {(p.mode, p.repeat) for p in pending if p.mode in LEARNING_MODES}
    first = [f"explore {c.explore.duration:g} s"] * bool(c.explore.duration) + [
        f"learn from {c.train.pushes} training pushes"] * bool(c.train.pushes)
    first_note = f"; {len(runs)} learning runs {' and '.join(first)} first" if runs and first else ""
    print(f"campaign {c.name}: {len(pending)} pushes to run ({len(done)} already stored), {n_workers} workers -> {out}"
          f"{first_note}", flush=True)
    recordings = PushRecordings(c, record, out / "recordings", dict(
        command=f"biped campaign run {file}", campaign=c.name, code_version=store.code_version,
        environment=store.environment_label, params=params)) \
        if record else None
    if pending:
        started = time.monotonic()
        try:
            progress = run_campaign(c, pending, store, out, n_workers, in_process=backend == "in-process", attach=attach,
                                    record=recordings)
        except CampaignFailed as exc:
            print(f"biped campaign: {exc} ({store.counts()[0]} pushes stored in {out}; --resume goes on)",
                  file=sys.stderr)
            return 1
        minutes = (time.monotonic() - started) / 60
        print(f"{progress.done} pushes in {minutes:.1f} min: {progress.done / minutes:.1f} pushes/min "
              f"with {n_workers} workers ({progress.falls} falls, {progress.invalid} invalid)", flush=True)
    if recordings is not None and recordings.written:
        print("recordings: " + " ".join(str(p) for p in sorted(recordings.written)), flush=True)
    return 0


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.action == "validate":
        try:
            c, _ = campaign_file.load(args.file)
        except campaign_file.CampaignError as exc:
            print(f"biped campaign: {exc}", file=sys.stderr)
            return 2
        training = f", {c.train.pushes} training pushes per learning run" if c.train.pushes else ""
        print(f"{args.file}: ok ({len(c.modes)} modes x {c.push.count} pushes{training})")
        return 0
    if args.action == "report":
        from orchestrator.report import write_report

        try:
            verify(args.dir)
        except ResultStoreError as exc:
            print(f"biped campaign: {exc}", file=sys.stderr)
            return 2
        try:
            summary = write_report(args.dir)
        except OSError as exc:
            print(f"biped campaign: {args.dir}: cannot write the report: {exc.strerror or exc}", file=sys.stderr)
            return 2
        print(json.dumps(summary) if args.json else f"figure: {summary['figure']}\nreport: {summary['report']}")
        return 0
    if args.action == "compare":
        from orchestrator.report.compare import CompareError, compare_campaigns, format_comparison

        try:
            comparison = compare_campaigns(args.first, args.second)
        except FileNotFoundError as exc:
            print(f"biped campaign compare: no campaign database {exc.args[0]}", file=sys.stderr)
            return 2
        except CompareError as exc:
            print(f"biped campaign compare: {exc}", file=sys.stderr)
            return 2
        print(json.dumps(comparison) if args.json else format_comparison(comparison))
        return 0
    return run_and_report(args.file, args.out, args.workers, args.resume, args.modes, args.in_process, args.attach,
                          args.record)
