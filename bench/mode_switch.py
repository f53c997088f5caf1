"""A walk command switched on a robot that is already walking: where it goes (in-process stack).

For every tick n in ``--ticks`` a fresh ``orchestrator.inproc.InProcessStack`` (the chain the services
run, plant seed 0, no Reset: as a stack that `biped up` starts) walks in place under ``--from`` mode; at
tick n the command becomes ``--to`` mode at ``--step-size`` m/step, and the robot walks ``--duration`` s
more (or until it falls). Result per tick: the CoM's x travel after the switch (m, ground truth) and the
fall; "backwards" counts the switches after which the robot went more than 1 m backwards although the
step size asked for forward. Episodes run in a pool of at most ``--workers`` (<= 2) processes.

    biped bench mode_switch --ticks 600,650,700,750,800,850,900,950 --json
    biped bench mode_switch --from analytic --ticks 100,400,700,1000 --json
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool

from interfaces.robot import CONTROL_DT
from orchestrator.arguments import non_negative_int, positive_float, positive_int
from orchestrator.params import add_params_argument, params_from_args, to_builtins

MODES = ["open_loop", "analytic", "learned", "learned_only"]
BACKWARDS_M = 1.0  # m of CoM travel against a forward command that count as running away


def ticks(text: str) -> list[int]:
    """argparse type of ``--ticks``: comma-separated whole numbers >= 0."""
    return [non_negative_int(v.strip()) for v in text.split(",") if v.strip()]


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--from", dest="from_mode", default="open_loop", choices=MODES,
                        help="mode the stack starts in, walking in place (default %(default)s)")
    parser.add_argument("--to", dest="to_mode", default="analytic", choices=MODES,
                        help="mode of the command sent at the switch (default %(default)s)")
    parser.add_argument("--step-size", type=float, default=0.05, help="sagittal step size of that command, m/step")
    parser.add_argument("--ticks", type=ticks, default="100,200,300,400,600,700,800,900",
                        help="comma-separated control ticks of the switch (default %(default)s)")
    parser.add_argument("--duration", type=positive_float, default=20.0, help="s walked after the switch")
    parser.add_argument("--workers", type=positive_int, default=2, help="processes (at most 2)")
    add_params_argument(parser)


def switched(job: tuple) -> dict:
    """One stack switched at tick n -> {"tick", "travel_m", "fell", "fall_tick"}."""
    from_mode, to_mode, step_x, params, n, duration = job
    from orchestrator.inproc import InProcessStack

    stack = InProcessStack(from_mode, params=params)
    x0, end = None, n + round(duration / CONTROL_DT)
    for tick in stack.run():
        truth = tick.truth
        if truth.tick == n:
            stack.set_command(to_mode, (step_x, 0.0, 0.0))
            x0 = truth.com[0]
        if tick.fall is not None or truth.tick >= end:
            break
    return {"tick": n, "travel_m": None if x0 is None else round(truth.com[0] - x0, 3),
            "fell": tick.fall is not None, "fall_tick": tick.fall.tick if tick.fall is not None else None}


def run(args: argparse.Namespace) -> dict:
    params = params_from_args(args)
    t0 = time.monotonic()
    with Pool(max(1, min(args.workers, 2))) as pool:
        results = pool.map(switched, [(args.from_mode, args.to_mode, args.step_size, params, n, args.duration)
                                      for n in args.ticks], chunksize=1)
    backwards = [r["tick"] for r in results if args.step_size > 0 and r["travel_m"] is not None
                 and r["travel_m"] < -BACKWARDS_M]
    return {"from": args.from_mode, "to": args.to_mode, "step_size": args.step_size, "duration_s": args.duration,
            "switches": results, "backwards": backwards, "falls": sum(r["fell"] for r in results),
            "wall_time_s": round(time.monotonic() - t0, 1), "params": to_builtins(params)}
