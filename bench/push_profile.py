"""`biped bench push-profile CAMPAIGN`: a campaign's push protocol in process, step by step.

Runs the pushes of a campaign file (its modes, walk, push schedule, seed and
``[learning]`` table) on ``orchestrator.inproc.InProcessStack`` with the
campaign runner's protocol: the same blocks (``--workers`` as in the file), the
same trial seeds (``campaign_runner.trial_seed``), each push at the earliest
tick plus its delay, the next one ``settle`` s after a survived push, a fall
ending the trial. Lockstep makes a service run a function of its seeds and
pushes, so the outcomes are those of ``biped campaign run`` with the same file.

What the campaign does not store, this prints per step after the push
(synchronised at the push, the steps of the ``window`` found from the ground
truth as the report does, over the survived pushes): the mean step-size error
(m, world x, against the commanded step), the mean |error| (m), the trunk pitch
at the step's end (deg), and what the controllers commanded for that step, read
one tick before its support exchange: the analytic footstep x (m, support
frame; ``learned``/``analytic``), the learned offsets dS_x (m) and dT (s), and
the analytic time remaining (s). ``after_push`` is the mean time course every
0.1 s from the push: CoM velocity x (m/s, world), trunk pitch (deg), analytic
footstep x (m), dS_x (m), dT (s). ``before`` is the per-step values over the
steps of the last 1.5 s before each push: the unpushed gait. ``walking_falls``
counts the falls before a push's tick (the campaign logs "fell before the
push" and retries the push in a new trial).

Example (the Fig. 5 campaign, learned mode only, 30 pushes)::

    biped bench push-profile campaigns/fig5.toml --modes learned --count 30 --json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import warnings
from pathlib import Path

import msgspec
import numpy as np

BEFORE_S = 1.5  # s before a push whose steps are the unpushed reference
TRACE_DT = 0.1  # s between the samples of the time course after a push


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", type=Path, help="campaign file (campaigns/*.toml)")
    parser.add_argument("--modes", default=None, help="comma list of the file's modes to run (default: all)")
    parser.add_argument("--count", type=int, default=None, help="pushes per mode and repeat (default: the file's)")
    parser.add_argument("--repeats", type=int, default=None, help="repeats (default: the file's)")
    parser.add_argument("--workers", type=int, default=None,
                        help="the campaign's --workers, which splits the non-learning modes (default: the file's)")
    parser.add_argument("--params", default="{}", help="JSON object of further LearnerParams overrides")
    parser.add_argument("--jobs", type=int, default=2, help="processes (blocks in parallel)")


def _learner_params(c, extra: str):
    from bench.learn_probe import learner_params

    file, extra = c.learning.overrides(), json.loads(extra or "{}")
    gradient = {**file.get("gradient", {}), **extra.get("gradient", {})}  # --params adds to the file's gradient
    return learner_params({**file, **extra, **({"gradient": gradient} if gradient else {})})


def run_block(job: tuple) -> tuple[list[dict], int]:
    """One campaign block in process -> (one row per push: fell, steps before and after; the number of falls
    while walking before a push, after which the campaign retries the push in a new trial)."""
    from interfaces import LEARNING_MODES
    from interfaces.robot import CONTROL_DT
    from orchestrator import gait_metrics
    from orchestrator.campaign_runner import MAX_UNPUSHED_FALLS, to_ticks, trial_seed
    from orchestrator.inproc import InProcessStack
    from orchestrator.trial import PushSpec

    c, block, extra = job
    mode = block.pushes[0].mode
    stack = InProcessStack.from_env(mode, c.walk.step_size, learning=mode in LEARNING_MODES,
                                    learner_params=_learner_params(c, extra))
    seen: dict[int, tuple] = {}

    def on_tick(tick, plan, offsets):
        seen[tick] = (plan.footstep[0] if plan else np.nan, plan.time_remaining if plan else np.nan,
                      offsets.d_step[0] if offsets else 0.0, offsets.d_time if offsets else 0.0)

    def steps_in(by_tick: dict, k0: int, k1: int) -> list[dict]:
        """The steps whose support exchange lies in ticks [k0, k1] (the window's own ground truth)."""
        sel = [by_tick[k] for k in range(k0, k1 + 1) if k in by_tick]
        if len(sel) < 2:
            return []
        st = gait_metrics.find_steps(np.array([g.sole_heights for g in sel]), np.array([g.left_foot for g in sel]),
                                     np.array([g.right_foot for g in sel]))
        out, begin = [], sel[0].tick
        for k, i in enumerate(st.index):
            end = sel[i].tick
            during = [seen[t][2] for t in range(begin, end) if t in seen]
            out.append(dict(error=float(st.length[k, 0] - c.walk.step_size), pitch=float(sel[i].trunk_rpy[1]),
                            commanded=(*seen.get(end - 1, (np.nan,) * 4), np.mean(during) if during else np.nan)))
            begin = end
        return out

    p = c.push

    def trace(by_tick: dict, at_tick: int) -> list[tuple]:
        """Every TRACE_DT from the push to the window's end: CoM x velocity (m/s, world), trunk pitch (rad)
        and the commanded values of ``on_tick``."""
        out = []
        for k in range(at_tick, at_tick + to_ticks(p.window) + 1, to_ticks(TRACE_DT)):
            g = by_tick.get(k)
            out.append((g.com_vel[0], g.trunk_rpy[1], *seen.get(k, (np.nan,) * 4)) if g else (np.nan,) * 6)
        return out

    rows, pending, trials, unpushed_falls, walking_falls = [], list(block.pushes), 0, 0, 0
    while pending:
        seed = trial_seed(c, pending[0].repeat, block.part, trials)
        trials += 1
        at, times = to_ticks(c.walk.startup), []
        for k, push in enumerate(pending):
            at += to_ticks(push.delay) + (to_ticks(p.settle) if k else 0)
            times.append(at)
        specs = [PushSpec(q.impulse, t * CONTROL_DT, tuple(p.direction), p.duration) for q, t in zip(pending, times)]
        seen.clear()
        rec = stack.episode(seed, (times[-1] + to_ticks(p.window)) * CONTROL_DT, specs, on_tick)
        start, fall_tick = rec.truth[0].tick, (rec.fall.tick if rec.fall else None)
        by_tick = {g.tick: g for g in rec.truth}
        for push, t in zip(list(pending), times):
            at_tick = start + t
            if fall_tick is not None and fall_tick < at_tick:  # fell walking: a new trial, the same push
                unpushed_falls += 1
                walking_falls += 1
                if unpushed_falls == MAX_UNPUSHED_FALLS:  # the campaign stores it as invalid
                    pending.remove(push)
                    unpushed_falls = 0
                break
            unpushed_falls = 0
            fell = fall_tick is not None and fall_tick <= at_tick + to_ticks(p.window)
            rows.append(dict(mode=mode, repeat=push.repeat, index=push.index, impulse=push.impulse, fell=fell,
                             before=steps_in(by_tick, at_tick - to_ticks(BEFORE_S), at_tick),
                             after=[] if fell else steps_in(by_tick, at_tick, at_tick + to_ticks(p.window)),
                             trace=None if fell else trace(by_tick, at_tick)))
            pending.remove(push)
            if fell:
                break
    return rows, walking_falls


def _profile(rows: list[dict], walking_falls: int) -> dict:
    from orchestrator.report import fit_logistic, mean_error_first_steps, steps_to_settle, step_profile

    survived = [r for r in rows if not r["fell"]]
    per_push = [np.array([[s["error"], s["pitch"]] for s in r["after"]]).reshape(-1, 2) for r in survived]
    prof = step_profile(per_push)
    kmax = len(prof.k)
    cmd = np.full((len(survived), kmax, 5), np.nan)
    for i, r in enumerate(survived):
        for k, s in enumerate(r["after"]):
            cmd[i, k] = s["commanded"]
    before = [s for r in rows for s in r["before"]]

    def rnd(a, d=4):
        return [None if not np.isfinite(v) else round(float(v), d) for v in a]

    with warnings.catch_warnings():  # all-NaN columns (no plan in open loop) average to NaN -> None
        warnings.simplefilter("ignore", RuntimeWarning)
        course = np.nanmean(np.array([r["trace"] for r in survived]), axis=0) if survived else np.zeros((0, 6))
        mean_cmd = np.nanmean(cmd, axis=0) if kmax else np.zeros((0, 5))
        pre_cmd = np.nanmean(np.array([s["commanded"] for s in before]).reshape(-1, 5), axis=0)
    fit = fit_logistic([r["impulse"] for r in rows], [r["fell"] for r in rows])
    return {"pushes": len(rows), "falls": sum(r["fell"] for r in rows), "j50": fit.label(),
            "walking_falls": walking_falls,  # falls before a push's tick (the push is retried in a new trial)
            "fell": {f'{r["repeat"]}/{r["index"]}': r["fell"] for r in rows},
            "settled_from_step": steps_to_settle(prof),
            "error_steps_1_3": round(mean_error_first_steps(per_push), 4) if kmax else None,  # m, as the report
            "per_step": {"n": prof.n.tolist(), "error_mean": rnd(prof.err_mean), "abs_error": rnd(prof.abs_err_mean),
                         "pitch_deg": rnd(np.degrees(prof.pitch_mean), 2), "footstep_x": rnd(mean_cmd[:, 0]),
                         "time_remaining": rnd(mean_cmd[:, 1], 3), "d_step_x": rnd(mean_cmd[:, 2]),
                         "d_time": rnd(mean_cmd[:, 3]), "d_step_x_during": rnd(mean_cmd[:, 4])},
            "after_push": {"t": [round(k * TRACE_DT, 2) for k in range(len(course))], "com_vel_x": rnd(course[:, 0], 3),
                           "pitch_deg": rnd(np.degrees(course[:, 1]), 2), "footstep_x": rnd(course[:, 2]),
                           "d_step_x": rnd(course[:, 4]), "d_time": rnd(course[:, 5])},
            "before": {"steps": len(before), "error_mean": round(float(np.mean([s["error"] for s in before])), 4)
                       if before else None,
                       "pitch_deg": round(float(np.degrees(np.mean([s["pitch"] for s in before]))), 2) if before else None,
                       "footstep_x": rnd(pre_cmd[:1])[0], "d_step_x": rnd(pre_cmd[2:3])[0],
                       "d_time": rnd(pre_cmd[3:4])[0]}}


def run(args: argparse.Namespace) -> dict:
    from orchestrator.campaign import CampaignError, load, plan
    from orchestrator.campaign_runner import blocks
    from orchestrator.report import paired_falls

    try:
        c, _ = load(args.campaign)
    except CampaignError as exc:
        raise SystemExit(f"biped bench push-profile: {exc}") from None
    modes = args.modes.split(",") if args.modes else c.modes
    unknown = set(modes) - set(c.modes)
    if unknown:
        raise SystemExit(f"{args.campaign}: modes {sorted(unknown)} are not in the file's {c.modes}")
    push = msgspec.structs.replace(c.push, count=args.count or c.push.count)
    c = msgspec.structs.replace(c, modes=modes, push=push, repeats=args.repeats or c.repeats)
    jobs = [(c, b, args.params) for b in blocks(plan(c), args.workers or c.workers)]
    if args.jobs > 1:
        with mp.get_context("spawn").Pool(args.jobs) as pool:
            per_block = pool.map(run_block, jobs)
    else:
        per_block = [run_block(j) for j in jobs]
    rows = [r for block_rows, _ in per_block for r in block_rows]
    walking = {m: sum(n for (_, n), (_, b, _) in zip(per_block, jobs) if b.pushes[0].mode == m) for m in modes}
    fell = {m: {(r["repeat"], r["index"]): r["fell"] for r in rows if r["mode"] == m} for m in modes}
    return {"campaign": str(args.campaign), "params": args.params,
            "modes": {m: _profile([r for r in rows if r["mode"] == m], walking[m]) for m in modes},
            "paired": {f"{a} vs {b}": paired_falls(fell[a], fell[b]).__dict__ for a, b in zip(modes, modes[1:])}}
