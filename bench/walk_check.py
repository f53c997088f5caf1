"""Walking acceptance checks on the in-process stack: survival in place, forward step-size error.

``InProcessStack`` runs exactly the chain the services run. Per mode:

* in place: ``--seeds`` seeds x ``--duration`` s (default 10 x 60 s), survived or
  not, mean step size (m, ground truth) after the start-up;
* forward: for each commanded step size in ``--step-sizes`` (m/step) on
  ``--forward-seeds`` seeds x ``--forward-duration`` s: survival and the
  steady-state step-size error = mean measured sagittal step (ground truth, the
  steps after start-up + 2 s) minus the command.

``--params`` overrides parameters as for every stack (e.g. the start-up robustness
check: ``--params '{"cpg": {"ramp_time": 1.0}}'``). Episodes run in a pool of at most 2
processes. In place it also reports the drift of the feet (survived seeds): over the whole episode (m per
minute) and over its last minute (m). A learning mode's model stays at zero, unless ``--learn``: then it
learns online from zero in every episode, and the last minute's drift is that after ``--duration`` - 60 s
of learning.

    biped bench walk_check --json
    biped bench walk_check --modes analytic,open_loop --params '{"cpg": {"ramp_time": 1.0}}' --step-sizes "" --json
    biped bench walk_check --modes analytic,learned --learn --seeds 4 --duration 180 --step-sizes "" --json
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool

import numpy as np

from orchestrator import gait_metrics
from orchestrator.arguments import comma_separated, finite_float, positive_float, positive_int
from orchestrator.params import StackParams, add_params_argument, params_from_args, to_builtins

def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modes", default="analytic", help="comma-separated modes (default %(default)s)")
    parser.add_argument("--seeds", type=positive_int, default=10, help="in-place seeds 0..N-1")
    parser.add_argument("--duration", type=positive_float, default=60.0, help="in-place episode length, s")
    parser.add_argument("--step-sizes", type=comma_separated(finite_float, allow_empty=True), default="0.03,0.06", help="forward step sizes, m ('' = none)")
    parser.add_argument("--forward-seeds", type=int, default=3, help="seeds of the forward-walking trials")
    parser.add_argument("--forward-duration", type=positive_float, default=20.0,
                        help="plant time of a forward trial, s")
    parser.add_argument("--workers", type=positive_int, default=2, help="processes (at most 2)")
    parser.add_argument("--learn", action="store_true",
                        help="learning modes learn online from zero in every episode (default: a zero model)")
    add_params_argument(parser)


def episode(job: tuple) -> dict:
    mode, step_x, params, seed, duration, learn = job
    from orchestrator.inproc import InProcessStack, bench_stack

    stack = InProcessStack(mode, (step_x, 0.0, 0.0), params) if learn else bench_stack(mode, step_x, params)
    rec = stack.episode(seed, duration)
    tr = rec.truth
    t = np.array([g.t for g in tr]) - tr[0].t
    lf, rf = gait_metrics.feet(tr)
    steps = gait_metrics.steps_of(tr)
    steady = params.cpg.stand_time + params.cpg.ramp_time + 2.0
    lengths = np.array([s[0] for k, s in zip(steps.index, steps.length) if t[k] > steady])
    return {"mode": mode, "step_x": step_x, "seed": seed, "survived": rec.fall is None,
            "drift_m_per_min": round(gait_metrics.drift(lf, rf) / max(t[-1], 1e-9) * 60.0, 4),
            "drift_last_min_m": round(gait_metrics.drift(lf[t >= t[-1] - 60.0], rf[t >= t[-1] - 60.0]), 4),
            "fall_time": None if rec.fall is None else round(float(rec.fall.t - tr[0].t), 2),
            "mean_step": round(float(lengths.mean()), 4) if len(lengths) else None,
            "steps": int(len(lengths))}


def check(modes: list[str], seeds: int = 10, duration: float = 60.0, step_sizes: list[float] = (0.03, 0.06),
          forward_seeds: int = 3, forward_duration: float = 20.0, params: StackParams = StackParams(),
          workers: int = 2, learn: bool = False) -> dict:
    jobs = [(m, 0.0, params, s, duration, learn) for m in modes for s in range(seeds)]
    jobs += [(m, sx, params, s, forward_duration, learn) for m in modes for sx in step_sizes
             for s in range(forward_seeds)]
    t0 = time.monotonic()
    with Pool(max(1, min(workers, 2))) as pool:
        results = pool.map(episode, jobs, chunksize=1)
    out: dict = {"duration_s": duration, "forward_duration_s": forward_duration, "learn": learn}
    for m in modes:
        inplace = [r for r in results[: len(modes) * seeds] if r["mode"] == m]
        res = {"in_place_survived": sum(r["survived"] for r in inplace), "in_place_seeds": len(inplace),
               "in_place_fall_times": [r["fall_time"] for r in inplace if not r["survived"]],
               "in_place_mean_step": round(float(np.mean([r["mean_step"] for r in inplace
                                                          if r["mean_step"] is not None])), 4)
               if any(r["mean_step"] is not None for r in inplace) else None,
               "in_place_drift_m_per_min": [r["drift_m_per_min"] for r in inplace if r["survived"]],
               "in_place_drift_last_min_m": [r["drift_last_min_m"] for r in inplace if r["survived"]],
               "forward": {}}
        for sx in step_sizes:
            fw = [r for r in results[len(modes) * seeds:] if r["mode"] == m and r["step_x"] == sx]
            ok = [r["mean_step"] for r in fw if r["survived"] and r["mean_step"] is not None]
            res["forward"][sx] = {"survived": sum(r["survived"] for r in fw), "seeds": len(fw),
                                  "mean_step": round(float(np.mean(ok)), 4) if ok else None,
                                  "step_error": round(float(np.mean(ok)) - sx, 4) if ok else None,
                                  "per_seed": [r["mean_step"] for r in fw]}
        out[m] = res
    out["wall_time_s"] = round(time.monotonic() - t0, 1)
    out["params"] = to_builtins(params)
    return out


def run(args: argparse.Namespace) -> dict:
    modes = [m.strip() for m in str(args.modes).split(",") if m.strip()]
    return check(modes, args.seeds, args.duration, args.step_sizes, args.forward_seeds, args.forward_duration,
                 params_from_args(args), args.workers, args.learn)


if __name__ == "__main__":
    import json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    configure(parser)
    print(json.dumps(run(parser.parse_args())))
