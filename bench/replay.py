"""`biped bench replay`: how fast recordings are made, read and rendered.

Runs one lockstep trial (analytic, walking in place, a push) twice, with and without ``--record``, and times
the recording's read-back and its replay as GIF and MP4 at the same settings as `biped replay`'s defaults.
``record_overhead`` is the recorded trial's wall time over the plain one's (one run each: noisy); the render
rates are frames per wall second and plant seconds per wall second (``*_x_real_time`` > 1: faster than the
trial took in plant time).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from orchestrator.arguments import positive_float, positive_int


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=positive_float, default=10.0, help="plant time of the trial, s")
    parser.add_argument("--panels", type=positive_int, default=2, help="panels side by side (the recording repeated)")
    parser.add_argument("--width", type=int, default=480, help="width of one panel, px")
    parser.add_argument("--fps", type=positive_float, default=25.0, help="video frames per second")


def run(args: argparse.Namespace) -> dict:
    from orchestrator.recording.reader import read_recording
    from orchestrator.recording.render import render
    from orchestrator.trial import PushSpec, run_trial

    folder = Path(tempfile.mkdtemp(prefix="biped-bench-replay-"))
    rec = folder / "trial.rrd"
    push = [PushSpec(2.0, 0.6 * args.duration)]
    plain = run_trial("analytic", args.duration, pushes=push, seed=1, run_dir=folder / "plain")
    recorded = run_trial("analytic", args.duration, pushes=push, seed=1, run_dir=folder / "rec", record=rec)
    t0 = time.perf_counter()
    entities = read_recording(rec)
    read_s = time.perf_counter() - t0
    out = {"plant_s": recorded["sim_time"], "recording_mb": round(rec.stat().st_size / 1e6, 2),
           "entities": len(entities), "read_s": round(read_s, 3),
           "record_overhead": round(recorded["wall_time"] / plain["wall_time"], 3),
           "same_trajectory": recorded["trajectory_hash"] == plain["trajectory_hash"]}
    for kind in ("gif", "mp4"):
        t0 = time.perf_counter()
        video = render([rec] * args.panels, folder / f"replay.{kind}", fps=args.fps, width=args.width)
        took = time.perf_counter() - t0
        out[kind] = {"render_s": round(took, 2), "frames": video["frames"], "size": [video["width"], video["height"]],
                     "frames_per_s": round(video["frames"] / took, 1),
                     "x_real_time": round(recorded["sim_time"] / took, 2),
                     "mb": round((folder / f"replay.{kind}").stat().st_size / 1e6, 2)}
    return out
