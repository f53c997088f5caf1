"""The push protocol of a campaign, one implementation for every backend.

Work is split into blocks (``blocks``): a learning mode is one block per repeat (one
learner learns online through all its pushes, from zero); any other mode's pushes of a
repeat are split into the file's ``workers`` blocks (push ``index`` into block ``index %
workers``), however many workers then run them (``--workers``, the robots of ``--attach``):
the blocks, and so the trials, are a function of the file. A block cut short cannot go on
in the same trials, so ``--resume`` replays it from its first push (``campaign_cli.
discard_cut_short``). ``run_block`` measures a block's pushes in order on one ``Backend``:

* a trial starts with a Reset seeded by ``trial_seed`` (a function of the campaign seed and
  the block, not of which worker runs it when: a re-run measures the same trials);
* the first push of a trial comes ``walk.startup`` s after the trial's first tick, the next
  one ``push.settle`` s after a survived push, each plus its planned random ``delay``;
  the following push is scheduled before the current one is watched, so it reaches the
  plant in time however far the orchestrator lags behind a fast lockstep plant (the Reset
  drops it if the current push fells the robot);
* the outcome: a fall within ``push.window`` s of the push, else survived; a fall ends
  the trial, the next push gets a new one;
* a push is measured only with the plant's acknowledgement (PushApplied) of exactly the
  planned push (id, impulse, direction, tick); without it the push did not happen as
  planned and is stored invalid with the reason;
* a fall before the push's tick (walking) retries the same push in a new trial, at most
  ``MAX_UNPUSHED_FALLS`` times; after that, and when the backend fails (``StackFailure``:
  a service died, the stack stalled), the push is stored as invalid;
* each push is stored at once, exactly once (valid or not);
* a learning run with ``[explore] duration`` first walks that long without pushes, in trials
  of ``explore.trial`` s (a fall ends one sooner, the next starts with a new Reset), learning
  while its learner disturbs its own steps (``[params.learner.explore]``); each such trial is
  stored (``ResultStore.write_exploration``). With ``learn_from_pushes = false`` the learner is
  frozen from the first measured push on. A stack failure while exploring stores the run's pushes
  invalid (``--resume`` replays the run, exploration included);
* a learning run with ``[train] pushes`` then learns from that many training pushes
  (``campaign.plan_training``: their own impulses, delays and trial seeds), measured as above and
  stored apart (``ResultStore.write_training_push``), before its first measured push; a
  ``--resume`` that replays the run trains again.

Lockstep makes a trial a function of its seed and its pushes, so the two backends
(services on a bus: ``campaign_runner.ServiceBackend``; the in-process chain:
``inproc.InProcessBackend``) store the same outcomes for the same campaign.
"""

from __future__ import annotations

import logging
from typing import NamedTuple, Protocol

import numpy as np

from interfaces import LEARNING_MODES, FallEvent, GroundTruth, PushApplied
from interfaces.robot import CONTROL_DT
from orchestrator import gait_metrics
from orchestrator.campaign import TRAIN_STREAM, Campaign, PlannedPush, plan_training
from orchestrator.results import PushResult, ResultStore

log = logging.getLogger("biped.campaign")
MAX_UNPUSHED_FALLS = 3  # falls before a push is even applied; then the push is invalid
EXPLORE_STREAM = 1_000_003  # seed-sequence word that sets exploration trial seeds apart from push trial seeds


class StackFailure(RuntimeError):
    """A service of the stack died or the stack stalled."""


class Backend(Protocol):
    """A stack the protocol can push: services on a bus or the in-process chain."""

    robot: str

    def prepare(self, mode: str, repeat: int) -> None:
        """Make the stack serve ``mode`` with the learner of run ``repeat`` (from zero the first time)."""

    def new_trial(self, mode: str, step_size: float, seed: int, learning: bool = True) -> int:
        """Command ``mode`` walking at ``step_size`` (m/step) with the learner learning or frozen, Reset with
        ``seed``; the new episode's first tick."""

    def push(self, push_id: int, at_tick: int, impulse: float, direction: tuple[float, float], duration: float) -> None:
        """Schedule a push of ``impulse`` N s over ``duration`` s at plant tick ``at_tick``."""

    def next_event(self) -> GroundTruth | FallEvent | PushApplied:
        """The next ground truth, fall or push acknowledgement of the current episode, in plant order;
        StackFailure if none comes."""

    def phase_at(self, tick: int) -> float | None:
        """The CPG's gait phase (rad) at a recent tick, if known."""

    def abort(self) -> None:
        """Give up the current stack after a StackFailure (the next ``prepare`` starts a fresh one)."""


def to_ticks(seconds: float) -> int:
    """A campaign time (s) in control ticks."""
    return int(round(seconds / CONTROL_DT))


class Block(NamedTuple):
    """Pushes one worker measures in order on one stack; ``part`` numbers the blocks of a (mode, repeat)."""

    part: int
    pushes: list[PlannedPush]


def block_parts(mode: str, parts: int) -> int:
    """How many blocks a (mode, repeat) is split into: one for a learning run, else ``parts`` (the file's
    ``workers``)."""
    return 1 if mode in LEARNING_MODES else parts


def blocks(pushes: list[PlannedPush], parts: int) -> list[Block]:
    """The work blocks of the pending pushes (module docstring: ``parts`` is the campaign file's ``workers``):
    push ``index`` of a (mode, repeat) is in block ``index % block_parts(mode, parts)``, whichever of its
    pushes are pending. The learning runs, which cannot be split, come first, so that the other workers
    share the rest meanwhile."""
    out: list[Block] = []
    for mode, repeat in dict.fromkeys((p.mode, p.repeat) for p in pushes):
        n = block_parts(mode, parts)
        for part in range(n):
            chunk = [p for p in pushes if (p.mode, p.repeat) == (mode, repeat) and p.index % n == part]
            if chunk:
                out.append(Block(part, chunk))
    return sorted(out, key=lambda b: b.pushes[0].mode not in LEARNING_MODES)


def trial_seed(c: Campaign, repeat: int, part: int, trial: int) -> int:
    """The plant seed of a block's ``trial``-th trial (module docstring); every mode gets the same seeds."""
    return int(np.random.SeedSequence([c.seed, repeat, part, trial]).generate_state(1)[0])


def train_seed(c: Campaign, repeat: int, trial: int) -> int:
    """The plant seed of a learning run's ``trial``-th training trial (not any measured push's trial)."""
    return trial_seed(c, repeat, TRAIN_STREAM, trial)


def explore_seed(c: Campaign, repeat: int, trial: int) -> int:
    """The plant seed of a learning run's ``trial``-th exploration trial (not any push trial's)."""
    return trial_seed(c, repeat, EXPLORE_STREAM, trial)


class RecentPhases:
    """The CPG gait phase (rad) of the most recent ticks, by tick. The protocol asks for a push's phase once
    its outcome window (at most 30 s) is over, so at least 30 s of ticks are kept; the oldest received go
    first (a restarted stack counts its ticks from 0 again: ``clear`` then)."""

    KEEP = 3000  # ticks always kept (30 s)
    SLACK = 1000  # ticks dropped at once when the memory is full

    def __init__(self) -> None:
        self._by_tick: dict[int, float] = {}

    def add(self, tick: int, phase: float) -> None:
        self._by_tick[tick] = phase
        if len(self._by_tick) > self.KEEP + self.SLACK:
            for old in list(self._by_tick)[:self.SLACK]:
                del self._by_tick[old]

    def get(self, tick: int) -> float | None:
        return self._by_tick.get(tick)

    def clear(self) -> None:
        self._by_tick.clear()


def until_fall(truth: list[GroundTruth], fall: FallEvent | None) -> list[GroundTruth]:
    """The ground truth up to the fall tick: the FallEvent may arrive after later ground truth."""
    return truth if fall is None else [g for g in truth if g.tick <= fall.tick]


def run_block(c: Campaign, block: Block, backend: Backend, store: ResultStore, worker: int = 0,
              on_result=None) -> None:
    """Measure the pushes of one block in order on ``backend``, each stored exactly once (valid or not);
    ``on_result(result)`` sees every stored push."""
    mode, repeat = block.pushes[0].mode, block.pushes[0].repeat

    def record(result: PushResult) -> None:
        store.write_push(result)
        if on_result is not None:
            on_result(result)

    if mode in LEARNING_MODES and c.explore.duration > 0:
        failure = explore(c, mode, repeat, backend, store, worker)
        if failure is not None:
            for push in block.pushes:
                record(invalid(c, push, 0, f"stack failure while exploring: {failure}"))
            return
    if mode in LEARNING_MODES and c.train.pushes > 0:
        store.discard_training(mode, repeat)  # an earlier attempt's, cut short
        push_loop(c, plan_training(c, mode, repeat), backend, store, worker, True,
                  lambda trial: train_seed(c, repeat, trial), store.write_training_push)
    push_loop(c, block.pushes, backend, store, worker, c.explore.learn_from_pushes,
              lambda trial: trial_seed(c, repeat, block.part, trial), record)


def push_loop(c: Campaign, pushes: list[PlannedPush], backend: Backend, store: ResultStore, worker: int,
              learning: bool, seed_of, record) -> None:
    """Measure ``pushes`` of one (mode, repeat) in order (module docstring), the learner learning or frozen;
    the ``trial``-th trial is Reset with ``seed_of(trial)``, each result goes to ``record``."""
    mode = pushes[0].mode
    trial_id = 0
    earliest: int | None = None  # None: the next push needs a fresh trial first
    sent_ahead: tuple[int, int] | None = None  # (push index, tick) of a push already sent to the plant
    trials = 0
    for k, push in enumerate(pushes):
        following = pushes[k + 1] if k + 1 < len(pushes) else None
        unpushed_falls = 0
        while True:
            try:
                if earliest is None:
                    backend.prepare(mode, push.repeat)
                    seed = seed_of(trials)
                    trials += 1
                    first = backend.new_trial(mode, c.walk.step_size, seed, learning)
                    trial_id = store.new_trial(worker, backend.robot, mode, seed)
                    earliest = first + to_ticks(c.walk.startup)
                    sent_ahead = None  # the reset dropped whatever was pending
                at_tick = earliest + to_ticks(push.delay)
                if sent_ahead != (push.index, at_tick):
                    _send(c, backend, push, at_tick)
                if following is not None:
                    ahead = at_tick + to_ticks(c.push.settle) + to_ticks(following.delay)
                    sent_ahead = (following.index, ahead)
                    _send(c, backend, following, ahead)
                window, fall, applied = _watch(c, backend, at_tick)
            except StackFailure as exc:
                log.warning("push %s/r%d/%d invalid: %s; restarting the stack", mode, push.repeat, push.index, exc)
                store.note_failure(trial_id, str(exc))
                record(invalid(c, push, trial_id, f"stack failure: {exc}"))
                backend.abort()
                earliest = None
                break
            if window is None:  # fell walking, before the push: a new trial, the same push
                log.warning("%s/r%d/%d: fell before the push (%d of %d allowed)", mode, push.repeat, push.index,
                            unpushed_falls + 1, MAX_UNPUSHED_FALLS)
                store.mark_walking_fall(trial_id)
                earliest = None
                unpushed_falls += 1
                if unpushed_falls < MAX_UNPUSHED_FALLS:
                    continue
                result = invalid(c, push, trial_id, f"fell walking before the push {MAX_UNPUSHED_FALLS} times")
            elif (problem := ack_problem(c, push, at_tick, applied)) is not None:
                log.warning("push %s/r%d/%d invalid: %s", mode, push.repeat, push.index, problem)
                result = invalid(c, push, trial_id, problem)
            else:
                result = measured(c, push, trial_id, at_tick, window, fall, backend.phase_at(at_tick))
            record(result)
            earliest = result.at_tick + to_ticks(c.push.settle) if result.valid and not result.fell else None
            break


def explore(c: Campaign, mode: str, repeat: int, backend: Backend, store: ResultStore, worker: int) -> str | None:
    """The self-exploration of a learning run before its first push (module docstring): trials without
    pushes, learning, until ``explore.duration`` s are walked; None, or why the stack failed."""
    walked, trials = 0.0, 0
    store.discard_explorations(mode, repeat)  # an earlier attempt's, cut short
    while walked < c.explore.duration:
        backend.prepare(mode, repeat)
        seed = explore_seed(c, repeat, trials)
        trials += 1
        first = backend.new_trial(mode, c.walk.step_size, seed, learning=True)
        trial_id = store.new_trial(worker, backend.robot, mode, seed)
        end = first + max(1, to_ticks(min(c.explore.trial, c.explore.duration - walked)))
        last, fall = first, None
        try:
            while fall is None and last < end:
                ev = backend.next_event()
                if isinstance(ev, FallEvent):
                    fall = ev
                elif isinstance(ev, GroundTruth):
                    last = ev.tick
        except StackFailure as exc:
            log.warning("%s/r%d: stack failure while exploring: %s", mode, repeat, exc)
            store.note_failure(trial_id, str(exc))
            backend.abort()
            return str(exc)
        trial_walked = max(1, (fall.tick if fall is not None else last) - first) * CONTROL_DT
        walked += trial_walked
        store.write_exploration(mode, repeat, trial_id, round(trial_walked, 3), fall is not None)
    return None


def _send(c: Campaign, backend: Backend, push: PlannedPush, at_tick: int) -> None:
    backend.push(push.index, at_tick, push.impulse, tuple(c.push.direction), c.push.duration)


def _watch(c: Campaign, backend: Backend, at_tick: int
           ) -> tuple[list[GroundTruth] | None, FallEvent | None, list[PushApplied]]:
    """The ground truth of the outcome window of the push at ``at_tick``, its fall (if any) and the push
    acknowledgements seen meanwhile; (None, fall, acks) if the robot fell before the push."""
    end = at_tick + to_ticks(c.push.window)
    window: list[GroundTruth] = []
    fall: FallEvent | None = None
    applied: list[PushApplied] = []
    while True:
        ev = backend.next_event()
        if isinstance(ev, PushApplied):
            applied.append(ev)
        elif isinstance(ev, FallEvent):
            if ev.tick < at_tick:
                return None, ev, applied
            fall = ev
        elif ev.tick >= at_tick:
            window.append(ev)
            if ev.tick >= end or (fall is not None and ev.tick >= fall.tick):
                return until_fall(window, fall), fall, applied


def ack_problem(c: Campaign, push: PlannedPush, at_tick: int, applied: list[PushApplied]) -> str | None:
    """Why the plant's acknowledgements do not show the planned push applied as planned, or None."""
    mine = [a for a in applied if a.push_id == push.index]
    if not mine:
        return "the plant did not acknowledge the push (refused or not applied)"
    if len(mine) > 1:
        return f"the plant applied the push {len(mine)} times"
    a = mine[0]
    d = np.asarray(c.push.direction, dtype=float)
    d = d / np.linalg.norm(d)
    if a.tick != at_tick or a.impulse != push.impulse or a.duration != c.push.duration \
            or not np.allclose(a.direction, d, atol=1e-9):
        return (f"applied {a.impulse} N s along {a.direction} at tick {a.tick} for {a.duration} s, planned "
                f"{push.impulse} N s along {d.round(6).tolist()} at tick {at_tick} for {c.push.duration} s")
    return None


def measured(c: Campaign, push: PlannedPush, trial_id: int, at_tick: int, window: list[GroundTruth],
             fall: FallEvent | None, phase: float | None) -> PushResult:
    """The stored row of a push whose outcome window was watched."""
    tilt = np.array([np.hypot(g.trunk_rpy[0], g.trunk_rpy[1]) for g in window])
    steps = gait_metrics.steps_of(window)
    t = np.array([g.t for g in window]) - window[0].t
    step_rows = []
    if c.record_steps:
        starts = np.concatenate([[0], steps.index[:-1]])
        for k, (i, i0) in enumerate(zip(steps.index, starts)):
            step_rows.append(dict(step_index=k + 1, t_after_push=float(t[i]), size_x=float(steps.length[k, 0]),
                                  size_y=float(steps.length[k, 1]), duration=float(t[i] - t[i0]),
                                  commanded_x=c.walk.step_size, theta_pitch_e=float(window[i].trunk_rpy[1]),
                                  theta_roll_e=float(window[i].trunk_rpy[0])))
    return PushResult(
        mode=push.mode, repeat=push.repeat, push_index=push.index, trial_id=trial_id, impulse=push.impulse,
        direction=tuple(c.push.direction), duration=c.push.duration, at_tick=at_tick, phase=phase, valid=True,
        fell=fall is not None, time_to_fall=None if fall is None else round((fall.tick - at_tick) * CONTROL_DT, 3),
        max_tilt=float(tilt.max()), step_sizes=steps.length.round(4).tolist(), steps=step_rows)


def invalid(c: Campaign, push: PlannedPush, trial_id: int, reason: str) -> PushResult:
    """The stored row of a push that was not measured, and why."""
    return PushResult(mode=push.mode, repeat=push.repeat, push_index=push.index, trial_id=trial_id,
                      impulse=push.impulse, direction=tuple(c.push.direction), duration=c.push.duration, at_tick=-1,
                      phase=None, valid=False, fell=False, time_to_fall=None, max_tilt=float("nan"),
                      step_sizes=[], steps=[], reason=reason)
