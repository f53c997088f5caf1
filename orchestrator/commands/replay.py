"""`biped replay FILE.rrd [FILE.rrd ...] --out OUT.gif|OUT.mp4`: render recordings (of `biped trial --record`,
`biped campaign run --record` or `biped view --save`) headless, side by side on one clock; prints what it
wrote as JSON (frames, size in px, the plant-time span)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from orchestrator.arguments import positive_float


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", type=Path, metavar="FILE.rrd", help="recordings, one panel each")
    parser.add_argument("--out", type=Path, required=True, metavar="OUT", help="video to write: .gif or .mp4")
    parser.add_argument("--fps", type=positive_float, default=25.0,
                        help="video frames per second (default %(default)s)")
    parser.add_argument("--width", type=int, default=480, help="width of one panel, px (default %(default)s)")
    parser.add_argument("--speed", type=positive_float, default=1.0,
                        help="playback speed, x real time (default %(default)s)")
    parser.add_argument("--start", type=float, default=0.0,
                        help="start, s of plant time after each recording's first frame (default %(default)s)")
    parser.add_argument("--end", type=float, default=None, help="end, s of plant time (default: the longest's end)")


def main(args: argparse.Namespace) -> int:
    from orchestrator.recording import ViewerMissing, require_rerun

    try:
        require_rerun()
    except ViewerMissing as exc:
        print(f"biped replay: {exc}", file=sys.stderr)
        return 2
    from orchestrator.recording.reader import RecordingError
    from orchestrator.recording.render import render

    for path in args.recordings:
        if not path.is_file():
            print(f"biped replay: {path}: no such file", file=sys.stderr)
            return 2
    if args.width < 64:
        print(f"biped replay: --width {args.width}: give at least 64 px", file=sys.stderr)
        return 2
    try:
        result = render(args.recordings, args.out, args.fps, args.width, args.speed, args.start, args.end)
    except RecordingError as exc:
        print(f"biped replay: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"biped replay: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0
