"""`biped view`: follow a running robot (local `biped up`, docker compose, or a robot behind the gateway) and
stream what it does to the Rerun viewer, or save it as a recording.

Only subscribes (as the bus's read-only ``viewer`` role on a secure router: BIPED_ZENOH_CREDENTIALS with the
viewer's user), so watching never changes what the stack does. Where the data goes: ``--save FILE.rrd``;
``--serve`` (a gRPC server a viewer joins with ``rerun --connect URL``, printed at start); ``--connect URL``
(a viewer that already runs); ``--spawn`` (start the viewer here: needs a display). Runs until Ctrl-C or
``--duration`` s; then prints what it recorded as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh

from orchestrator.arguments import positive_float
from orchestrator.stack import alive_services, endpoint_reachable
from services.runtime.config import RuntimeConfig
from services.runtime.security import CredentialsError, one_line


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--save", type=Path, metavar="FILE.rrd", help="write the recording to this file")
    out.add_argument("--serve", type=int, nargs="?", const=9876, metavar="PORT",
                     help="serve it over gRPC for `rerun --connect` (default port %(const)s)")
    out.add_argument("--connect", metavar="URL", help="stream to a running viewer, e.g. rerun+http://host:9876/proxy")
    out.add_argument("--spawn", action="store_true", help="start the Rerun viewer here (default when a display exists)")
    parser.add_argument("--duration", type=positive_float, default=None,
                        help="stop after this many s of wall time (default: until Ctrl-C)")
    parser.add_argument("--wait", type=positive_float, default=20.0,
                        help="s to wait for the robot's first message before giving up (default %(default)s)")


def main(args: argparse.Namespace) -> int:
    from orchestrator.recording import APPLICATION, ViewerMissing, close_stream, require_rerun

    try:
        rr = require_rerun()
    except ViewerMissing as exc:
        print(f"biped view: {exc}", file=sys.stderr)
        return 2
    spawn = args.spawn or not (args.save or args.serve or args.connect)
    if spawn and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("biped view: no display to start the viewer on: use --save FILE.rrd, --serve or --connect URL",
              file=sys.stderr)
        return 2
    config = RuntimeConfig.from_env(robot=args.robot)
    if not endpoint_reachable(config.endpoints[0]):
        print(f"biped view: no router on {config.endpoints[0]} (start the stack, or set BIPED_ZENOH_CONNECT)",
              file=sys.stderr)
        return 2
    try:
        session = zenoh.open(config.zenoh_config("client", role="viewer"))
    except (CredentialsError, zenoh.ZError) as exc:
        print(f"biped view: cannot log in on {config.endpoints[0]}: {one_line(exc)}", file=sys.stderr)
        return 2
    from orchestrator.recording.bus import BusRecorder
    from orchestrator.recording.writer import Recorder
    from orchestrator.provenance import code_version

    stream = rr.RecordingStream(APPLICATION, recording_id=f"{config.robot}-live-{int(time.time())}")
    if args.save:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        stream.save(str(args.save))
        where = str(args.save)
    elif args.serve is not None:
        where = stream.serve_grpc(grpc_port=args.serve)
        print(f"biped view: serving robot {config.robot}: rerun --connect {where}", file=sys.stderr)
    elif args.connect:
        stream.connect_grpc(args.connect)
        where = args.connect
    else:
        stream.spawn()
        where = "viewer"
    info = dict(command="biped view", robot=config.robot, router=config.endpoints[0], code_version=code_version())
    recorder = Recorder(stream, info)
    bus = BusRecorder(session, config.robot, recorder)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    started = time.monotonic()
    try:
        if not bus.seen.wait(args.wait):
            alive = sorted(alive_services(session, config.robot))
            print(f"biped view: robot {config.robot} sent nothing in {args.wait:g} s (is its plant running on "
                  f"{config.endpoints[0]}? alive there: {', '.join(alive) or 'none of its services'})", file=sys.stderr)
            return 1
        stop.wait(None if args.duration is None else max(0.0, args.duration - (time.monotonic() - started)))
    except KeyboardInterrupt:
        pass
    finally:
        bus.close()
        close_stream(stream)
        session.close()
    print(json.dumps({"robot": config.robot, "to": where, "frames": recorder.ticks, "last_tick": bus.last_tick,
                      "decode_errors": bus.decode_errors, "wall_s": round(time.monotonic() - started, 2)}))
    return 0
