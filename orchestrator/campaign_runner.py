"""Runs a campaign: one namespaced stack per worker, pushes scheduled at plant ticks.

Work is split into blocks: a learning mode is one block (one learner learns
online through all its pushes, from zero), any other mode is split into one
block per worker. Each worker thread owns a LocalStack (robot ``<campaign>-w<i>``) on the
shared router and takes blocks from a queue. Per push it schedules the Push at a
plant tick (and the block's next push at the tick it gets if this one is
survived, so that it reaches the plant in time however far the orchestrator
lags behind a fast lockstep plant; a reset drops it otherwise), watches the
ground truth for the outcome window, and stores the row at once. A fall resets
the plant (a new trial, seeded by ``trial_seed``: a re-run with the same
``--workers`` measures the same trials, push for push). A service that dies (its
liveliness token vanishes) or a stack that stalls aborts the push in flight:
it is stored as invalid, the stack is restarted, the campaign goes on.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import zenoh

from interfaces import LEARNING_MODES, FallEvent, GroundTruth
from interfaces.robot import CONTROL_DT
from orchestrator import gait_metrics
from orchestrator.campaign import Campaign, PlannedPush
from orchestrator.link import Liveliness, RobotLink
from orchestrator.results import PushResult, ResultStore
from orchestrator.stack import LocalStack, start_router, stop_pid_file
from orchestrator.trial import MODE_SERVICES, until_fall
from services.runtime.config import RuntimeConfig

log = logging.getLogger("biped.campaign")
STALL_S = 15.0  # wall seconds without ground truth = the stack is stuck
MAX_UNPUSHED_FALLS = 3  # falls before a push is even applied; then the push is invalid


class StackFailure(RuntimeError):
    """A service of the stack died or the stack stalled."""


def code_version() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            return out.stdout.strip()
    except OSError:
        pass
    from importlib.metadata import version

    return version("biped")


def to_ticks(seconds: float) -> int:
    """A campaign time (s) in control ticks."""
    return int(round(seconds / CONTROL_DT))


def robot_name(c: Campaign, worker: int) -> str:
    """``<campaign>-w<i>``: campaigns sharing one router never share a robot namespace."""
    safe = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in c.name)[:24]
    return f"{safe}-w{worker}"


class Block(NamedTuple):
    """Pushes one worker measures in order on one stack; ``part`` numbers the blocks of a (mode, repeat)."""

    part: int
    pushes: list[PlannedPush]


def blocks(pushes: list[PlannedPush], workers: int) -> list[Block]:
    """Split the pending pushes into work blocks (see module docstring): one per learning run
    (mode, repeat), the other modes' pushes of a repeat into ``workers`` blocks. The learning runs,
    which cannot be split, come first, so that the other workers share the rest meanwhile."""
    out: list[Block] = []
    for mode, repeat in dict.fromkeys((p.mode, p.repeat) for p in pushes):
        mine = [p for p in pushes if (p.mode, p.repeat) == (mode, repeat)]
        parts = 1 if mode in LEARNING_MODES else workers
        out.extend(Block(i, chunk) for i, chunk in enumerate(mine[i::parts] for i in range(parts)) if chunk)
    return sorted(out, key=lambda b: b.pushes[0].mode not in LEARNING_MODES)


def trial_seed(c: Campaign, repeat: int, part: int, trial: int) -> int:
    """The plant seed of a block's ``trial``-th trial: a function of the campaign seed and the block only,
    not of which worker runs it when, so a campaign re-run (same file, same --workers) measures the same
    trials (lockstep makes each trial a function of its seed and pushes); every mode gets the same seeds."""
    return int(np.random.SeedSequence([c.seed, repeat, part, trial]).generate_state(1)[0])


@dataclasses.dataclass
class Progress:
    total: int
    done: int = 0
    falls: int = 0
    invalid: int = 0
    started: float = dataclasses.field(default_factory=time.monotonic)
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)

    def add(self, result: PushResult) -> None:
        with self.lock:
            self.done += 1
            self.falls += int(result.fell and result.valid)
            self.invalid += int(not result.valid)
            elapsed = time.monotonic() - self.started
            eta = elapsed / self.done * (self.total - self.done)
            sys.stderr.write(f"\r[{'#' * (30 * self.done // self.total):<30}] {self.done}/{self.total} pushes, "
                             f"{self.falls} falls, {self.invalid} invalid, ETA {eta / 60:5.1f} min ")
            if self.done == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()


class Worker:
    """One stack and the loop that pushes it."""

    def __init__(self, index: int, campaign: Campaign, config: RuntimeConfig, run_dir: Path,
                 store: ResultStore, progress: Progress, extra_env: dict[str, str], models_dir: Path) -> None:
        self.index = index
        self.c = campaign
        self.config = dataclasses.replace(config, robot=robot_name(campaign, index))
        self.run_dir = run_dir
        self.store = store
        self.progress = progress
        self.extra_env = extra_env
        self.models_dir = models_dir  # one learning folder per (mode, repeat) below it
        self.stack: LocalStack | None = None
        self.session = zenoh.open(self.config.zenoh_config("client"))
        self.link = RobotLink(self.session, self.config.robot)
        self.live = Liveliness(self.session, self.config.robot)
        self.episode = 0
        self.trial_id = 0

    # ---------------------------------------------------------------- stack
    def _start_stack(self, mode: str, repeat: int) -> None:
        """(Re)start the stack unless the running one serves this mode and learning run."""
        services = MODE_SERVICES[mode]
        env = {**self.extra_env, "BIPED_SEED": str(self.c.seed),
               "BIPED_LEARNING_DIR": str(self.models_dir / f"{mode}-r{repeat}")}
        if self.stack is not None and (self.stack.services, self.stack.extra_env) == (services, env) and not self.live.lost:
            return
        self.stop_stack()
        self.stack = LocalStack(self.config, services, self.run_dir, env)
        self.stack.start()
        self.live.lost = None
        self.link.drain()
        self.episode = 0

    def stop_stack(self) -> None:
        if self.stack is not None:
            self.stack.stop()
            self.stack = None

    # ---------------------------------------------------------------- trials
    def _new_trial(self, mode: str, seed: int) -> int:
        """Reset the plant with ``seed``; return the first tick of the new episode."""
        self.link.command(mode, (self.c.walk.step_size, 0.0, 0.0), learning=True)
        self.link.reset(seed)
        self.episode += 1
        first = self._next_truth_of_episode()
        self.trial_id = self.store.new_trial(self.index, self.config.robot, mode, seed)
        return first.tick

    def _event(self):
        if self.live.lost:
            raise StackFailure(f"service {self.live.lost} of {self.config.robot} died")
        ev = self.link.next_event(STALL_S)
        if ev is None:
            raise StackFailure(f"stack {self.config.robot} stalled (no ground truth for {STALL_S:.0f} s)")
        return ev

    def _next_truth_of_episode(self) -> GroundTruth:
        while True:
            ev = self._event()
            if isinstance(ev, GroundTruth) and ev.episode >= self.episode:
                self.episode = ev.episode
                return ev

    def run_block(self, block: Block) -> None:
        """Measure the pushes of one block in order, each stored exactly once (valid or not)."""
        mode = block.pushes[0].mode
        earliest: int | None = None  # None: the next push needs a fresh trial first
        sent_ahead: tuple[int, int] | None = None  # (push index, tick) of a push already sent to the plant
        trials = 0
        for k, push in enumerate(block.pushes):
            following = block.pushes[k + 1] if k + 1 < len(block.pushes) else None
            unpushed_falls = 0
            while True:
                try:
                    if earliest is None:
                        self._start_stack(mode, push.repeat)
                        seed = trial_seed(self.c, push.repeat, block.part, trials)
                        trials += 1
                        earliest = self._new_trial(mode, seed) + to_ticks(self.c.walk.startup)
                        sent_ahead = None  # the reset dropped whatever was pending
                    at_tick = earliest + to_ticks(push.delay)
                    if sent_ahead != (push.index, at_tick):
                        self._send_push(push, at_tick)
                    if following is not None:  # ahead: it must reach the plant before its tick, however slow we are
                        ahead = at_tick + to_ticks(self.c.push.settle) + to_ticks(following.delay)
                        sent_ahead = (following.index, ahead)
                        self._send_push(following, ahead)
                    result, fell_before = self._measure(mode, push, at_tick)
                except StackFailure as exc:
                    log.warning("push %s/%d invalid: %s; restarting the stack", mode, push.index, exc)
                    self._record(self._invalid(push))
                    self.stop_stack()
                    earliest = None
                    break
                if fell_before:  # fell walking, before the push: a new trial, the same push
                    log.warning("%s/r%d/%d: fell before the push (%d of %d allowed)", mode, push.repeat, push.index,
                                unpushed_falls + 1, MAX_UNPUSHED_FALLS)
                    earliest = None
                    unpushed_falls += 1
                    if unpushed_falls < MAX_UNPUSHED_FALLS:
                        continue
                    result = self._invalid(push)
                self._record(result)
                if result.valid and not result.fell:
                    earliest = result.at_tick + to_ticks(self.c.push.settle)
                else:
                    earliest = None
                break

    def _send_push(self, push: PlannedPush, at_tick: int) -> None:
        p = self.c.push
        self.link.push(at_tick, push.impulse, tuple(p.direction), p.duration, push_id=push.index)

    def _measure(self, mode: str, push: PlannedPush, at_tick: int) -> tuple[PushResult | None, bool]:
        """Watch the outcome window of the push at ``at_tick`` -> (result, fell before the push)."""
        p = self.c.push
        end = at_tick + to_ticks(p.window)
        window: list[GroundTruth] = []
        fall: FallEvent | None = None
        while True:
            ev = self._event()
            if getattr(ev, "episode", self.episode) != self.episode:
                continue
            if isinstance(ev, FallEvent):
                if ev.tick < at_tick:
                    return None, True
                fall = ev
            elif isinstance(ev, GroundTruth) and ev.tick >= at_tick:
                window.append(ev)
                if ev.tick >= end or (fall is not None and ev.tick >= fall.tick):
                    break
        return self._result(mode, push, at_tick, until_fall(window, fall), fall), False

    def _result(self, mode, push, at_tick, window, fall) -> PushResult:
        tilt = np.array([np.hypot(g.trunk_rpy[0], g.trunk_rpy[1]) for g in window])
        sole = np.array([g.sole_heights for g in window])
        lf, rf = np.array([g.left_foot for g in window]), np.array([g.right_foot for g in window])
        steps = gait_metrics.find_steps(sole, lf, rf)
        t = np.array([g.t for g in window]) - window[0].t
        step_rows = []
        if self.c.record_steps:
            starts = np.concatenate([[0], steps.index[:-1]])
            for k, (i, i0) in enumerate(zip(steps.index, starts)):
                step_rows.append(dict(step_index=k + 1, t_after_push=float(t[i]), size_x=float(steps.length[k, 0]),
                                      size_y=float(steps.length[k, 1]), duration=float(t[i] - t[i0]),
                                      commanded_x=self.c.walk.step_size,
                                      theta_pitch_e=float(window[i].trunk_rpy[1]),
                                      theta_roll_e=float(window[i].trunk_rpy[0])))
        return PushResult(
            mode=mode, repeat=push.repeat, push_index=push.index, trial_id=self.trial_id, impulse=push.impulse,
            direction=tuple(self.c.push.direction), duration=self.c.push.duration, at_tick=at_tick,
            phase=self.link.phase_at(at_tick), valid=True, fell=fall is not None,
            time_to_fall=None if fall is None else round((fall.tick - at_tick) * CONTROL_DT, 3),
            max_tilt=float(tilt.max()), step_sizes=steps.length.round(4).tolist(), steps=step_rows)

    def _invalid(self, push: PlannedPush) -> PushResult:
        return PushResult(mode=push.mode, repeat=push.repeat, push_index=push.index, trial_id=self.trial_id, impulse=push.impulse,
                          direction=tuple(self.c.push.direction), duration=self.c.push.duration, at_tick=-1,
                          phase=None, valid=False, fell=False, time_to_fall=None, max_tilt=float("nan"),
                          step_sizes=[], steps=[])

    def _record(self, result: PushResult) -> None:
        self.store.write_push(result)
        self.progress.add(result)

    def close(self) -> None:
        self.stop_stack()
        self.live.close()
        self.link.close()
        self.session.close()


def learning_env(c: Campaign) -> dict[str, str]:
    """The learning service's environment for the campaign's [learning] table (services/learning/service.py)."""
    over = c.learning.overrides()
    env = {"BIPED_LEARNING_DIMENSIONS": ",".join(over.pop("dimensions"))}
    if "eta" in over:
        env["BIPED_LEARNING_ETA"] = str(over.pop("eta"))
    if over:
        env["BIPED_LEARNING"] = json.dumps(over)
    return env


def run_campaign(c: Campaign, pending: list[PlannedPush], store: ResultStore, out_dir: Path,
                 workers: int, config: RuntimeConfig | None = None) -> Progress:
    """Run ``pending`` pushes with ``workers`` stacks; rows go to ``store`` as they are measured."""
    config = config or RuntimeConfig.from_env()
    run_dir = out_dir / "logs"
    router = start_router(config, run_dir)
    work: queue.SimpleQueue[Block] = queue.SimpleQueue()
    for block in blocks(pending, workers):
        work.put(block)
    progress = Progress(total=len(pending))
    extra_env = learning_env(c)
    errors: list[BaseException] = []
    live_workers: list[Worker] = []

    def work_loop(index: int) -> None:
        worker = Worker(index, c, config, run_dir, store, progress, extra_env, out_dir / "models")
        live_workers.append(worker)
        try:
            while True:
                try:
                    block = work.get_nowait()
                except queue.Empty:
                    return
                worker.run_block(block)
        except BaseException as exc:  # reported by the caller; the other workers go on
            errors.append(exc)
        finally:
            worker.close()

    threads = [threading.Thread(target=work_loop, args=(i,), daemon=True) for i in range(workers)]
    try:
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    except KeyboardInterrupt:
        for worker in live_workers:
            worker.stop_stack()
        raise
    finally:
        if router is not None:
            stop_pid_file(run_dir / "router.pid")
    if errors:
        raise errors[0]
    return progress
