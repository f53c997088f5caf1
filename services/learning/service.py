"""The `learning` service: W(theta, theta_dot, S~) queried every tick, learned at every step.

Control path (the dispatcher thread): StateEstimate(k) + the latched WalkCommand
-> features -> LWPR predictions of the current model copies -> LearnedOffsets(k).
Learning path (a separate process, so it never competes with the control path
for the interpreter): at each StepEvent the samples of that step (its ticks
before the exchange tick) go to the update worker, which applies the update
rule, saves a new model version (store.py) and reports its folder; a thread
here loads it, and the query models are swapped ``update_latency`` (0.03 s,
3 ticks) after the exchange: in lockstep exactly at that tick, waiting for the
worker if it is slower, so that learning runs are deterministic and equal to
the in-process stack (orchestrator/inproc.py); in real time as soon as the
models are loaded (a full-step update takes ~16 ms of CPU). At start the
current saved version is loaded, so a crash loses at most the step being
learned.

If the update worker dies (kill -9, a crash), the service fails loudly within
~0.2 s: an error line naming the worker's pid and exit code, its liveliness
token withdrawn, exit status 1 (hard exit after ``WORKER_DEATH_GRACE_S`` if the
dispatcher is stuck); the orchestrator then sees ``learning`` die. A learner
that went on without its worker would be frozen silently.

Parameters: the ``learner`` section of BIPED_PARAMS (LearnerParams;
services/runtime/params.py); BIPED_LEARNING_DIR (model folder root, default
runs/models; the robot's models in <dir>/<robot>).
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import logging
import multiprocessing as mp
import os
import queue
import threading
import time
import multiprocessing.connection
from pathlib import Path
from typing import NamedTuple

from interfaces import LEARNING_MODES, FallEvent, LearnedOffsets, StateEstimate, StepEvent, WalkCommand, keys
from model import lipm
from services.learning import gradient as G
from interfaces.robot import CONTROL_DT
from services.learning.lwpr import kernel
from services.learning.learner import (Disturbance, LearnerParams, Sample, WalkLearner, com_angles, exploration,
                                      features, query, update_delay_ticks)
from services.learning.store import ModelStore, ModelStoreError
from services.runtime import RuntimeConfig, Service
from services.runtime.command import startup_command
from services.runtime.params import digest, section_from_env

log = logging.getLogger("biped.learning")
WORKER_DEATH_GRACE_S = 1.0  # s from the worker's death to a hard exit if the service has not stopped by then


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


def learns(command: WalkCommand, episode: int) -> bool:
    """Whether ``command`` has the learner learn (and explore) in ``episode``: a learning mode with learning
    on, from its ``from_episode`` on."""
    return command.learning and command.mode in LEARNING_MODES and episode >= command.from_episode


class UpdateJob(NamedTuple):
    """One step's update for the worker: the step's samples, its (possibly synthesized) StepEvent, and the
    control tick from which the updated models are to be queried (lockstep)."""

    samples: list[Sample]
    event: StepEvent
    due: int


def update_worker(directory: str, params: LearnerParams, jobs: mp.Queue, done: mp.Queue, parent: int) -> None:
    """The learning process: apply step updates, save each new version, report its folder.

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
        grads = learner.step_end(job.samples, *step_ends(job.event, params.gradient.foot_separation))
        folder = store.save(learner)
        done.put((str(folder), learner.n_updates, grads))


class LearningNode:
    """The control-path half: queries the current models; collects each step's samples (no I/O).

    Model swaps: every submitted update (``expect``) is swapped in when its models
    are delivered (``deliver``, from any thread). With ``lockstep`` the swap
    happens exactly at the update's due tick, waiting for the delivery if needed,
    so a lockstep run does not depend on how fast the worker is
    (services/runtime/tickjoin.py); otherwise as soon as the models arrive."""

    def __init__(self, params: LearnerParams, models: dict, n_updates: int = 0, lockstep: bool = True,
                 wait_timeout: float = 10.0) -> None:
        self.params = params
        self.models, self.n_updates = models, n_updates
        self.update_delay = update_delay_ticks(params, CONTROL_DT)
        self.lockstep, self.wait_timeout = lockstep, wait_timeout
        self.episode = -1
        self.fallen_at: int | None = None  # tick of this episode's fall
        self.last_step_tick = -1  # tick of this episode's last StepEvent
        self.samples: list[Sample] = []
        self.sample_ticks: list[int] = []
        self.recent: collections.deque[StateEstimate] = collections.deque(maxlen=64)
        self.support, self.step_in_episode = "", -1  # the current step's support foot and its number (0 = first)
        self.perturbation: Disturbance | None = None  # what the learner does to the current step (exploring)
        self.explored_steps = 0  # steps the learner disturbed itself on (ExploreParams), in every episode
        self.late_updates = 0  # lockstep swaps not made at their due tick (worker stalled or died; event late)
        self._expected: collections.deque[tuple[int, int]] = collections.deque()  # (due tick, seq), in order
        self._delivered: dict[int, tuple[dict, int]] = {}
        self._given_up: set[int] = set()
        self._next_seq = 0
        self._cond = threading.Condition()
        self.failed: str | None = None  # why no update can come any more (the worker died): swaps stop waiting

    def fail(self, reason: str) -> None:
        """No update will be delivered any more: wake and stop every lockstep wait (thread-safe)."""
        with self._cond:
            self.failed = reason
            self._cond.notify_all()

    def expect(self, job: UpdateJob) -> int:
        """Register a submitted update; returns its sequence number for ``deliver``. A step's update that
        is registered after its due tick was handled (its StepEvent came that late) counts as late."""
        if self.lockstep and job.event.step_index >= 0 and self.recent and job.due <= self.recent[-1].tick:
            self.late_updates += 1
            log.warning("StepEvent of tick %d handled after its due tick %d: its update is swapped in late",
                        job.event.tick, job.due)
        with self._cond:
            seq, self._next_seq = self._next_seq, self._next_seq + 1
            self._expected.append((job.due, seq))
            return seq

    def deliver(self, seq: int, models: dict, n_updates: int) -> None:
        """The models after update ``seq`` (thread-safe)."""
        with self._cond:
            self._delivered[seq] = (models, n_updates)
            self._cond.notify_all()

    def swap_due(self, tick: int) -> None:
        """Swap in the delivered updates that are due at ``tick`` (lockstep: waiting for them), in order."""
        with self._cond:
            while self._expected:
                due, seq = self._expected[0]
                if self.lockstep and due > tick:
                    return
                if seq not in self._delivered:
                    if not self.lockstep or seq in self._given_up:
                        return
                    if self.failed is not None:
                        return
                    if not self._cond.wait_for(lambda: seq in self._delivered or self.failed is not None,
                                               timeout=self.wait_timeout):
                        self._given_up.add(seq)
                        self.late_updates += 1
                        log.warning("update %d not delivered %.0f s after its due tick %d; going on without it",
                                    seq, self.wait_timeout, due)
                        return
                if seq not in self._delivered:  # woken by fail()
                    return
                self._expected.popleft()
                self._given_up.discard(seq)
                self.models, self.n_updates = self._delivered.pop(seq)

    def tick(self, e: StateEstimate, command: WalkCommand) -> LearnedOffsets:
        self.swap_due(e.tick)
        if e.episode != self.episode:
            self.episode, self.fallen_at, self.last_step_tick = e.episode, None, -1
            self.samples, self.sample_ticks = [], []
            self.recent.clear()
            self.support, self.step_in_episode = e.support, 0
            self.perturbation = None
        elif e.support != self.support:
            self.support, self.step_in_episode = e.support, self.step_in_episode + 1
            self.perturbation = exploration(self.params.explore, e.episode, self.step_in_episode,
                                            self.params.nominal_step_time) \
                if learns(command, e.episode) and self.fallen_at is None else None
            self.explored_steps += self.perturbation is not None
        p = self.params
        angles = com_angles(e.com, e.com_vel) if p.theta_source == "com" else (e.pitch, e.pitch_rate, e.roll, e.roll_rate)
        capture = (float(lipm.capture_point(e.com[0], e.com_vel[0], p.gradient.C)),
                   float(lipm.capture_point(e.com[1], e.com_vel[1], p.gradient.C))) if p.capture_input else (0.0, 0.0)
        s = features(*angles, e.support, e.time_in_step, tuple(command.step_size), p, capture)
        if self.perturbation is not None and not self.perturbation.teaches:
            s = dataclasses.replace(s, explored=True)
        self.samples.append(s)
        self.sample_ticks.append(e.tick)
        self.recent.append(e)
        dx, dy, dt = query(self.models, s, p)
        ankle = 0.0
        if self.perturbation is not None:
            d = self.perturbation
            dx, dy, dt = dx + d.step_x, dy + s.outward * d.step_out, dt + d.time
            ankle = d.ankle_at(e.time_in_step, p.explore.burst)
        return LearnedOffsets(tick=e.tick, t=e.t, d_step=[dx, dy], d_time=dt, d_ankle=ankle, n_updates=self.n_updates)

    def _take_samples(self, before_tick: int) -> list[Sample]:
        """Remove and return the samples of ticks before ``before_tick`` (a step's own ticks end just before
        its exchange tick, whose state already belongs to the new step; by tick, not by arrival order, as
        the StateEstimate and StepEvent of one tick may arrive in either order)."""
        keep = bisect.bisect_left(self.sample_ticks, before_tick)
        samples, self.samples, self.sample_ticks = self.samples[:keep], self.samples[keep:], self.sample_ticks[keep:]
        return samples

    def step_job(self, ev: StepEvent, command: WalkCommand) -> UpdateJob | None:
        """The update job of a finished step, or None when not learning, when the robot is already down, for
        a step whose footstep or timing the learner disturbed itself (ExploreParams), or for a replayed
        StepEvent (the plant re-sends a SensorFrame after RESEND_S without JointTargets, and the estimation
        service then replays its outputs of that tick)."""
        if ev.episode == self.episode and ev.tick <= self.last_step_tick:
            return None
        if ev.episode == self.episode:
            self.last_step_tick = ev.tick
        samples = self._take_samples(ev.tick)
        if any(s.explored for s in samples):
            return None
        if learns(command, ev.episode) and ev.episode == self.episode and (self.fallen_at is None or ev.tick < self.fallen_at):
            return UpdateJob(samples, ev, ev.tick + self.update_delay)
        return None

    def fall_job(self, fall: FallEvent, command: WalkCommand) -> UpdateJob | None:
        """The falling step teaches too: its end is the last state before the fall.

        The step the robot did not manage to take is treated as ending at the fall
        at the commanded size (no step-size term), with the CoM state of the last
        estimate before the fall tick relative to the support foot. The plant runs
        on until the reset: the states of later ticks, and the steps of the
        robot on the floor, are not learned from, nor is a fall in a step whose footstep or timing the
        learner disturbed itself (ExploreParams). gradient.py clips theta_E and G."""
        before = [e for e in self.recent if e.tick < fall.tick]
        if not before or fall.episode != self.episode or self.fallen_at is not None:
            return None
        e = before[-1]
        self.fallen_at = fall.tick
        samples = self._take_samples(fall.tick)
        if any(s.explored for s in samples):
            return None
        sx, sy, _ = command.step_size
        outward = -1.0 if e.support == "left" else 1.0  # the foot that would have landed
        step = [sx, outward * (self.params.gradient.foot_separation + sy), 0.0]
        ev = StepEvent(tick=fall.tick, t=fall.t, step_index=-1, new_support="right" if e.support == "left" else "left",
                       theta_pitch_e=e.pitch, theta_roll_e=e.roll, theta_rate_pitch_e=e.pitch_rate,
                       theta_rate_roll_e=e.roll_rate, step_size=step, duration=e.time_in_step,
                       commanded=list(command.step_size), com=[e.com[0] - step[0], e.com[1] - step[1], e.com[2]],
                       com_vel=list(e.com_vel), episode=e.episode)
        if learns(command, fall.episode):
            return UpdateJob(samples, ev, fall.tick + self.update_delay)
        return None


def serve(config: RuntimeConfig) -> None:
    params = section_from_env("learner", LearnerParams)
    store = ModelStore(model_dir(config.robot))
    kernel.compile_now()  # before the service is announced: a first prediction would stall the control path
    learner = WalkLearner(params)  # only to load the saved version; the worker process owns the learning copy
    if store.restore_into(learner):
        log.info("loaded %s (%d updates)", store.current, learner.n_updates)
    svc = Service("learning", config=config)
    svc.info["params"] = digest(params)
    node = LearningNode(params, learner.models, learner.n_updates, lockstep=svc.timing == "lockstep")
    robot = svc.robot
    out = svc.publisher(keys.offsets(robot))
    ctx = mp.get_context("spawn")
    jobs, done = ctx.Queue(), ctx.Queue()
    worker = ctx.Process(target=update_worker, args=(str(store.dir), params, jobs, done, os.getpid()), daemon=True)
    worker.start()
    latched = {"command": startup_command()}

    def swap_models() -> None:  # its own thread: loading files stays off the control path
        seq = 0
        while True:
            try:
                report = done.get()
            except Exception as exc:  # noqa: BLE001 - a worker killed mid-report leaves a torn message; its
                log.warning("model reports ended: %s: %s", type(exc).__name__, exc)  # watcher stops the service
                return
            if report is None:
                return
            folder, n_updates, _ = report
            try:
                loaded = store.load(Path(folder))
            except ModelStoreError:  # already pruned (the worker ran KEEP versions ahead): the newest then
                loaded = store.load()
            node.deliver(seq, loaded[1], n_updates)
            seq += 1

    def submit(job: UpdateJob | None) -> None:
        if job is not None:
            node.expect(job)
            jobs.put(job)

    stopping = threading.Event()

    def watch_worker() -> None:  # its own thread: the worker's death stops the service at once
        while not stopping.is_set():
            if mp.connection.wait([worker.sentinel], timeout=0.5):
                break
        else:
            return
        worker.join(timeout=0.1)
        if stopping.is_set():
            return
        reason = f"learning update worker (pid {worker.pid}) died (exit {worker.exitcode})"
        log.error("%s: the learner cannot learn any more; stopping the service", reason)
        node.fail(reason)
        svc.stop()
        time.sleep(WORKER_DEATH_GRACE_S)
        log.error("%s: the service did not stop in %.1f s; exiting", reason, WORKER_DEATH_GRACE_S)
        logging.shutdown()
        os._exit(1)

    threading.Thread(target=swap_models, daemon=True).start()
    threading.Thread(target=watch_worker, name="worker-watch", daemon=True).start()
    join = svc.on_tick({"state": (keys.state(robot), StateEstimate)},
                       lambda tick, msgs: out.put(node.tick(msgs["state"], latched["command"])), trigger="state")

    def event_problem(ev: StepEvent | FallEvent) -> str | None:
        """An event far ahead of the estimates would schedule its update for a tick that does not come."""
        return None if join.accepts(ev.tick, time.monotonic()) else "tick_ahead"

    svc.on_command(lambda m: latched.__setitem__("command", m))
    svc.on(keys.step(robot), StepEvent, lambda ev: submit(node.step_job(ev, latched["command"])), check=event_problem)
    svc.on(keys.fall(robot), FallEvent, lambda ev: submit(node.fall_job(ev, latched["command"])), check=event_problem)
    try:
        svc.run()
    finally:
        if node.failed is None:
            stopping.set()
        jobs.put(None)
        done.put(None)
        worker.join(timeout=2)
    if node.failed is not None:
        raise SystemExit(f"biped service learning: {node.failed}")
