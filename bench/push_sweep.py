"""Push-recovery sweep: survival rate per impulse from behind, one in-process episode per push.

For every impulse J in ``--impulses`` (N s) and every push i < ``--pushes-per-impulse``
the stack (``orchestrator.inproc.InProcessStack``, exactly the chain the services
run) is reset with seed ``--seed + i`` and pushed from behind (+x force J / 0.1 s
at the trunk CoM) at a random time in [``--push-from``, ``--push-from`` + 1) s
(random gait phase; the time comes from a generator seeded with (--seed, i), so
the same i gets the same push time at every J); the push is survived if the robot
has not fallen ``--duration-after`` s later. Episodes run in a pool of at most
``--workers`` (<= 2) processes. ``--params`` overrides parameters as for every stack.

Result::

    {"mode", "per_impulse": {J: survival rate}, "largest_survived_90": largest J
     with rate >= 0.9 such that every smaller J also has rate >= 0.9 (0 if none),
     "smallest_falls_90": smallest J with rate <= 0.1 (None if none),
     "recovery_steps": {J: mean sagittal lengths (m, world x, ground truth) of the
     first 3 steps that start after the push, over the surviving pushes},
     "fall_times": {J: mean time from push to fall, s},
     "survival_by_step_time": {J: {bin: [survived, pushes]}} with the push binned by the
     time since the last StepEvent before it (s; the estimator reports an exchange
     about 0.08 s after the CPG's, so bin "0.0-0.1" is the end of the CPG's step), ...}

    biped bench push_sweep --mode open_loop --json
    biped bench push_sweep --mode analytic --impulses 0.5,1,1.5,2,2.5,3,3.5,4 --json
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool

import numpy as np

from orchestrator import gait_metrics
from orchestrator.arguments import comma_separated, impulse, non_negative_int, positive_float, positive_int
from orchestrator.params import StackParams, add_params_argument, params_from_args, to_builtins
from orchestrator.trial import PushSpec


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", default="analytic", choices=["open_loop", "analytic", "learned", "learned_only"],
                        help="controller mode")
    parser.add_argument("--impulses", type=comma_separated(impulse), default="0.5,1,1.5,2,2.5,3,3.5,4,5",
                        help="comma-separated impulses, N s (default %(default)s)")
    parser.add_argument("--pushes-per-impulse", type=positive_int, default=20, help="pushes (trials) per impulse")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="first episode seed / push-time seed")
    parser.add_argument("--duration-after", type=positive_float, default=3.0, help="s to survive after the push")
    parser.add_argument("--push-from", type=float, default=6.0, help="push time window start, s (1 s wide)")
    parser.add_argument("--step-x", type=float, default=0.0, help="commanded sagittal step size, m")
    parser.add_argument("--workers", type=positive_int, default=2, help="processes (at most 2)")
    add_params_argument(parser)


def push_time(seed: int, i: int, start: float) -> float:
    """Push time of push i, s: uniform in [start, start + 1), reproducible."""
    return start + float(np.random.default_rng([seed, i]).uniform(0.0, 1.0))


def episode(job: tuple) -> dict:
    """One pushed episode -> {"impulse", "survived", "fall_after", "steps_after"}."""
    mode, step_x, params, impulse, seed, at, after = job
    from orchestrator.inproc import bench_stack

    stack = bench_stack(mode, step_x, params)
    rec = stack.episode(seed, at + after, pushes=[PushSpec(impulse, at)])
    tr = rec.truth
    t = np.array([g.t for g in tr]) - tr[0].t
    steps = gait_metrics.steps_of(tr)
    later = [float(s[0]) for k, s in zip(steps.index, steps.length) if t[k] > at]
    exchanges = [ev.t - tr[0].t for ev in rec.steps if ev.t - tr[0].t <= at]
    return {"impulse": impulse, "survived": rec.fall is None,
            "time_in_step": at - exchanges[-1] if exchanges else None,
            "fall_after": None if rec.fall is None else float(rec.fall.t - tr[0].t - at),
            "steps_after": later[:3]}


def sweep(mode: str, impulses: list[float], pushes: int, seed: int = 0, after: float = 3.0,
          push_from: float = 6.0, params: StackParams = StackParams(), step_x: float = 0.0,
          workers: int = 2) -> dict:
    jobs = [(mode, step_x, params, j, seed + i, push_time(seed, i, push_from), after)
            for j in impulses for i in range(pushes)]
    t0 = time.monotonic()
    with Pool(max(1, min(workers, 2))) as pool:
        results = pool.map(episode, jobs, chunksize=1)
    per, rec_steps, fall_times, by_time = {}, {}, {}, {}
    for j in impulses:
        rs = [r for r in results if r["impulse"] == j]
        per[j] = round(sum(r["survived"] for r in rs) / len(rs), 3)
        by_time[j] = step_time_bins(rs)
        ok = [r["steps_after"] for r in rs if r["survived"] and len(r["steps_after"]) == 3]
        rec_steps[j] = [round(float(v), 4) for v in np.mean(ok, axis=0)] if ok else None
        falls = [r["fall_after"] for r in rs if r["fall_after"] is not None]
        fall_times[j] = round(float(np.mean(falls)), 3) if falls else None
    largest = 0.0
    for j in sorted(impulses):
        if per[j] < 0.9:
            break
        largest = j
    smallest_falls = next((j for j in sorted(impulses) if per[j] <= 0.1), None)
    return {"mode": mode, "per_impulse": per, "largest_survived_90": largest,
            "smallest_falls_90": smallest_falls, "recovery_steps": rec_steps, "fall_times": fall_times,
            "survival_by_step_time": by_time,
            "pushes_per_impulse": pushes, "seed": seed, "step_x": step_x,
            "push_window_s": [push_from, push_from + 1.0], "duration_after_s": after,
            "wall_time_s": round(time.monotonic() - t0, 1), "params": to_builtins(params)}


STEP_TIME_BINS = (0.0, 0.1, 0.2, 0.3)  # s, lower edges; the last bin is open


def step_time_bins(results: list[dict]) -> dict[str, list[int]]:
    """{"lo-hi": [survived, pushes]} over the push's time since the last StepEvent (s)."""
    out: dict[str, list[int]] = {}
    for lo, hi in zip(STEP_TIME_BINS, (*STEP_TIME_BINS[1:], None)):
        rs = [r for r in results if r["time_in_step"] is not None and r["time_in_step"] >= lo
              and (hi is None or r["time_in_step"] < hi)]
        out[f"{lo:.1f}-{'' if hi is None else f'{hi:.1f}'}"] = [sum(r["survived"] for r in rs), len(rs)]
    return out


def run(args: argparse.Namespace) -> dict:
    return sweep(args.mode, args.impulses, args.pushes_per_impulse, args.seed, args.duration_after,
                 args.push_from, params_from_args(args), args.step_x, args.workers)


if __name__ == "__main__":
    import json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    configure(parser)
    print(json.dumps(run(parser.parse_args())))
