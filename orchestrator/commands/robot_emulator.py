"""`biped robot-emulator`: the simulated biped behind the robot's UDP protocol (plant/emulator.py).

Start a stack whose plant is the gateway (`biped up --plant gateway`), then this; the controllers
cannot tell it from the real robot. ``--params`` sets the body's simulator parameters (its ``sim``
section), so a variant of the robot can be rehearsed too.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys

from orchestrator.arguments import non_negative_int, positive_float
from orchestrator.params import add_params_argument, params_from_args
from plant.emulator import FirmwareConfig, run
from plant.gateway.core import address


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gateway", default="127.0.0.1:7600", metavar="HOST:PORT",
                        help="the gateway's UDP address (BIPED_GATEWAY_LISTEN of its plant; default %(default)s)")
    parser.add_argument("--listen", default="127.0.0.1:7601", metavar="HOST:PORT",
                        help="the robot's own UDP address (default %(default)s)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the body's noise (default %(default)s)")
    parser.add_argument("--watchdog", type=positive_float, default=FirmwareConfig.watchdog, metavar="S",
                        help="s without JointTargets before the firmware holds by itself (default %(default)s)")
    parser.add_argument("--no-pusher", action="store_true",
                        help="no push device: Push datagrams are counted and ignored, as on most robots")
    parser.add_argument("--no-truth", action="store_true",
                        help="send no GroundTruth (a robot without motion capture: campaigns cannot measure it)")
    parser.add_argument("--duration", type=positive_float, default=None, metavar="S",
                        help="stop after this many s of wall time (default: until Ctrl-C)")
    add_params_argument(parser)


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s robot-emulator %(levelname)s %(message)s")
    try:
        gateway, listen = address(args.gateway), address(args.listen)
    except ValueError as exc:
        print(f"biped robot-emulator: --gateway/--listen: {exc}", file=sys.stderr)
        return 2
    sim = params_from_args(args).sim
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # stop as on Ctrl-C: the counters are printed
    config = FirmwareConfig(watchdog=args.watchdog, pusher=not args.no_pusher, truth=not args.no_truth)
    try:
        firmware = run(gateway, listen, sim, args.seed, config, args.duration)
    except OSError as exc:
        print(f"biped robot-emulator: cannot use udp {args.listen}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(json.dumps({"ticks": firmware.plant.tick, "episode": firmware.plant.episode,
                      "counts": dict(firmware.counts)}))
    return 0
