"""`biped bench estimation`: state-estimation accuracy against the simulator's ground truth.

One open-loop trial, pure Python (BipedSim + CPG stepping in place + Estimator,
no messaging): ``--duration`` s (default 30) on seed ``--seed``, pushed from
behind (+x force at the trunk CoM for ``--push-duration`` s) with the impulses
and times of ``--pushes`` ("N s@t s", comma separated). Metrics are taken after
the CPG's start-up (stand + ramp, ``--settle`` s), until the end or a fall.

Metrics
=======
==========================  ============================================================
key                         meaning
==========================  ============================================================
rmse_pitch_deg, _roll_deg   trunk attitude vs ``trunk_rpy``
rmse_pitch_rate_dps, roll   Euler-angle rates vs truth (from ``trunk_angvel``), deg/s
rmse_com_m                  CoM in the support frame (x, y, z) vs truth: CoM minus the
                            estimated support foot's sole centre, rotated into that
                            foot's heading (flat foot: centre = ankle point + (0, +-0.02,
                            -0.04) in its yaw frame); per-axis in ``rmse_com_xyz_m``
rmse_com_vel_m_s            CoM velocity (x, y, z), same frame; per-axis ``_xyz``
step_size_err_mean_m, _rms  |S_E measured - S_E true| (x, y); true: the new support foot
                            frame at the exchange tick relative to where the old one stood
                            (its last tick on the floor), in that foot's heading
support_agreement           fraction of ticks on which the estimated support foot is in
                            floor contact
support_agreement_single    same, over the single-support ticks only
steps, cpg_steps            support exchanges detected / counted by the CPG (same window)
update_us_median, _p99      cost of ``Estimator.update``, wall clock (us; includes preemption
                            on a loaded machine); ``update_cpu_us_*``: thread CPU time
fixed_updates               ``--updates`` N: a separate loop of N updates on one fixed input
                            (standing pose, upright IMU), after ``FIXED_WARMUP`` untimed ones
fixed_update_us_median,     its cost per update, wall clock (us), median and p99;
_p99, fixed_update_cpu_us_* ``fixed_update_cpu_us_*``: thread CPU time (None with --updates 0)
==========================  ============================================================

    biped bench estimation --json
    biped bench estimation --duration 30 --seed 1 --pushes "1.0@10,1.0@20"
    biped bench estimation --json --duration 10 --updates 10000
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from orchestrator.arguments import non_negative_int, positive_float, positive_int
from plant.sim.biped_sim import BipedSim, standing_pose
from plant.sim.config import SimConfig
from model.robot import sole_geometry
from services.estimation.estimator import Estimator, EstimatorParams
from services.motion.cpg import CPG, CPGParams


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=positive_float, default=30.0, help="trial length, s")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="simulation seed")
    parser.add_argument("--pushes", default="1.0@10,1.0@20", help="'impulse N s@time s,...' ('' = none)")
    parser.add_argument("--push-duration", type=positive_float, default=0.1, help="push duration, s")
    parser.add_argument("--settle", type=float, default=None, help="metrics start, s (default stand + ramp)")
    parser.add_argument("--attitude", choices=("quaternion", "accelerometer"), default="quaternion",
                        help="EstimatorParams.attitude_source")
    parser.add_argument("--updates", type=positive_int, default=2000,
                        help="updates timed on a fixed input (fixed_update_*; 0 = skip)")


def parse_pushes(text: str) -> list[tuple[float, float]]:
    """'1.0@10,1.0@20' -> [(impulse N s, time s), ...]."""
    return [tuple(float(v) for v in item.split("@")) for item in text.split(",") if item.strip()]


def truth_in_support_frame(gt, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth CoM position and velocity in the support frame of foot ``side`` (flat-foot assumption)."""
    centre, _ = sole_geometry()
    foot = gt.left_foot if side == "left" else gt.right_foot
    c, s = math.cos(foot[3]), math.sin(foot[3])
    Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> heading
    offset = centre * (1.0 if side == "left" else np.array([1.0, -1.0, 1.0]))
    sole = foot[:3] + Rt.T @ offset
    return Rt @ (gt.com - sole), Rt @ gt.com_vel


def true_euler_rates(gt) -> tuple[float, float]:
    """(pitch rate, roll rate) in rad/s (project convention) from the world angular velocity and rpy."""
    roll_rh, pitch, yaw = -gt.trunk_rpy[0], gt.trunk_rpy[1], gt.trunk_rpy[2]
    cz, sz, cy, sy, cx, sx = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                              math.cos(roll_rh), math.sin(roll_rh))
    R = (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
         @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))
    w0, w1, w2 = R.T @ gt.trunk_angvel
    return cx * w1 - sx * w2, -(w0 + (sx * w1 + cx * w2) * math.tan(pitch))


def trial(duration: float, seed: int, pushes: list[tuple[float, float]], push_duration: float = 0.1,
          settle: float | None = None, params: EstimatorParams = EstimatorParams()) -> dict:
    """Run one trial and return the metrics (see the module docstring)."""
    cfg, cpg_params = SimConfig(), CPGParams()
    sim, cpg, est = BipedSim(cfg), CPG(cpg_params), Estimator(params)
    sim.reset(seed, cpg.step(0.0))
    dt = cfg.control_dt
    settle = cpg_params.stand_time + cpg_params.ramp_time if settle is None else settle
    pending = sorted(pushes, key=lambda p: p[1])
    err_att, err_rate, err_com, err_vel, err_step = [], [], [], [], []
    stood = [np.zeros(4), np.zeros(4)]  # each foot's pose at its last tick on the floor (x, y, z, yaw)
    agree, agree_single, n_single, steps, cpg_steps, costs = 0, 0, 0, 0, 0, []
    fall = None
    for _ in range(int(round(duration / dt))):
        if pending and sim.time >= pending[0][1] - 0.5 * dt:
            impulse, _ = pending.pop(0)
            sim.push(np.array([impulse / push_duration, 0.0, 0.0]), push_duration)
        index_before = cpg.step_index
        sim.step(cpg.step(dt))
        s = sim.sense()
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        e = est.update(s.joint_pos, s.imu_quat, s.imu_gyro, s.imu_acc, dt)
        costs.append((time.perf_counter_ns() - t0, time.thread_time_ns() - c0))
        f = sim.fall()
        if f is not None:
            fall = {"reason": f.reason, "detail": f.detail, "time": round(sim.time, 2)}
            break
        if sim.time < settle:
            continue
        gt = sim.ground_truth()
        err_att.append([e.pitch - gt.trunk_rpy[1], e.roll - gt.trunk_rpy[0]])
        err_rate.append(np.subtract([e.pitch_rate, e.roll_rate], true_euler_rates(gt)))
        com, vel = truth_in_support_frame(gt, e.support)
        err_com.append(e.com - com)
        err_vel.append(e.com_vel - vel)
        contact = (gt.left_contact, gt.right_contact)
        ok = contact[0 if e.support == "left" else 1]
        agree += ok
        if contact[0] != contact[1]:
            n_single += 1
            agree_single += ok
        cpg_steps += cpg.step_index - index_before
        for foot, pose, on_floor in zip(stood, (gt.left_foot, gt.right_foot), contact):
            if on_floor:
                foot[:] = pose
        if e.step is not None:
            steps += 1
            old, new = (stood[1], gt.left_foot) if e.step.new_support == "left" else (stood[0], gt.right_foot)
            c, sn = math.cos(old[3]), math.sin(old[3])
            dx, dy = new[0] - old[0], new[1] - old[1]
            true_xy = np.array([c * dx + sn * dy, -sn * dx + c * dy])
            err_step.append(float(np.linalg.norm(e.step.step_size[:2] - true_xy)))
    n = len(err_att)

    def rms(a, axis=None):
        return np.sqrt(np.mean(np.square(a), axis=axis))

    costs_us = np.array(costs) / 1e3
    err_com, err_vel = np.array(err_com), np.array(err_vel)
    return {
        "duration_s": duration, "seed": seed, "pushes": [list(p) for p in pushes], "attitude": params.attitude_source,
        "fell": fall is not None, "fall": fall, "ticks_evaluated": n,
        "rmse_pitch_deg": round(float(np.rad2deg(rms(np.array(err_att)[:, 0]))), 3),
        "rmse_roll_deg": round(float(np.rad2deg(rms(np.array(err_att)[:, 1]))), 3),
        "rmse_pitch_rate_dps": round(float(np.rad2deg(rms(np.array(err_rate)[:, 0]))), 2),
        "rmse_roll_rate_dps": round(float(np.rad2deg(rms(np.array(err_rate)[:, 1]))), 2),
        "rmse_com_m": round(float(np.sqrt(np.mean(np.sum(err_com**2, axis=1)))), 4),
        "rmse_com_xyz_m": [round(float(v), 4) for v in rms(err_com, 0)],
        "rmse_com_vel_m_s": round(float(np.sqrt(np.mean(np.sum(err_vel**2, axis=1)))), 4),
        "rmse_com_vel_xyz_m_s": [round(float(v), 4) for v in rms(err_vel, 0)],
        "step_size_err_mean_m": round(float(np.mean(err_step)), 4) if err_step else None,
        "step_size_err_rms_m": round(float(rms(err_step)), 4) if err_step else None,
        "support_agreement": round(agree / n, 4),
        "support_agreement_single": round(agree_single / max(n_single, 1), 4),
        "steps": steps, "cpg_steps": cpg_steps,
        "update_us_median": round(float(np.median(costs_us[:, 0])), 1),
        "update_us_p99": round(float(np.percentile(costs_us[:, 0], 99)), 1),
        "update_cpu_us_median": round(float(np.median(costs_us[:, 1])), 1),
        "update_cpu_us_p99": round(float(np.percentile(costs_us[:, 1], 99)), 1),
    }


FIXED_WARMUP = 20  #: untimed updates before the fixed-input loop


def fixed_update_cost(n: int, params: EstimatorParams = EstimatorParams()) -> dict:
    """Cost of ``n`` ``Estimator.update`` calls on one fixed input (standing pose, upright IMU, dt 0.01 s)."""
    est, q, dt = Estimator(params), standing_pose(), 0.01
    quat, gyro, acc = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, 9.81])
    for _ in range(FIXED_WARMUP):
        est.update(q, quat, gyro, acc, dt)
    costs = np.empty((n, 2))
    for i in range(n):
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        est.update(q, quat, gyro, acc, dt)
        costs[i] = time.perf_counter_ns() - t0, time.thread_time_ns() - c0
    costs /= 1e3

    def stat(col: int, q: float) -> float | None:
        return round(float(np.percentile(costs[:, col], q)), 1) if n else None

    return {"fixed_updates": n,
            "fixed_update_us_median": stat(0, 50), "fixed_update_us_p99": stat(0, 99),
            "fixed_update_cpu_us_median": stat(1, 50), "fixed_update_cpu_us_p99": stat(1, 99)}


def run(args: argparse.Namespace) -> dict:
    params = EstimatorParams(attitude_source=args.attitude)
    result = trial(args.duration, args.seed, parse_pushes(args.pushes), args.push_duration, args.settle, params)
    return {**result, **fixed_update_cost(args.updates, params)}
