"""`biped bench sim`: real-time factor of the simulator alone and of the service loop.

raw_rtf   BipedSim stepping the standing robot (standing targets) in this process
loop_rtf  a lockstep `biped trial` through the real services (router, plant,
          motion, and the controllers of ``--mode``), walking in place, with the services'
          Zenoh links of ``--links`` (router: two hops per message; peer: one)
Both measured in the same run, so ``loop_over_raw`` compares like with like.
"""

from __future__ import annotations

import argparse
import os
import time

from interfaces import MODES
from orchestrator.arguments import positive_float
from orchestrator.trial import run_trial
from plant.sim.biped_sim import BipedSim, standing_pose
from services.runtime.config import LINKS, RuntimeConfig


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=positive_float, default=20.0, help="simulated time of each measurement, s")
    parser.add_argument("--mode", choices=MODES, default="open_loop", help="controller stack of the loop")
    parser.add_argument("--links", choices=LINKS, default=None,
                        help="Zenoh links of the services (default BIPED_ZENOH_LINKS or router)")


def raw_rtf(seconds: float) -> float:
    sim = BipedSim()
    sim.reset(0)
    q = standing_pose()
    ticks = int(round(seconds / sim.config.control_dt))
    start = time.perf_counter()
    for _ in range(ticks):
        sim.step(q)
    return seconds / (time.perf_counter() - start)


def run(args: argparse.Namespace) -> dict:
    raw = raw_rtf(args.seconds)
    config = RuntimeConfig.from_env(robot=f"trial{os.getpid()}", links=args.links)
    trial = run_trial(args.mode, duration=args.seconds, seed=0, config=config, health=True)
    tick_ms = 10.0 / trial["loop_rtf"]
    handlers = sum(trial["handler_p50_ms"].values())
    return {
        "raw_rtf": round(raw, 2),
        "loop_rtf": trial["loop_rtf"],
        "loop_over_raw": round(trial["loop_rtf"] / raw, 3),
        "mode": args.mode,
        "links": config.links,
        # where a lockstep tick's wall time goes: the handlers run one after the other,
        # the rest is the bus (serialisation, router hops, wake-ups)
        "tick_ms": round(tick_ms, 3),
        "physics_ms": round(10.0 / raw, 3),
        "handler_p50_ms": trial["handler_p50_ms"],
        "bus_and_wakeups_ms": round(tick_ms - handlers, 3),
        "handler_p99_ms": trial["handler_p99_ms"],
        "fell": trial["fell"],
    }
