"""`biped demo`: the main job. Runs campaigns/quick.toml (open loop vs analytic over an impulse range that
covers both J50s, on the service processes), records a few pushes near the middle of that range, and renders the
one where open loop fell and analytic did not (or the nearest such pair) side by side as ``replay.gif``.
Prints where the figure, the report and the replay are.

Each run writes a fresh folder, ``runs/demo/<date>-<time>`` (or ``--out``); ``--resume`` continues the latest
one (or ``--out``) after an interruption.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

QUICK = Path(__file__).resolve().parents[2] / "campaigns" / "quick.toml"
DEMO_RUNS = Path("runs") / "demo"
RECORDED = 4  # pushes recorded per mode: those with impulses nearest the middle of the range
REPLAY = "replay.gif"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=None,
                        help=f"output folder (default: a new {DEMO_RUNS}/<date>-<time>)")
    parser.add_argument("--resume", action="store_true",
                        help=f"continue the demo in --out (default: the latest folder in {DEMO_RUNS})")


def recorded_pushes(c) -> list[int]:
    """The push indices (of repeat 0) whose impulses are nearest the middle of the campaign's range."""
    from orchestrator.campaign import plan

    lo, hi = c.push.impulse.uniform
    first = [p for p in plan(c) if p.mode == c.modes[0] and p.repeat == 0]
    return sorted(p.index for p in sorted(first, key=lambda p: abs(p.impulse - 0.5 * (lo + hi)))[:RECORDED])


def pick_replay(out: Path, indices: list[int]) -> tuple[int, bool] | None:
    """The recorded push to show, and whether it tells the story (open loop fell, analytic did not)."""
    from orchestrator.report.data import read_campaign

    _, pushes = read_campaign(out / "results.sqlite")
    ol, an = (pushes[m].fell_by_key() if m in pushes else {} for m in ("open_loop", "analytic"))
    both = [i for i in indices if (0, i) in ol and (0, i) in an
            and (out / "recordings" / f"open_loop-r0-p{i}.rrd").exists()
            and (out / "recordings" / f"analytic-r0-p{i}.rrd").exists()]
    story = [i for i in both if ol[(0, i)] and not an[(0, i)]]
    return (story[0], True) if story else (both[0], False) if both else None


def main(args: argparse.Namespace) -> int:
    from orchestrator import campaign as campaign_file
    from orchestrator.campaign_cli import run_and_report

    out = args.out
    if args.resume and out is None:
        earlier = sorted(p for p in DEMO_RUNS.glob("*") if (p / "results.sqlite").exists())
        if not earlier:
            print(f"biped demo: --resume: no earlier demo in {DEMO_RUNS}/", file=sys.stderr)
            return 2
        out = earlier[-1]
    if out is None:
        out = DEMO_RUNS / time.strftime("%Y%m%d-%H%M%S")
    c, _ = campaign_file.load(QUICK)
    indices = recorded_pushes(c)
    code = run_and_report(QUICK, out, resume=args.resume, record=set(indices))
    if code:
        return code
    choice = pick_replay(out, indices)
    if choice is None:
        print("replay: none (the recorded pushes were not measured in both modes)")
        return 0
    index, story = choice
    from orchestrator.recording.render import render

    rec = out / "recordings"
    video = render([rec / f"open_loop-r0-p{index}.rrd", rec / f"analytic-r0-p{index}.rrd"], out / REPLAY, fps=20)
    what = "open loop falls, analytic recovers" if story else "no recorded push where only open loop fell"
    print(f"replay: {video['out']} (push {index}: {what})")
    return 0
