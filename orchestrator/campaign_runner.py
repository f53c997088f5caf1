"""Runs a campaign's pushes on parallel stacks: services on a bus, or the in-process chain.

The push protocol is ``orchestrator.protocol``; this module provides the service backend
and the two ways to run blocks in parallel:

* services (``run_campaign``): each worker thread owns a LocalStack (robot
  ``<campaign>-w<i>``) on the shared router, its ``ServiceBackend`` talks to it over Zenoh;
  a dead or frozen process is a ``StackFailure`` naming it, seen within ``CHECK_S`` of the
  event flow stopping (a service or the router exited: ``Popen.poll``; stopped: /proc
  state T; frozen: its liveliness token vanishes after the 1 s lease), and a stack
  that is alive but sends nothing for ``STALL_S`` is one too: the push in flight is
  stored as invalid with that reason, the stack restarted. The router this campaign
  started (``RouterKeeper``) is restarted when it dies, at most ``ROUTER_RESTARTS``
  times; then the campaign fails with one line (``CampaignFailed``). Every process is
  leashed (orchestrator.stack): it dies with the orchestrator;
* in process (``run_campaign(..., in_process=True)``): each worker is a process with an
  ``inproc.InProcessBackend``, writing to the same database; at the end of each learning run it
  saves the learner in ``<out>/models/<mode>-r<repeat>``, where the learning service keeps its own.

Both hand the services (or the in-process nodes) the campaign's resolved parameter tree.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing as mp
import multiprocessing.connection
import os
import queue
import sys
import threading
import time
from pathlib import Path

import zenoh

from interfaces import LEARNING_MODES, FallEvent, GroundTruth, PushApplied, SafetyEvent, mode_services
from interfaces.robot import CONTROL_DT
from orchestrator.campaign import Campaign, PlannedPush, learner_folder
from orchestrator.link import Liveliness, RobotLink
from orchestrator.params import service_env
from orchestrator.protocol import Block, StackFailure, blocks, run_block
from orchestrator.results import PushResult, ResultStore, ResultStoreError
from orchestrator.stack import (LocalStack, endpoint_reachable, proc_state, start_router, stop_pid_file,
                               stop_process)
from services.learning.store import ModelStoreError
from services.runtime import health
from services.runtime.config import RuntimeConfig

log = logging.getLogger("biped.campaign")
STALL_S = 15.0  # wall seconds without ground truth = the stack is stuck
TRUTH_WAIT_S = 10.0  # s an attached stack has to show ground truth (two realtime stacks on a 2-core host took over 5 s)
#: a robot gateway's Holds that are not the consequence of a fall: the trial did not run as planned (invalid)
HOLDS_THAT_ARE_NO_FALL = frozenset({"command_timeout", "link_lost", "robot_restarted", "unsafe_targets"})
CHECK_S = 0.1  # s: the processes and liveliness are checked this often while events flow, and after this silence
ROUTER_RESTARTS = 3  # router deaths a campaign recovers from; the next one fails it
START_FAILURES = 3  # consecutive failed stack starts of one worker that fail the campaign
ROUTER_GRACE_S = 2.0  # s to let a dead router's exit show before blaming a service whose token vanished
ATTACH_WAIT_S = 60.0  # s an attached stack may take to have every service of the mode alive


class CampaignFailed(RuntimeError):
    """The campaign cannot go on (the router keeps dying, stacks do not start); the message is one line."""


class RouterKeeper:
    """The campaign's router: started if none listens, restarted when the process it started dies."""

    def __init__(self, config: RuntimeConfig, run_dir: Path) -> None:
        self.config, self.run_dir = config, run_dir
        self.endpoint = config.endpoints[0]
        self.lock = threading.Lock()
        # a router still named in run_dir is a killed orchestrator's (this campaign resumed), dying on its leash:
        # stop it now, or this campaign would connect to it and lose it a moment later
        stop_pid_file(run_dir / "router.pid")
        self.proc = start_router(config, run_dir, leash=True)  # None: a router that this campaign did not start
        self.generation = 0  # +1 per restart: sessions of an older generation are reopened
        self.restarts = 0
        self.deaths: list[str] = []  # why each generation ended, by generation: 'router ... died (pid, exit)'

    def failure(self) -> str | None:
        """'router ... died (pid, exit)' if the router this campaign started has exited, '... stopped
        responding' if it is stopped (SIGSTOP), else None."""
        proc = self.proc
        if proc is not None and proc.poll() is not None:
            return f"router {self.endpoint} died (pid {proc.pid}, exit {proc.returncode})"
        if proc is not None and proc_state(proc.pid) in ("T", "t"):
            return f"router {self.endpoint} stopped responding (pid {proc.pid} is stopped, e.g. SIGSTOP)"
        return None

    def ensure(self) -> int:
        """Restart the router if it died (thread-safe, once per death); its generation. CampaignFailed after
        ``ROUTER_RESTARTS`` restarts, or when a router this campaign did not start is gone."""
        with self.lock:
            dead = self.failure()
            if dead is not None:
                if self.restarts >= ROUTER_RESTARTS:
                    raise CampaignFailed(f"{dead}, after {self.restarts} restarts; giving up")
                log.warning("%s; restarting it (%d of %d)", dead, self.restarts + 1, ROUTER_RESTARTS)
                self.restarts += 1
                stop_process(self.proc, self.run_dir / "router.pid")  # a stopped one still holds the port
                self.proc = None
                try:
                    self.proc = start_router(self.config, self.run_dir, leash=True)
                except RuntimeError as exc:
                    raise CampaignFailed(f"{dead}; restarting it failed: {exc}") from None
                self.deaths.append(dead)
                self.generation += 1
            elif self.proc is None and not endpoint_reachable(self.endpoint):
                raise CampaignFailed(f"router {self.endpoint} is gone (not started by this campaign)")
            return self.generation

    def stop(self) -> None:
        with self.lock:
            if self.proc is not None:
                stop_process(self.proc, self.run_dir / "router.pid")
                self.proc = None


#: which section of the parameter tree each service runs with (services/runtime/params.py digests it)
SERVICE_SECTIONS = {"plant": "sim", "estimation": "estimator", "analytic": "capture_step", "learning": "learner",
                    "motion": "cpg"}


def truth_flows(client, robot: str) -> bool:
    """Whether a GroundTruth of ``robot`` arrives within TRUTH_WAIT_S (campaigns measure from it)."""
    from interfaces import keys

    seen = threading.Event()
    sub = client.session.declare_subscriber(keys.truth(robot), lambda _sample: seen.set())
    try:
        return seen.wait(TRUTH_WAIT_S)
    finally:
        sub.undeclare()


def survey_attached(c: Campaign, robots: list[str], modes: list[str], config: RuntimeConfig) -> str:
    """Check that the running stacks of ``robots`` can measure ``modes`` of ``c`` as it says: every service of
    the modes alive and answering its health, each running the campaign's resolved parameters (the digest in
    its health), no learning mode (an attached learner cannot be reset to zero over the bus). Returns the
    backend description stored with the results, e.g. ``attached r0 (sim plant, realtime)``; CampaignFailed
    (one line) otherwise; also when a stack's plant publishes no ground truth (a robot without motion capture)."""
    from interfaces import LEARNING_MODES, keys
    from orchestrator.stack import BusClient, endpoint_reachable
    from services.runtime.params import digest

    learning = [m for m in modes if m in LEARNING_MODES]
    if learning:
        raise CampaignFailed(f"--attach: {', '.join(learning)} learn from zero, and a running stack's learner cannot "
                             "be reset over the bus; run learning modes without --attach (or --modes without them)")
    if len(set(robots)) != len(robots):
        raise CampaignFailed(f"--attach: a robot is named twice in {','.join(robots)}")
    for robot in robots:
        try:
            keys.alive_all(robot)
        except ValueError as exc:
            raise CampaignFailed(f"--attach: {exc}") from None
    if not endpoint_reachable(config.endpoints[0]):
        raise CampaignFailed(f"--attach: no router on {config.endpoints[0]} (BIPED_ZENOH_CONNECT)")
    needed = sorted({s for m in modes for s in mode_services(m)})
    expected = {s: digest(getattr(c.params, SERVICE_SECTIONS[s])) for s in needed}
    client = BusClient(config)
    described = []
    try:
        for robot in robots:
            missing = client.wait_alive(robot, needed, timeout=5.0)
            if missing:
                raise CampaignFailed(f"--attach: {robot}: {', '.join(sorted(missing))} not alive (needed by "
                                     f"{', '.join(modes)}); `biped status --robot {robot}` shows its stack")
            info = {}
            for name in needed:
                health = client.health(robot, name, timeout=2.0)
                if health is None:
                    raise CampaignFailed(f"--attach: {robot}: {name} does not answer its health")
                reported = health.info.get("params")
                if name == "plant" and health.info.get("plant") == "gateway":
                    reported = expected[name]  # a real robot: no simulator parameters to compare
                if reported != expected[name]:
                    raise CampaignFailed(
                        f"--attach: {robot}: {name} runs other {SERVICE_SECTIONS[name]} parameters than the campaign "
                        f"(digest {reported} vs {expected[name]}): start the stack with the campaign's tree "
                        f"(BIPED_PARAMS from `biped params --json --campaign FILE`) or give the campaign the stack's")
                info[name] = health.info
            plant = info.get("plant", {})
            if not truth_flows(client, robot):
                raise CampaignFailed(f"--attach: {robot}: its plant publishes no ground truth within "
                                     f"{TRUTH_WAIT_S:g} s (a robot without motion capture cannot be measured)")
            described.append(f"{robot} ({plant.get('plant', '?')} plant, {plant.get('timing', '?')})")
    finally:
        client.close()
    return "attached " + ", ".join(described)


def robot_name(c: Campaign, worker: int) -> str:
    """``<campaign>-w<i>``: campaigns sharing one router never share a robot namespace."""
    safe = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in c.name)[:24]
    return f"{safe}-w{worker}"


class Progress:
    """The campaign's progress bar on stderr (tqdm): pushes done of ``total``, with the falls and invalid pushes
    so far; ``done``, ``falls`` and ``invalid`` count the pushes stored by this run."""

    def __init__(self, total: int) -> None:
        from tqdm import tqdm

        self.total = total
        self.done = self.falls = self.invalid = 0
        self.lock = threading.Lock()
        self.bar = tqdm(total=total, desc="pushes", unit="push", file=sys.stderr, dynamic_ncols=True,
                        postfix={"falls": 0, "invalid": 0}, disable=None)  # None: shown on a terminal only

    def add(self, result: PushResult) -> None:
        with self.lock:
            self.show(self.done + 1, self.falls + int(result.fell and result.valid), self.invalid + int(not result.valid))

    def show(self, done: int, falls: int, invalid: int) -> None:
        if (done, falls, invalid) == (self.done, self.falls, self.invalid):
            return
        self.done, self.falls, self.invalid = done, falls, invalid
        self.bar.set_postfix(falls=falls, invalid=invalid, refresh=False)
        self.bar.update(done - self.bar.n)
        if done >= self.total:
            self.bar.close()

    def close(self) -> None:
        self.bar.close()


class PushRecordings:
    """Recordings (Rerun .rrd, orchestrator.recording) of chosen pushes of a campaign: ``<folder>/<mode>-r<repeat>-
    p<push>.rrd``, each from when the push is scheduled (``walk.startup`` or ``push.settle`` s ahead, at most
    ``LEAD_S``) to ``push.window`` + ``TAIL_S`` s after it, or to the end of its trial."""

    LEAD_S = 2.0
    TAIL_S = 1.0

    def __init__(self, c: Campaign, pushes: set[int], folder: Path, info: dict, written: list[Path] | None = None
                 ) -> None:
        self.c, self.pushes, self.folder, self.info = c, pushes, folder, info
        self.open: list = []  # this worker's recordings under way
        self.written: list[Path] = [] if written is None else written  # every worker's finished ones
        self.seen_tick = -1  # the last GroundTruth tick this worker's backend saw

    def for_worker(self) -> "PushRecordings":
        """The recordings of one worker (its own open ones; the finished ones shared)."""
        return PushRecordings(self.c, self.pushes, self.folder, self.info, self.written)

    def scheduled(self, session, robot: str, mode: str, repeat: int, episode: int, push_id: int, at_tick: int) -> None:
        """Start recording the push ``push_id`` of (``mode``, ``repeat``) if it is chosen and not recorded yet."""
        from orchestrator.recording.bus import FileRecording

        path = self.folder / f"{mode}-r{repeat}-p{push_id}.rrd"
        if push_id not in self.pushes or path in self.written or any(r.path == path for r in self.open):
            return
        ticks = (at_tick - round(self.LEAD_S / CONTROL_DT),
                 at_tick + round((self.c.push.window + self.TAIL_S) / CONTROL_DT))
        info = dict(self.info, mode=mode, repeat=repeat, push=push_id, push_tick=at_tick)
        self.open.append(FileRecording(session, robot, path, info, ticks=ticks, episode=episode))

    def poll(self, tick: int | None = None) -> None:
        """Close the recordings whose span ended before ``tick`` (all of them when None: the trial ended), each once
        it has logged what this worker saw of its span."""
        from orchestrator.recording.bus import DRAIN_S

        if tick is not None:
            self.seen_tick = max(self.seen_tick, tick)
        for rec in list(self.open):
            if tick is None or tick > rec.bus.ticks[1]:
                if not rec.bus.wait_logged(min(self.seen_tick, rec.bus.ticks[1]), DRAIN_S):
                    log.warning("recording %s closed %.0f s after its span ended, before it logged all of it",
                                rec.path, DRAIN_S)
                rec.close()
                self.open.remove(rec)
                if rec.bus.recorder.ticks:
                    self.written.append(rec.path)
                else:
                    rec.path.unlink(missing_ok=True)


class BusBackend:
    """The protocol's backend (orchestrator.protocol.Backend) on one robot's stack over the bus: commands out,
    events in, failures seen within ``CHECK_S``. Subclasses say how the stack is made ready (``prepare``), what a
    failure of it is (``_failure``) and how it is given up (``abort``)."""

    def __init__(self, c: Campaign, config: RuntimeConfig, generation: int = 0) -> None:
        self.c = c
        self.config = config
        self.robot = config.robot
        self.episode = 0  # the current episode of the stack's plant
        self.repeat = 0  # the learning run the stack serves (set by ``prepare``)
        self.mode = ""
        self.start_failures = 0
        self.recordings: PushRecordings | None = None
        self._open(generation)

    def _open(self, generation: int) -> None:
        """The backend's bus session, link and liveliness watch (reopened after a router restart)."""
        self.generation = generation
        try:
            self.session = zenoh.open(self.config.zenoh_config("client"))
        except zenoh.ZError as exc:
            raise CampaignFailed(f"{self.robot}: no session with the router {self.config.endpoints[0]}: {exc}") from None
        self.link = RobotLink(self.session, self.robot)
        self.live = Liveliness(self.session, self.robot)
        self.last_event: tuple[str, float] = ("nothing", time.monotonic())  # (what, when: monotonic s)
        self._checked = 0.0

    def _close_session(self) -> None:
        self.live.close()
        self.link.close()
        self.session.close()

    def _failure(self) -> str | None:
        """A dead or frozen part of the stack, in one line, or None."""
        raise NotImplementedError

    def _start_failed(self, exc: BaseException) -> StackFailure:
        """The StackFailure of a stack that did not come up; CampaignFailed after ``START_FAILURES`` in a row."""
        self.start_failures += 1
        if self.start_failures >= START_FAILURES:
            raise CampaignFailed(f"the stack of {self.robot} did not start {self.start_failures} times in a row: "
                                 f"{exc}") from None
        log.warning("%s: detected at start-up", exc)
        return StackFailure(f"stack {self.robot} did not start: {exc}")

    def _started(self) -> None:
        """The stack is up: forget what vanished and what was queued before."""
        self.start_failures = 0
        self.live.reset()
        self.link.drain()
        self.last_event = ("nothing since the stack started", time.monotonic())

    def new_trial(self, mode: str, step_size: float, seed: int, learning: bool = True) -> int:
        if self.recordings is not None:
            self.recordings.poll()
        self.mode = mode
        self.episode += 1
        # the learner learns from the Reset's episode on, not from what the robot steps until the Reset lands
        self.link.command(mode, (step_size, 0.0, 0.0), learning=learning, from_episode=self.episode)
        self.link.reset(seed)
        while True:
            ev = self._event()
            if isinstance(ev, GroundTruth) and ev.episode >= self.episode:
                self.episode = ev.episode
                return ev.tick

    def push(self, push_id: int, at_tick: int, impulse: float, direction: tuple[float, float], duration: float) -> None:
        self.link.push(at_tick, impulse, direction, duration, push_id=push_id)
        if self.recordings is not None:
            self.recordings.scheduled(self.session, self.robot, self.mode, self.repeat, self.episode, push_id, at_tick)

    def next_event(self) -> GroundTruth | FallEvent | PushApplied:
        while True:
            ev = self._event()
            if self.recordings is not None and isinstance(ev, GroundTruth):
                self.recordings.poll(ev.tick)
            if isinstance(ev, SafetyEvent) and ev.episode == self.episode and ev.kind in HOLDS_THAT_ARE_NO_FALL:
                raise StackFailure(f"the robot gateway held the robot: {ev.kind} ({ev.detail})")
            if isinstance(ev, (GroundTruth, FallEvent, PushApplied)) and ev.episode == self.episode:
                return ev

    def phase_at(self, tick: int) -> float | None:
        return self.link.phase_at(tick)

    def _check(self) -> None:
        """StackFailure if a process is dead or frozen; logs how long the event flow had been silent (s): an
        upper bound on the detection time, as a dead process stops the flow."""
        self._checked = time.monotonic()
        dead = self._failure()
        if dead is not None:
            silence = self._checked - self.last_event[1]
            log.warning("%s: detected %.2f s after the last event", dead, silence)
            raise StackFailure(dead)

    def _event(self):
        """The next event; StackFailure when a process is dead or frozen, or after ``STALL_S`` s of silence."""
        if time.monotonic() - self._checked >= CHECK_S:
            self._check()
        deadline = time.monotonic() + STALL_S
        while (ev := self.link.next_event(CHECK_S)) is None:
            self._check()
            if time.monotonic() > deadline:
                what, when = self.last_event
                raise StackFailure(f"stack {self.robot} stalled: no event for {STALL_S:.0f} s, all processes alive "
                                   f"(last seen: {what}, {time.monotonic() - when:.1f} s ago)")
        self.last_event = (f"{type(ev).__name__} tick {getattr(ev, 'tick', '?')} of episode {getattr(ev, 'episode', '?')}",
                           time.monotonic())
        return ev

    def abort(self) -> None:
        """Give up the current stack after a StackFailure."""

    def close(self) -> None:
        self.abort()
        if self.recordings is not None:
            self.recordings.poll()
        self._close_session()


class ServiceBackend(BusBackend):
    """A LocalStack of real service processes that this campaign starts (robot ``<campaign>-w<i>``)."""

    def __init__(self, index: int, campaign: Campaign, config: RuntimeConfig, run_dir: Path, models_dir: Path,
                 router: RouterKeeper | None = None) -> None:
        self.run_dir = run_dir
        self.models_dir = models_dir  # one learning folder per (mode, repeat) below it
        self.params_env = service_env(campaign.params)
        self.router = router
        self.stack: LocalStack | None = None
        super().__init__(campaign, dataclasses.replace(config, robot=robot_name(campaign, index)),
                         router.generation if router else 0)

    def prepare(self, mode: str, repeat: int) -> None:
        """(Re)start the stack unless the running one serves this mode and learning run (and the router, if it
        died); StackFailure if the stack does not come up."""
        services = mode_services(mode)
        self.repeat = repeat
        env = {**self.params_env, "BIPED_SEED": str(self.c.seed),
               "BIPED_LEARNING_DIR": str(learner_folder(self.models_dir, mode, repeat))}
        generation = self.router.ensure() if self.router is not None else self.generation
        if (self.stack is not None and (self.stack.services, self.stack.extra_env) == (services, env)
                and generation == self.generation and self._failure() is None):
            return
        self.abort()
        if generation != self.generation:
            self._close_session()
            self._open(generation)
        self.stack = LocalStack(self.config, services, self.run_dir, env, leash=True)
        try:
            self.stack.start()
        except Exception as exc:  # RuntimeError: not alive in time; zenoh errors: no router to connect to
            self.stack = None
            raise self._start_failed(exc) from None
        self._started()
        self.episode = 0

    def _failure(self) -> str | None:
        """A dead or frozen process of this worker's stack or of the campaign's router, in one line, or None."""
        dead = self._router_death()
        if dead is None and self.stack is not None:
            dead = self.stack.failure()
            if dead is None and self.live.lost:
                # a token vanished while its process runs: a dying router takes every token with it at once, and
                # a killed router can take a while to exit on a loaded machine
                deadline = time.monotonic() + ROUTER_GRACE_S
                while (dead := self._router_death()) is None and time.monotonic() < deadline:
                    time.sleep(0.05)
                dead = dead or self.stack.failure(self.live.lost)
        elif dead is None and self.live.lost:
            dead = f"service {self.live.lost} of {self.robot} died"
        return dead

    def _router_death(self) -> str | None:
        """Why the router of this backend's session died, or None: it is dead now, or another worker already
        restarted it."""
        if self.router is None:
            return None
        dead = self.router.failure()
        if dead is None and self.router.generation != self.generation:
            dead = self.router.deaths[self.generation]
        return dead

    def abort(self) -> None:
        if self.stack is not None:
            self.stack.stop()
            self.stack = None


class AttachedBackend(BusBackend):
    """A stack that is already up (`biped up`, docker compose, a gateway to a robot, another host), found by its
    liveliness and used in its own timing; nothing is started or stopped. A service of the mode that vanishes
    (liveliness, 1 s lease) is a StackFailure; the next ``prepare`` waits up to ``ATTACH_WAIT_S`` for the stack
    to be whole again (a restart policy bringing a container back)."""

    def __init__(self, campaign: Campaign, config: RuntimeConfig) -> None:
        self.services: tuple[str, ...] = ()
        self.ready = False
        super().__init__(campaign, config)

    def prepare(self, mode: str, repeat: int) -> None:
        services = mode_services(mode)
        self.repeat = repeat
        if self.ready and services == self.services and self._failure() is None:
            return
        self.services, self.ready = services, False
        deadline = time.monotonic() + ATTACH_WAIT_S
        while set(services) - self.live.alive and time.monotonic() < deadline:
            time.sleep(CHECK_S)
        missing = sorted(set(services) - self.live.alive)
        if missing:
            raise self._start_failed(RuntimeError(f"{', '.join(missing)} not alive after {ATTACH_WAIT_S:.0f} s"))
        self._started()
        # the plant's current episode from its health, which it answers whether ground truth flows or not
        plant = health.ask(self.session, self.robot, "plant", timeout=2.0)
        if plant is None:
            raise self._start_failed(RuntimeError("its plant does not answer its health"))
        self.episode = int(plant.info.get("episode") or 0)
        self.ready = True

    def _failure(self) -> str | None:
        gone = [name for name in self.live.vanished if name in self.services]
        return f"service {gone[0]} of attached stack {self.robot} vanished (liveliness)" if gone else None

    def abort(self) -> None:
        self.ready = False


def run_campaign(c: Campaign, pending: list[PlannedPush], store: ResultStore, out_dir: Path, workers: int,
                 config: RuntimeConfig | None = None, in_process: bool = False,
                 attach: list[str] | None = None, record: PushRecordings | None = None) -> Progress:
    """Run ``pending`` pushes with ``workers`` parallel stacks (or on the running stacks of the ``attach`` robots,
    one worker each); rows go to ``store`` as they are measured; ``record`` records chosen pushes (bus stacks).
    The work blocks are the file's (``c.workers``), whatever the number of workers that runs them."""
    work = blocks(pending, c.workers)
    progress = Progress(total=len(pending))
    config = config or RuntimeConfig.from_env()

    def recording(backend: BusBackend) -> BusBackend:
        backend.recordings = record.for_worker() if record is not None else None
        return backend

    try:
        if in_process:
            _run_in_processes(c, work, store, workers, progress)
        elif attach:
            _run_on_threads(c, work, store, len(attach), progress,
                            lambda i: recording(AttachedBackend(c, dataclasses.replace(config, robot=attach[i]))))
        else:
            router = RouterKeeper(config, out_dir / "logs")
            try:
                _run_on_threads(c, work, store, workers, progress,
                                lambda i: recording(ServiceBackend(i, c, config, out_dir / "logs", out_dir / "models",
                                                                   router)), router.ensure)
            finally:
                router.stop()
    finally:
        progress.close()
    return progress


def _run_on_threads(c: Campaign, work: list[Block], store: ResultStore, workers: int, progress: Progress,
                    make_backend, before=lambda: None) -> None:
    """Blocks from a shared queue, one thread per worker, each with its backend ``make_backend(index)``
    (``before()`` runs first in each thread); the first error (a CampaignFailed before others) is re-raised."""
    todo: queue.SimpleQueue[Block] = queue.SimpleQueue()
    for block in work:
        todo.put(block)
    errors: list[BaseException] = []
    backends: list[BusBackend] = []

    def work_loop(index: int) -> None:
        backend = None
        try:
            before()
            backend = make_backend(index)
            backends.append(backend)
            while not errors:
                try:
                    block = todo.get_nowait()
                except queue.Empty:
                    return
                run_block(c, block, backend, store, index, progress.add)
        except BaseException as exc:  # reported by the caller; the other workers stop at their next block
            errors.append(exc)
        finally:
            if backend is not None:
                try:
                    backend.close()
                except Exception as exc:  # a session on a dead router: the processes are stopped already
                    log.warning("worker %d: closing its bus session: %s", index, exc)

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
    if errors:
        raise next((e for e in errors if isinstance(e, CampaignFailed)), errors[0])


def _in_process_worker(c: Campaign, todo, faults, db_dir: str, index: int) -> None:
    """One worker process: blocks from ``todo`` on its own in-process stack, rows into the shared database; a
    database fault goes to ``faults`` as its one-line message (exit 2)."""
    from orchestrator.inproc import InProcessBackend

    _exit_with_parent()
    try:
        store = ResultStore(Path(db_dir))
        backend = InProcessBackend(c, robot=robot_name(c, index))
        try:
            while (block := todo.get()) is not None:
                run_block(c, block, backend, store, index)
                if block.pushes[0].mode in LEARNING_MODES:
                    _save_learner(backend, Path(db_dir) / "models")
        finally:
            store.close()
    except ResultStoreError as exc:
        faults.put(f"worker {index}: {exc}")
        sys.exit(2)


def _save_learner(backend, models_dir: Path) -> None:
    """Keep what an in-process learning run learned, as the learning service keeps its own (a fault is logged:
    the pushes are stored already)."""
    try:
        folder = backend.save_learner(models_dir)
    except (ModelStoreError, OSError) as exc:
        log.warning("%s: the learner was not saved: %s", backend.robot, exc)
        return
    if folder is not None:
        log.info("%s: learner saved in %s", backend.robot, folder)


def _exit_with_parent() -> None:
    """In a spawned worker: exit as soon as the orchestrator process has ended, however it ended (SIGTERM and
    SIGKILL run no clean-up that would stop the workers); what the worker stored stays stored."""
    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        mp.connection.wait([parent.sentinel])
        os._exit(75)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _run_in_processes(c: Campaign, work: list[Block], store: ResultStore, workers: int, progress: Progress) -> None:
    ctx = mp.get_context("spawn")
    todo, faults = ctx.Queue(), ctx.Queue()
    for block in work:
        todo.put(block)
    n = min(workers, len(work))
    for _ in range(n):
        todo.put(None)
    procs = [ctx.Process(target=_in_process_worker, args=(c, todo, faults, str(store.path.parent), i))
             for i in range(n)]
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
        reasons = []
        while not faults.empty():
            reasons.append(faults.get())
        raise CampaignFailed("; ".join(reasons) if reasons else
                             f"{len(failed)} in-process worker(s) failed (exit codes {failed}); see the log above")
