"""`biped bench learning`: the learning service's per-tick query cost, idle, while updating, and after much data.

query      LearningNode.tick (features + three LWPR predictions + the LearnedOffsets
           message), the service's whole control-path work per tick
idle       nothing else running
updating   the service's own update worker process (at its lower priority) working
           through a backlog of full-step updates (45 samples per step, all three
           instances), saving each version
after_1e4 / after_1e5
           after that many step updates of a random walk-like input stream
           (``--samples-per-step`` samples each, default 2, to keep the run short;
           the field count, not the number of samples, is what bounds the cost)
memory     bytes of the three saved model files and their receptive fields
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from interfaces import StateEstimate, StepEvent, WalkCommand
from orchestrator.arguments import positive_int
from services.learning.gradient import StepEnd
from services.learning.learner import LearnerParams, WalkLearner, features
from services.learning.service import LearningNode, UpdateJob, update_worker
from services.learning.store import ModelStore


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=positive_int, default=3000, help="queries per measurement")
    parser.add_argument("--samples-per-step", type=positive_int, default=2, help="learner updates per step")
    parser.add_argument("--steps", type=positive_int, default=100_000, help="step updates of the long stream")


def _state(rng: np.random.Generator, tick: int) -> StateEstimate:
    return StateEstimate(tick=tick, t=tick * 0.01, pitch=float(rng.normal(0, 0.05)), roll=float(rng.normal(0, 0.03)),
                         pitch_rate=float(rng.normal(0, 0.3)), roll_rate=float(rng.normal(0, 0.3)),
                         support="left" if tick % 90 < 45 else "right", com=[0.0, 0.05, 0.45],
                         com_vel=[0.1, 0.0, 0.0], swing_foot=[0.0, -0.11, 0.0], time_in_step=(tick % 45) * 0.01,
                         step_index=tick // 45)


def _step_ends(rng: np.random.Generator) -> tuple[StepEnd, StepEnd]:
    th, rate = rng.normal(0, 0.05), rng.normal(0, 0.3)
    return (StepEnd(th, rate, 0.45 * th, 0.45 * rate, float(rng.normal(0, 0.02)), 0.0),
            StepEnd(float(rng.normal(0, 0.03)), 0.0, 0.05, 0.0, 0.11, 0.11))


def _samples(rng, n: int, params: LearnerParams):
    return [features(float(rng.normal(0, 0.05)), float(rng.normal(0, 0.3)), float(rng.normal(0, 0.03)),
                     float(rng.normal(0, 0.3)), "left" if i % 2 else "right", 0.01 * i, (0.0, 0.0, 0.0), params)
            for i in range(n)]


def query_us(learner: WalkLearner, ticks: int, seed: int = 0) -> tuple[float, float]:
    """(p50, p99) of LearningNode.tick in µs."""
    rng = np.random.default_rng(seed)
    node = LearningNode(learner.params, learner.models, learner.n_updates)
    cmd = WalkCommand(tick=0, t=0.0, mode="learned")
    states = [_state(rng, k) for k in range(ticks)]
    out = np.empty(ticks)
    for k, s in enumerate(states):
        t0 = time.perf_counter_ns()
        node.tick(s, cmd)
        out[k] = (time.perf_counter_ns() - t0) / 1e3
        if len(node.samples) > 200:
            node.samples.clear()
    return float(np.percentile(out, 50)), float(np.percentile(out, 99))


def _step_event(rng, k: int) -> StepEvent:
    th, rate = float(rng.normal(0, 0.05)), float(rng.normal(0, 0.3))
    return StepEvent(tick=k, t=k * 0.01, step_index=k, new_support="left" if k % 2 else "right", theta_pitch_e=th,
                     theta_roll_e=float(rng.normal(0, 0.03)), theta_rate_pitch_e=rate, theta_rate_roll_e=0.0,
                     step_size=[float(rng.normal(0, 0.02)), 0.11 if k % 2 else -0.11, 0.0], duration=0.45,
                     commanded=[0.0, 0.0, 0.0], com=[0.45 * th, 0.05, 0.45], com_vel=[0.45 * rate, 0.0, 0.0])


def train(learner: WalkLearner, steps: int, per_step: int, rng) -> None:
    for _ in range(steps):
        learner.step_end(_samples(rng, per_step, learner.params), *_step_ends(rng))


def run(args: argparse.Namespace) -> dict:
    learner = WalkLearner()
    rng = np.random.default_rng(0)
    train(learner, 200, 45, rng)  # a realistically trained model: 200 full steps
    idle = query_us(learner, args.ticks)
    ctx = mp.get_context("spawn")
    jobs, done = ctx.Queue(), ctx.Queue()
    with tempfile.TemporaryDirectory() as d:
        worker = ctx.Process(target=update_worker, args=(d, learner.params, jobs, done, os.getpid()), daemon=True)
        worker.start()
        for k in range(400):  # a backlog of full steps: the worker updates throughout the measurement
            jobs.put(UpdateJob(_samples(rng, 45, learner.params), _step_event(rng, k), k))
        done.get(timeout=60)  # the worker has started updating
        busy = query_us(learner, args.ticks, seed=1)
        jobs.put(None)
        worker.join(timeout=60)
    long = WalkLearner()
    t0 = time.perf_counter()
    train(long, 10_000, args.samples_per_step, rng)
    at_1e4 = query_us(long, args.ticks, seed=2)
    rf_1e4 = sum(sum(m.n_rfs) for m in long.models.values())
    train(long, max(0, args.steps - 10_000), args.samples_per_step, rng)
    at_end = query_us(long, args.ticks, seed=3)
    train_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        folder = ModelStore(Path(d)).save(long)
        model_bytes = sum(p.stat().st_size for p in folder.glob("*.lwpr"))
    return {
        "query_us_p50_idle": round(idle[0], 1), "query_us_p99_idle": round(idle[1], 1),
        "query_us_p50_updating": round(busy[0], 1), "query_us_p99_updating": round(busy[1], 1),
        "query_us_p50_after_1e4": round(at_1e4[0], 1), "query_us_p99_after_1e4": round(at_1e4[1], 1),
        f"query_us_p50_after_{args.steps:.0e}": round(at_end[0], 1),
        f"query_us_p99_after_{args.steps:.0e}": round(at_end[1], 1),
        "fields_after_1e4": rf_1e4, f"fields_after_{args.steps:.0e}": sum(sum(m.n_rfs) for m in long.models.values()),
        "model_bytes": model_bytes, "samples_per_step_long_stream": args.samples_per_step,
        "long_stream_train_s": round(train_s, 1),
    }
