"""The `learning` service: W(theta, theta_dot, S~) queried every tick, learned at every step.

Control path (the dispatcher thread): StateEstimate(k) + the latched WalkCommand
-> features -> LWPR predictions of the current model copies -> LearnedOffsets(k).
Learning path (a separate process, so it never competes with the control path
for the interpreter): at each StepEvent the samples of that step go to the
update worker, which applies the update rule, saves a new model version
(store.py) and reports it; a thread here loads it and swaps the query models.
At start the current saved version is loaded, so a crash loses at most the
step being learned.

Parameters (environment): BIPED_LEARNING_DIR (model folder root, default
runs/models; the robot's models in <dir>/<robot>), BIPED_LEARNING_ETA,
BIPED_LEARNING_DIMENSIONS (comma list of sagittal,lateral,timing),
BIPED_LEARNING (JSON object of further LearnerParams overrides).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing as mp
import os
import queue
import threading
from pathlib import Path

from interfaces import LEARNING_MODES, FallEvent, LearnedOffsets, StateEstimate, StepEvent, WalkCommand, keys
from services.learning import gradient as G
from services.learning.learner import (DIMENSIONS, LearnerParams, Sample, WalkLearner, com_angles, features,
                                      query)
from services.learning.store import ModelStore
from services.runtime import RuntimeConfig, Service

log = logging.getLogger("biped.learning")


def params_from_env(env=os.environ) -> LearnerParams:
    """LearnerParams from BIPED_LEARNING (JSON), BIPED_LEARNING_ETA and BIPED_LEARNING_DIMENSIONS."""
    overrides = json.loads(env.get("BIPED_LEARNING", "") or "{}")
    if "BIPED_LEARNING_ETA" in env:
        overrides["eta"] = float(env["BIPED_LEARNING_ETA"])
    if "BIPED_LEARNING_DIMENSIONS" in env:
        overrides["dimensions"] = tuple(d for d in env["BIPED_LEARNING_DIMENSIONS"].split(",") if d)
    unknown = set(overrides) - {f.name for f in dataclasses.fields(LearnerParams)}
    if unknown:
        raise ValueError(f"learning parameters: unknown fields {sorted(unknown)}")
    bad = set(overrides.get("dimensions", ())) - set(DIMENSIONS)
    if bad:
        raise ValueError(f"learning dimensions: unknown {sorted(bad)}; known {DIMENSIONS}")
    return LearnerParams(**overrides)


def model_dir(robot: str) -> Path:
    return Path(os.environ.get("BIPED_LEARNING_DIR", "runs/models")) / robot


def step_ends(ev: StepEvent, separation: float) -> tuple[G.StepEnd, G.StepEnd]:
    """The sagittal and outward-lateral StepEnd of a StepEvent (CoM moved to the old support foot)."""
    outward = 1.0 if ev.new_support == "left" else -1.0
    sx, sy = ev.step_size[0], ev.step_size[1]
    sagittal = G.StepEnd(ev.theta_pitch_e, ev.theta_rate_pitch_e, ev.com[0] + sx, ev.com_vel[0], sx, ev.commanded[0])
    lateral = G.StepEnd(outward * ev.theta_roll_e, outward * ev.theta_rate_roll_e, outward * (ev.com[1] + sy),
                        outward * ev.com_vel[1], outward * sy, separation + ev.commanded[1])
    return sagittal, lateral


def update_worker(directory: str, params: LearnerParams, jobs: mp.Queue, done: mp.Queue, parent: int) -> None:
    """The learning process: apply step updates, save each new version, report it.

    It runs at a lower scheduling priority (nice +10) so that on a busy machine
    the control path, not the learning, gets the CPU first."""
    os.nice(10)
    store = ModelStore(Path(directory))
    learner = WalkLearner(params)
    store.restore_into(learner)
    while os.getppid() == parent:
        try:
            job = jobs.get(timeout=0.5)
        except queue.Empty:
            continue
        if job is None:
            return
        samples, ev = job
        grads = learner.step_end(samples, *step_ends(ev, params.gradient.foot_separation))
        store.save(learner)
        done.put((learner.n_updates, grads))


class LearningNode:
    """The control-path half: queries the current models; collects each step's samples (no I/O)."""

    def __init__(self, params: LearnerParams, models: dict, n_updates: int = 0) -> None:
        self.params = params
        self.models, self.n_updates = models, n_updates
        self.episode = -1
        self.samples: list[Sample] = []
        self.last_state: StateEstimate | None = None

    def swap(self, models: dict, n_updates: int) -> None:
        self.models, self.n_updates = models, n_updates

    def tick(self, e: StateEstimate, command: WalkCommand) -> LearnedOffsets:
        if e.episode != self.episode:
            self.episode, self.samples = e.episode, []
        p = self.params
        angles = com_angles(e.com, e.com_vel) if p.theta_source == "com" else (e.pitch, e.pitch_rate, e.roll, e.roll_rate)
        s = features(*angles, e.support, e.time_in_step, tuple(command.step_size), p)
        self.samples.append(s)
        self.last_state = e
        dx, dy, dt = query(self.models, s, p)
        return LearnedOffsets(tick=e.tick, t=e.t, d_step=[dx, dy], d_time=dt, n_updates=self.n_updates)

    def step_job(self, ev: StepEvent, command: WalkCommand) -> tuple[list[Sample], StepEvent] | None:
        """The update job of a finished step, or None when not learning."""
        samples, self.samples = self.samples, []
        if command.learning and command.mode in LEARNING_MODES and ev.episode == self.episode:
            return samples, ev
        return None

    def fall_job(self, fall: FallEvent, command: WalkCommand) -> tuple[list[Sample], StepEvent] | None:
        """The falling step teaches too: its end is the last state before the fall.

        The step the robot did not manage to take is treated as ending now at the
        commanded size (no step-size term), with the CoM state of the last estimate
        relative to the support foot; gradient.py clips theta_E and G."""
        e = self.last_state
        if e is None or fall.episode != self.episode:
            return None
        sx, sy, _ = command.step_size
        outward = -1.0 if e.support == "left" else 1.0  # the foot that would have landed
        step = [sx, outward * (self.params.gradient.foot_separation + sy), 0.0]
        ev = StepEvent(tick=e.tick, t=e.t, step_index=-1, new_support="right" if e.support == "left" else "left",
                       theta_pitch_e=e.pitch, theta_roll_e=e.roll, theta_rate_pitch_e=e.pitch_rate,
                       theta_rate_roll_e=e.roll_rate, step_size=step, duration=e.time_in_step,
                       commanded=list(command.step_size), com=[e.com[0] - step[0], e.com[1] - step[1], e.com[2]],
                       com_vel=list(e.com_vel), episode=e.episode)
        return self.step_job(ev, command)


def serve(config: RuntimeConfig) -> None:
    params = params_from_env()
    store = ModelStore(model_dir(config.robot))
    learner = WalkLearner(params)  # only to load the saved version; the worker process owns the learning copy
    if store.restore_into(learner):
        log.info("loaded %s (%d updates)", store.current, learner.n_updates)
    node = LearningNode(params, learner.models, learner.n_updates)
    svc = Service("learning", config=config)
    robot = svc.robot
    out = svc.publisher(keys.offsets(robot))
    ctx = mp.get_context("spawn")
    jobs, done = ctx.Queue(), ctx.Queue()
    worker = ctx.Process(target=update_worker, args=(str(store.dir), params, jobs, done, os.getpid()), daemon=True)
    worker.start()
    latched = {"command": WalkCommand(tick=0, t=0.0, mode="open_loop")}

    def swap_models() -> None:  # its own thread: loading files stays off the control path
        while done.get() is not None:
            loaded = store.load()
            if loaded is not None:
                node.swap(loaded[1], loaded[0]["n_updates"])

    def submit(job) -> None:
        if job is not None:
            jobs.put(job)

    threading.Thread(target=swap_models, daemon=True).start()
    svc.on(keys.command(robot), WalkCommand, lambda m: latched.__setitem__("command", m))
    svc.on(keys.step(robot), StepEvent, lambda ev: submit(node.step_job(ev, latched["command"])))
    svc.on(keys.fall(robot), FallEvent, lambda ev: submit(node.fall_job(ev, latched["command"])))
    svc.on_tick({"state": (keys.state(robot), StateEstimate)},
                lambda tick, msgs: out.put(node.tick(msgs["state"], latched["command"])), trigger="state")
    try:
        svc.run()
    finally:
        jobs.put(None)
        done.put(None)
        worker.join(timeout=2)
