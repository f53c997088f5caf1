"""Runs a campaign's pushes on parallel stacks: services on a bus, or the in-process chain.

The push protocol is ``orchestrator.protocol``; this module provides the service backend
and the two ways to run blocks in parallel:

* services (``run_campaign``): each worker thread owns a LocalStack (robot
  ``<campaign>-w<i>``) on the shared router, its ``ServiceBackend`` talks to it over Zenoh;
  a service that dies (its liveliness token vanishes) or a stack that stalls is a
  ``StackFailure``: the push in flight is stored as invalid, the stack restarted;
* in process (``run_campaign(..., in_process=True)``): each worker is a process with an
  ``inproc.InProcessBackend``, writing to the same database.

Both hand the services (or the in-process nodes) the campaign's resolved parameter tree.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing as mp
import queue
import sys
import threading
import time
from pathlib import Path

import zenoh

from interfaces import FallEvent, GroundTruth, mode_services
from orchestrator.campaign import Campaign, PlannedPush
from orchestrator.link import Liveliness, RobotLink
from orchestrator.params import service_env
from orchestrator.protocol import Block, StackFailure, blocks, run_block
from orchestrator.results import PushResult, ResultStore
from orchestrator.stack import LocalStack, start_router, stop_pid_file
from services.runtime.config import RuntimeConfig

log = logging.getLogger("biped.campaign")
STALL_S = 15.0  # wall seconds without ground truth = the stack is stuck


def robot_name(c: Campaign, worker: int) -> str:
    """``<campaign>-w<i>``: campaigns sharing one router never share a robot namespace."""
    safe = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in c.name)[:24]
    return f"{safe}-w{worker}"


@dataclasses.dataclass
class Progress:
    """The progress line on stderr."""

    total: int
    done: int = 0
    falls: int = 0
    invalid: int = 0
    started: float = dataclasses.field(default_factory=time.monotonic)
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)

    def add(self, result: PushResult) -> None:
        with self.lock:
            self.show(self.done + 1, self.falls + int(result.fell and result.valid), self.invalid + int(not result.valid))

    def show(self, done: int, falls: int, invalid: int) -> None:
        if (done, falls, invalid) == (self.done, self.falls, self.invalid):
            return
        self.done, self.falls, self.invalid = done, falls, invalid
        eta = (time.monotonic() - self.started) / max(done, 1) * (self.total - done)
        sys.stderr.write(f"\r[{'#' * (30 * done // self.total):<30}] {done}/{self.total} pushes, "
                         f"{falls} falls, {invalid} invalid, ETA {eta / 60:5.1f} min ")
        if done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


class ServiceBackend:
    """The protocol's backend on a LocalStack of real service processes (orchestrator.protocol.Backend)."""

    def __init__(self, index: int, campaign: Campaign, config: RuntimeConfig, run_dir: Path, models_dir: Path) -> None:
        self.c = campaign
        self.config = dataclasses.replace(config, robot=robot_name(campaign, index))
        self.robot = self.config.robot
        self.run_dir = run_dir
        self.models_dir = models_dir  # one learning folder per (mode, repeat) below it
        self.params_env = service_env(campaign.params)
        self.stack: LocalStack | None = None
        self.session = zenoh.open(self.config.zenoh_config("client"))
        self.link = RobotLink(self.session, self.robot)
        self.live = Liveliness(self.session, self.robot)
        self.episode = 0

    def prepare(self, mode: str, repeat: int) -> None:
        """(Re)start the stack unless the running one serves this mode and learning run."""
        services = mode_services(mode)
        env = {**self.params_env, "BIPED_SEED": str(self.c.seed),
               "BIPED_LEARNING_DIR": str(self.models_dir / f"{mode}-r{repeat}")}
        if self.stack is not None and (self.stack.services, self.stack.extra_env) == (services, env) and not self.live.lost:
            return
        self.abort()
        self.stack = LocalStack(self.config, services, self.run_dir, env)
        self.stack.start()
        self.live.lost = None
        self.link.drain()
        self.episode = 0

    def new_trial(self, mode: str, step_size: float, seed: int) -> int:
        self.link.command(mode, (step_size, 0.0, 0.0), learning=True)
        self.link.reset(seed)
        self.episode += 1
        while True:
            ev = self._event()
            if isinstance(ev, GroundTruth) and ev.episode >= self.episode:
                self.episode = ev.episode
                return ev.tick

    def push(self, push_id: int, at_tick: int, impulse: float, direction: tuple[float, float], duration: float) -> None:
        self.link.push(at_tick, impulse, direction, duration, push_id=push_id)

    def next_event(self) -> GroundTruth | FallEvent:
        while True:
            ev = self._event()
            if isinstance(ev, (GroundTruth, FallEvent)) and ev.episode == self.episode:
                return ev

    def phase_at(self, tick: int) -> float | None:
        return self.link.phase_at(tick)

    def _event(self):
        if self.live.lost:
            raise StackFailure(f"service {self.live.lost} of {self.robot} died")
        ev = self.link.next_event(STALL_S)
        if ev is None:
            raise StackFailure(f"stack {self.robot} stalled (no ground truth for {STALL_S:.0f} s)")
        return ev

    def abort(self) -> None:
        if self.stack is not None:
            self.stack.stop()
            self.stack = None

    def close(self) -> None:
        self.abort()
        self.live.close()
        self.link.close()
        self.session.close()


def run_campaign(c: Campaign, pending: list[PlannedPush], store: ResultStore, out_dir: Path, workers: int,
                 config: RuntimeConfig | None = None, in_process: bool = False) -> Progress:
    """Run ``pending`` pushes with ``workers`` parallel stacks; rows go to ``store`` as they are measured."""
    work = blocks(pending, workers)
    progress = Progress(total=len(pending))
    if in_process:
        _run_in_processes(c, work, store, workers, progress)
    else:
        _run_on_services(c, work, store, out_dir, workers, config or RuntimeConfig.from_env(), progress)
    return progress


def _run_on_services(c: Campaign, work: list[Block], store: ResultStore, out_dir: Path, workers: int,
                     config: RuntimeConfig, progress: Progress) -> None:
    run_dir = out_dir / "logs"
    router = start_router(config, run_dir)
    todo: queue.SimpleQueue[Block] = queue.SimpleQueue()
    for block in work:
        todo.put(block)
    errors: list[BaseException] = []
    backends: list[ServiceBackend] = []

    def work_loop(index: int) -> None:
        backend = ServiceBackend(index, c, config, run_dir, out_dir / "models")
        backends.append(backend)
        try:
            while True:
                try:
                    block = todo.get_nowait()
                except queue.Empty:
                    return
                run_block(c, block, backend, store, index, progress.add)
        except BaseException as exc:  # reported by the caller; the other workers go on
            errors.append(exc)
        finally:
            backend.close()

    threads = [threading.Thread(target=work_loop, args=(i,), daemon=True) for i in range(workers)]
    try:
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    except KeyboardInterrupt:
        for backend in backends:
            backend.abort()
        raise
    finally:
        if router is not None:
            stop_pid_file(run_dir / "router.pid")
    if errors:
        raise errors[0]


def _in_process_worker(c: Campaign, todo, db_dir: str, index: int) -> None:
    """One worker process: blocks from ``todo`` on its own in-process stack, rows into the shared database."""
    from orchestrator.inproc import InProcessBackend

    store = ResultStore(Path(db_dir))
    backend = InProcessBackend(c, robot=robot_name(c, index))
    try:
        while (block := todo.get()) is not None:
            run_block(c, block, backend, store, index)
    finally:
        store.close()


def _run_in_processes(c: Campaign, work: list[Block], store: ResultStore, workers: int, progress: Progress) -> None:
    ctx = mp.get_context("spawn")
    todo = ctx.Queue()
    for block in work:
        todo.put(block)
    n = min(workers, len(work))
    for _ in range(n):
        todo.put(None)
    procs = [ctx.Process(target=_in_process_worker, args=(c, todo, str(store.path.parent), i)) for i in range(n)]
    before = store.counts()
    for p in procs:
        p.start()
    try:
        while any(p.is_alive() for p in procs):
            time.sleep(0.5)
            progress.show(*(now - was for now, was in zip(store.counts(), before)))
    except KeyboardInterrupt:
        for p in procs:
            p.terminate()
        raise
    progress.show(*(now - was for now, was in zip(store.counts(), before)))
    failed = [p.exitcode for p in procs if p.exitcode != 0]
    if failed:
        raise RuntimeError(f"{len(failed)} in-process worker(s) failed (exit codes {failed}); see the log above")
