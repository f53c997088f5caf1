"""Open-loop gait probes of BipedSim + CPG (pure Python, no messaging); prints JSON.

Modes
=====
=========  ===================================================================
inplace    step in place for --duration s (default 60) on --seeds seeds:
           fall, trunk drift (m) and median per-step foot clearance (m)
forward    footstep x = --step-x (default 0.04 m) for --duration s (default
           20): fall, mean measured step length vs commanded (steady part)
push       per impulse in --impulses (N s) --pushes trials: a +x force of
           impulse / --push-duration at the trunk CoM, at a random time within
           one stride after start-up (stand + ramp + 1 s); fall within 3 s
=========  ===================================================================

Step length is measured at each support exchange as the x distance of the two
foot frames in the heading of the new support foot (its yaw). Trials run in a
process pool of at most 2 workers.

    python -m bench.walk_probe inplace --seeds 10
    python -m bench.walk_probe forward --seeds 10
    python -m bench.walk_probe push --pushes 20

Results of the open-loop gait: docs/experiments/motion.md.
"""

from __future__ import annotations

import argparse
import json
import time
from multiprocessing import Pool

import numpy as np

from plant.sim.biped_sim import BipedSim
from plant.sim.config import SimConfig
from services.motion.cpg import CPG, CPGParams

CLEARANCE_MIN_STEPS = 5


def trial(seed: int, duration: float, step_x: float | None = None, push: tuple[float, float, float] | None = None,
          params: CPGParams = CPGParams(), config: SimConfig = SimConfig()) -> dict:
    """One open-loop trial. push = (t_start, force_x, duration). Returns measurements."""
    cpg, sim = CPG(params), BipedSim(config)
    sim.reset(seed, cpg.step(0.0))
    dt = config.control_dt
    steady = params.stand_time + params.ramp_time
    start = sim.ground_truth().trunk_pos[:2].copy()
    step_lengths, clearances = [], []
    swing_peak, last_index, fall = 0.0, 0, None
    for k in range(int(round(duration / dt))):
        if push is not None and abs(sim.time - push[0]) < 0.5 * dt:
            sim.push(np.array([push[1], 0.0, 0.0]), push[2])
        swing_side = 1 if cpg.support == "left" else 0  # 0 = left leg swings
        footstep = None if step_x is None else (step_x, (0.11 if swing_side == 0 else -0.11), 0.0)
        sim.step(cpg.step(dt, footstep))
        gt = sim.ground_truth()
        swing_peak = max(swing_peak, float(gt.sole_height[swing_side]))
        if cpg.step_index != last_index:
            last_index = cpg.step_index
            if sim.time > steady:
                clearances.append(swing_peak)
                new_support = gt.left_foot if cpg.support == "left" else gt.right_foot
                other = gt.right_foot if cpg.support == "left" else gt.left_foot
                yaw = new_support[3]
                step_lengths.append(float(np.cos(yaw) * (new_support[0] - other[0]) + np.sin(yaw) * (new_support[1] - other[1])))
            swing_peak = 0.0
        f = sim.fall()
        if f is not None:
            fall = {"reason": f.reason, "detail": f.detail, "time": round(sim.time, 3)}
            break
    end = sim.ground_truth().trunk_pos[:2]
    out = {"seed": seed, "fell": fall is not None, "fall": fall, "time": round(sim.time, 3),
           "drift_m": round(float(np.linalg.norm(end - start)), 4),
           "drift_xy_m": [round(float(v), 4) for v in end - start]}
    if len(clearances) >= CLEARANCE_MIN_STEPS:
        out["clearance_median_m"] = round(float(np.median(clearances)), 4)
        out["clearance_min_m"] = round(float(np.min(clearances)), 4)
    if step_x is not None and step_lengths:
        out["step_length_mean_m"] = round(float(np.mean(step_lengths)), 4)
        out["steps_measured"] = len(step_lengths)
    return out


def _trial_star(args):
    return trial(*args)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("inplace", "forward", "push"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--step-x", type=float, default=0.04)
    ap.add_argument("--impulses", type=float, nargs="+", default=[0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0])
    ap.add_argument("--pushes", type=int, default=20)
    ap.add_argument("--push-duration", type=float, default=0.1)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    params = CPGParams()
    t0 = time.time()
    if args.mode in ("inplace", "forward"):
        duration = args.duration or (60.0 if args.mode == "inplace" else 20.0)
        step_x = None if args.mode == "inplace" else args.step_x
        jobs = [(s, duration, step_x) for s in range(args.seeds)]
    else:
        rng = np.random.default_rng(12345)
        stride = 2.0 / params.step_freq
        t_push0 = params.stand_time + params.ramp_time + 1.0
        jobs = []
        for imp in args.impulses:
            for i in range(args.pushes):
                t_push = round((t_push0 + rng.uniform(0.0, stride)) / 0.01) * 0.01
                jobs.append((1000 + i, t_push + 3.0, None, (t_push, imp / args.push_duration, args.push_duration)))
    with Pool(min(args.workers, 2)) as pool:
        results = pool.map(_trial_star, jobs)
    report: dict = {"mode": args.mode, "wall_s": round(time.time() - t0, 1)}
    if args.mode == "push":
        table = {}
        for imp in args.impulses:
            rs = [r for r, j in zip(results, jobs) if abs(j[3][1] * j[3][2] - imp) < 1e-9]
            table[imp] = sum(r["fell"] for r in rs) / len(rs)
        survived = [i for i, fr in table.items() if fr <= 0.1]
        falls = [i for i, fr in table.items() if fr >= 0.9]
        report.update({"fall_rate_by_impulse_Ns": table,
                       "largest_survived_90pct_Ns": max(survived) if survived else None,
                       "smallest_fall_90pct_Ns": min(falls) if falls else None})
    else:
        report.update({"falls": sum(r["fell"] for r in results), "trials": len(results), "results": results})
        if args.mode == "forward":
            lengths = [r["step_length_mean_m"] for r in results if "step_length_mean_m" in r]
            report["commanded_step_x_m"] = args.step_x
            report["measured_step_x_mean_m"] = round(float(np.mean(lengths)), 4) if lengths else None
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
