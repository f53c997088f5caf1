"""`biped bench stall`: walking in place through controller stalls, the plant holding the last targets or
playing their preview.

A stalled controller (a CPU hiccup of the machine, a slow container exec) leaves a realtime plant
without fresh JointTargets for several ticks. This bench makes such stalls on the in-process stack
(``InProcessStack``, the chain the services run), deterministically: per seed, ``--mode`` walks in place
for ``--duration`` s; from 1 s after the start-up ramp, every ``--every`` s (+- 0.5 s, seeded, so the
stalls hit every gait phase) the plant gets no fresh targets for N ticks, for each N of ``--stalls``.
The controllers run on during a stall (they see every SensorFrame, as the services catch up on their
queue), only their targets do not reach the plant. Per policy:

hold     the plant steps with the last targets it got (a realtime plant without a preview)
preview  it plays their preview (plant.shell.targets_at: the CPG run on with that tick's inputs held,
         ``PREVIEW_ROWS`` rows ``PREVIEW_EVERY`` ticks apart, services/motion/service.py)

Result per policy and N: falls of the seeds and their times (s after the start). Episodes run in a pool
of at most 2 processes.

    biped bench stall --json
    biped bench stall --stalls 10,20 --seeds 8 --json
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool

import numpy as np

from interfaces import PreviewedTargets
from interfaces.robot import CONTROL_DT
from orchestrator.arguments import comma_separated, positive_float, positive_int
from orchestrator.params import StackParams, add_params_argument, params_from_args, to_builtins

POLICIES = ("hold", "preview")
JITTER_S = 0.5  # s of seeded jitter on the time between stalls


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", default="analytic", help="controller mode (default %(default)s)")
    parser.add_argument("--stalls", type=comma_separated(positive_int), default="5,10,15,20,30", help="stall lengths, ticks (default %(default)s)")
    parser.add_argument("--seeds", type=positive_int, default=4, help="seeds 0..N-1 (default %(default)s)")
    parser.add_argument("--duration", type=positive_float, default=40.0, help="episode length, s (default %(default)s)")
    parser.add_argument("--every", type=positive_float, default=2.0, help="s between stalls (default %(default)s)")
    parser.add_argument("--workers", type=positive_int, default=2, help="processes (at most 2)")
    add_params_argument(parser)


class StalledLink:
    """What the plant steps with when the targets of the ticks in ``stalled`` never reach it: the last ones
    that did (``hold``), or their preview (``preview``)."""

    def __init__(self, stalled: set[int], policy: str) -> None:
        self.stalled, self.policy = stalled, policy
        self.fresh: PreviewedTargets | None = None
        self.stalled_ticks = 0

    def __call__(self, targets: PreviewedTargets) -> np.ndarray:
        from plant.shell import targets_at

        if targets.tick not in self.stalled or self.fresh is None:
            self.fresh = targets
            return np.asarray(targets.positions)
        self.stalled_ticks += 1
        if self.policy == "preview":
            return targets_at(self.fresh, targets.tick)
        return np.asarray(self.fresh.positions)


def stall_ticks(seed: int, first: int, end: int, length: int, every: float) -> set[int]:
    """The ticks without fresh targets: ``length`` ticks every ``every`` s (+- JITTER_S, seeded) from ``first``."""
    rng = np.random.default_rng(seed)
    ticks, start = set(), first
    while start < end:
        ticks.update(range(start, start + length))
        start += int(round((every + rng.uniform(-JITTER_S, JITTER_S)) / CONTROL_DT))
    return ticks


def episode(job: tuple) -> dict:
    mode, params, seed, duration, length, every, policy = job
    from orchestrator.inproc import InProcessStack
    from services.motion.service import PREVIEW_EVERY, PREVIEW_ROWS, MotionNode

    stack = InProcessStack(mode=mode, params=params, learning=False)
    stack.motion = MotionNode(params.cpg, preview_rows=PREVIEW_ROWS, preview_every=PREVIEW_EVERY)
    first = stack.reset(seed)
    end = first.tick + int(round(duration / CONTROL_DT))
    startup = int(round((params.cpg.stand_time + params.cpg.ramp_time + 1.0) / CONTROL_DT))
    link = StalledLink(stall_ticks(seed, first.tick + startup, end, length, every), policy)
    fall_time = None
    for tick in stack.run(applied=link):
        if tick.fall is not None:
            fall_time = round(tick.truth.t - first.t, 2)
            break
        if tick.truth.tick >= end:
            break
    return {"policy": policy, "length": length, "seed": seed, "fall_time": fall_time,
            "stalled_ticks": link.stalled_ticks}


def check(mode: str, lengths: list[int], seeds: int, duration: float, every: float, params: StackParams,
          workers: int = 2) -> dict:
    jobs = [(mode, params, s, duration, n, every, p) for p in POLICIES for n in lengths for s in range(seeds)]
    t0 = time.monotonic()
    with Pool(max(1, min(workers, 2))) as pool:
        results = pool.map(episode, jobs, chunksize=1)
    out: dict = {"mode": mode, "duration_s": duration, "every_s": every, "seeds": seeds}
    for p in POLICIES:
        out[p] = {}
        for n in lengths:
            rs = [r for r in results if r["policy"] == p and r["length"] == n]
            out[p][f"{n} ticks"] = {"falls": sum(r["fall_time"] is not None for r in rs), "of": len(rs),
                                    "fall_times_s": [r["fall_time"] for r in rs if r["fall_time"] is not None],
                                    "stalled_ticks": sum(r["stalled_ticks"] for r in rs)}
    out["wall_time_s"] = round(time.monotonic() - t0, 1)
    out["params"] = to_builtins(params)
    return out


def run(args: argparse.Namespace) -> dict:
    return check(args.mode, args.stalls, args.seeds, args.duration, args.every, params_from_args(args), args.workers)
