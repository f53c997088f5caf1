"""Chaos: a small campaign on service processes while each process of worker 0's stack (by default the
learned mode's: estimation, analytic, learning, motion, plant) and the router is killed (SIGKILL) and
stopped (SIGSTOP for ``--stop-s`` s, then SIGCONT) in turn.

One fault at a time, each after a valid push has been stored since the last one (the stack is back
and measuring). The campaign runs on its own router on a free 127.0.0.1 port, in a temporary folder.
Result::

    {"planned", "stored_valid", "stored_invalid", "invalid_reasons": {reason (pids as N): count},
     "duplicates" (must be 0), "lost" (must be 0), "faults": [{"target", "signal", "detected_s",
     "reason"}], "longest_detection_s", "skipped" (faults not applied: the campaign ended first),
     "wall_s", "error" (the campaign's one-line failure, or None)}

``detected_s``: from the signal to the first StackFailure logged by a worker (s).

    biped bench chaos --json                    # every process of a learned stack x (kill, stop); 36 pushes
    biped bench chaos --mode open_loop --faults kill --targets motion --pushes 4 --json   # the smallest setting
"""

from __future__ import annotations

import argparse
import collections
import logging
import os
import re
import signal
import socket
import sqlite3
import tempfile
import threading
import time
from pathlib import Path

from interfaces import MODES, mode_services
from orchestrator.arguments import positive_float, positive_int

SIGNALS = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP}
CAMPAIGN = """
name = "chaos"
modes = ["{mode}"]
seed = 5
workers = {workers}
[walk]
startup = 5.5
[push]
count = {pushes}
impulse = {{ values = [0.5, 0.6] }}
window = 1.5
settle = 2.0
jitter = 0.4
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=MODES, default="learned", help="controller mode of the campaign "
                        "(default %(default)s: all five services)")
    parser.add_argument("--pushes", type=positive_int, default=36, help="planned pushes (default %(default)s)")
    parser.add_argument("--workers", type=positive_int, default=1, help="parallel stacks; faults hit worker 0's")
    parser.add_argument("--targets", default="all", help="comma-separated: services of the mode and/or router "
                        "(default %(default)s: every service of the mode, then the router)")
    parser.add_argument("--faults", default="kill,stop", help="comma-separated: kill (SIGKILL), stop (SIGSTOP)")
    parser.add_argument("--stop-s", type=positive_float, default=3.0, help="s between SIGSTOP and SIGCONT")
    parser.add_argument("--timeout", type=positive_float, default=600.0, help="s for the whole run")


class _Detections(logging.Handler):
    """Collects the workers' 'X: detected ...' warnings (orchestrator.campaign_runner): (unix time s, reason)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.seen: list[tuple[float, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        m = re.match(r"(.*): detected (?:[0-9.]+ s after the last event|at start-up)$", record.getMessage())
        if m:
            self.seen.append((record.created, m[1]))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _count(out: Path) -> int:
    """Valid pushes stored so far."""
    try:
        con = sqlite3.connect(out / "results.sqlite", timeout=5)
        try:
            return con.execute("SELECT count(*) FROM pushes WHERE valid").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def _pid(path: Path) -> int | None:
    try:
        pid = int(path.read_text())
        os.kill(pid, 0)
        return pid
    except (OSError, ValueError):
        return None


def run(args: argparse.Namespace) -> dict:
    from orchestrator import campaign as campaign_file
    from orchestrator.campaign_runner import run_campaign
    from orchestrator.results import ResultStore
    from services.runtime.config import RuntimeConfig

    every = [*mode_services(args.mode), "router"]
    targets = every if args.targets == "all" else [t for t in args.targets.split(",") if t]
    if set(targets) - set(every):
        raise SystemExit(f"biped bench chaos: --targets: {sorted(set(targets) - set(every))} not in {every}")
    faults = [(t, f) for f in args.faults.split(",") if f for t in targets]
    unknown = {f for _, f in faults} - set(SIGNALS)
    if unknown:
        raise SystemExit(f"biped bench chaos: --faults: unknown {sorted(unknown)}; known: {sorted(SIGNALS)}")
    tmp = Path(tempfile.mkdtemp(prefix="biped-chaos-"))
    path, out = tmp / "chaos.toml", tmp / "out"
    path.write_text(CAMPAIGN.format(mode=args.mode, workers=args.workers, pushes=args.pushes))
    c, _ = campaign_file.load(path)
    planned = campaign_file.plan(c)
    config = RuntimeConfig(endpoints=(f"tcp/127.0.0.1:{_free_port()}",))
    store = ResultStore(out)
    handler = _Detections()
    logging.getLogger("biped.campaign").addHandler(handler)
    outcome: dict = {"error": None}

    def campaign() -> None:
        try:
            run_campaign(c, planned, store, out, args.workers, config)
        except Exception as exc:  # CampaignFailed, or whatever ends the run: reported in the JSON
            outcome["error"] = str(exc)

    started = time.monotonic()
    runner = threading.Thread(target=campaign, daemon=True)
    runner.start()
    applied: list[dict] = []
    stack_dir = out / "logs" / "chaos-w0"
    try:
        for target, fault in faults:
            before = _count(out)
            pid_file = out / "logs" / "router.pid" if target == "router" else stack_dir / f"{target}.pid"
            pid = None
            while runner.is_alive() and time.monotonic() - started < args.timeout:
                pid = _pid(pid_file)
                if pid is not None and _count(out) > before:
                    break
                time.sleep(0.2)
            if pid is None or not runner.is_alive():
                break
            t0 = time.time()
            os.kill(pid, SIGNALS[fault])
            applied.append({"target": target, "signal": SIGNALS[fault].name, "pid": pid, "at": t0})
            if fault == "stop":
                time.sleep(args.stop_s)
                try:
                    os.kill(pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
        runner.join(max(0.0, args.timeout - (time.monotonic() - started)))
    finally:
        logging.getLogger("biped.campaign").removeHandler(handler)
    if runner.is_alive():
        outcome["error"] = outcome["error"] or f"the campaign did not end in {args.timeout:.0f} s"
    for f in applied:
        after = [(t, r) for t, r in handler.seen if t >= f["at"]]
        f["detected_s"] = round(after[0][0] - f.pop("at"), 3) if after else None
        f["reason"] = after[0][1] if after else None
    con = sqlite3.connect(out / "results.sqlite", timeout=5)
    try:
        cols = {r[1] for r in con.execute("PRAGMA table_info(pushes)")}
        reason = "coalesce(p.invalid_reason, t.failure)" if "invalid_reason" in cols else "t.failure"
        rows = con.execute(f"SELECT p.mode, p.repeat, p.push_index, p.valid, {reason} FROM pushes p "
                           "LEFT JOIN trials t ON t.id = p.trial_id").fetchall()
    finally:
        con.close()
        store.close()
    keys = collections.Counter((m, r, i) for m, r, i, _, _ in rows)
    reasons = collections.Counter(re.sub(r"\d+", "N", why or "?") for *_, valid, why in rows if not valid)
    detections = [f["detected_s"] for f in applied if f["detected_s"] is not None]
    return {
        "planned": len(planned), "stored_valid": sum(1 for r in rows if r[3]), "stored_invalid": sum(1 for r in rows if not r[3]),
        "invalid_reasons": dict(reasons), "duplicates": sum(n - 1 for n in keys.values() if n > 1),
        "lost": len({(p.mode, p.repeat, p.index) for p in planned} - set(keys)),
        "faults": applied, "longest_detection_s": max(detections) if detections else None,
        "undetected": sum(1 for f in applied if f["detected_s"] is None),
        "skipped": [f"{t}:{f}" for t, f in faults[len(applied):]], "wall_s": round(time.monotonic() - started, 1),
        "error": outcome["error"], "out": str(out),
    }
