"""The whole control chain in one process, without the bus: the same nodes the services wrap.

Every message still goes through the codec (encode, then decode), so what runs
here is exactly what the services exchange.

plant (SimPlant) -> estimation (EstimationNode) -> analytic (AnalyticNode) and
learning (LearningNode; each step's update made at once and swapped in at its due tick, as in lockstep) -> motion
(MotionNode) -> plant, tick by tick, exactly the lockstep order. Built from one
``StackParams`` tree, as the services are. ``InProcessBackend`` runs the campaign
protocol (orchestrator/protocol.py) on it: `biped campaign run FILE --in-process`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

from interfaces import (FallEvent, FootstepPlan, GroundTruth, JointTargets, LearnedOffsets, Push, PushApplied,
                        StepEvent, WalkCommand, decode, encode, mode_uses)
from interfaces.robot import CONTROL_DT
from orchestrator.campaign import Campaign, learner_folder
from orchestrator.params import StackParams
from orchestrator.protocol import RecentPhases, StackFailure
from orchestrator.trial import PushSpec, Recording
from plant.sim.service import SimPlant
from services.analytic.service import AnalyticNode
from services.estimation.service import EstimationNode
from services.learning.learner import WalkLearner
from services.learning.service import LearningNode, UpdateJob, step_ends
from services.learning.store import ModelStore
from services.motion.service import MotionNode

#: what a tick gives the caller: the controllers' outputs of that tick
TickHook = Callable[[int, FootstepPlan | None, LearnedOffsets | None], None]


class Tick(NamedTuple):
    """One control tick of the chain: the ground truth after it, the fall it detected, the joint targets
    it applied, the step the estimator ended on it (or None) and the pushes the plant applied on it."""

    truth: GroundTruth
    fall: FallEvent | None
    targets: JointTargets
    step: StepEvent | None
    applied: list[PushApplied]


def wire(msg):
    """The message as the receiver sees it: through the codec."""
    return decode(encode(msg), type(msg))


@dataclass
class InProcessStack:
    """One robot's chain in process; ``learning`` False freezes the learner (it still answers)."""

    mode: str = "open_loop"
    step_size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    params: StackParams = field(default_factory=StackParams)
    learning: bool = True

    def __post_init__(self) -> None:
        p = self.params
        self.plant = SimPlant(p.sim, 0)
        self.estimation = EstimationNode(p.estimator)
        self.analytic = AnalyticNode(p.capture_step)
        self.motion = MotionNode(p.cpg)
        self.learner = WalkLearner(p.learner)
        self.learning_node = LearningNode(p.learner, copy.deepcopy(self.learner.models))
        self.set_command(self.mode, self.step_size, self.learning)

    def set_command(self, mode: str, step_size: tuple[float, float, float], learning: bool = True) -> None:
        """What a WalkCommand on the bus does: the mode and the step size (m/step, m/step, rad/step) from the
        next tick."""
        self.mode, self.step_size, self.learning = mode, tuple(step_size), learning
        self.command = WalkCommand(tick=0, t=0.0, mode=mode, step_size=list(step_size), learning=learning)

    def _learn(self, job: UpdateJob | None) -> None:
        """The update the service's worker makes, done at once; the node swaps a copy of the models in at
        the job's due tick, as the learning service does in lockstep."""
        if job is not None:
            seq = self.learning_node.expect(job)
            self.learner.step_end(job.samples, *step_ends(job.event, self.params.learner.gradient.foot_separation))
            self.learning_node.deliver(seq, copy.deepcopy(self.learner.models), self.learner.n_updates)

    def reset(self, seed: int) -> GroundTruth:
        """A Reset with ``seed``, applied at the end of the next tick as the plant service does; the new
        episode's first ground truth."""
        self.plant.request_reset(seed)
        self.plant.advance(np.asarray(self.plant.sim.sense().joint_pos))
        return self.plant.ground_truth()

    def request_push(self, push: Push) -> str | None:
        """What a Push on the bus does (it goes through the codec): queued, or the plant's reason to refuse it."""
        return self.plant.request_push(wire(push))

    def run(self, on_tick: TickHook | None = None,
            applied: Callable[[JointTargets], np.ndarray] | None = None) -> Iterator[Tick]:
        """Tick by tick, for ever; the learner learns at every step end and at the fall.
        ``on_tick(tick, plan, offsets)`` sees the controllers' outputs; ``applied(targets)``, if given, says
        what the plant steps with instead of the targets' positions (a link that fails: bench/stall.py)."""
        while True:
            frame = wire(self.plant.sensor_frame())
            state, step = self.estimation.tick(frame, self.command)
            state, step = wire(state), step and wire(step)
            plan = wire(self.analytic.tick(state, self.command)) \
                if mode_uses(self.mode, "analytic") else None
            learning = mode_uses(self.mode, "learning")
            offsets = wire(self.learning_node.tick(state, self.command)) if learning else None
            if step is not None:
                self._learn(self.learning_node.step_job(step, self.command))
            if on_tick is not None:
                on_tick(self.plant.tick, plan, offsets)
            targets = wire(self.motion.tick(frame, self.command, plan, offsets, state))
            fall = self.plant.advance(np.asarray(targets.positions) if applied is None else applied(targets))
            if fall is not None and learning:
                self._learn(self.learning_node.fall_job(wire(fall), self.command))
            yield Tick(self.plant.ground_truth(), fall, targets, step, self.plant.take_applied())

    def episode(self, seed: int, duration: float, pushes: list[PushSpec] = (),
                on_tick: TickHook | None = None) -> Recording:
        """Reset with ``seed`` and run ``duration`` s (or until a fall); the learner keeps what it learned."""
        first = self.reset(seed)
        for i, p in enumerate(pushes):
            self.request_push(Push(tick=first.tick + int(round(p.at / CONTROL_DT)), t=0.0, push_id=i,
                                   impulse=p.impulse, direction=list(p.direction), duration=p.duration))
        rec = Recording(truth=[first])
        end = first.tick + int(round(duration / CONTROL_DT))
        for tick in self.run(on_tick):
            rec.truth.append(tick.truth)
            if tick.step is not None:
                rec.steps.append(tick.step)
            if tick.fall is not None or tick.truth.tick >= end:
                rec.fall = tick.fall
                return rec
        raise AssertionError("unreachable: run() never ends")


class InProcessBackend:
    """The campaign protocol's backend on an in-process stack (orchestrator.protocol.Backend)."""

    def __init__(self, campaign: Campaign, robot: str = "inproc") -> None:
        self.c = campaign
        self.robot = robot
        self.stack: InProcessStack | None = None
        self.serving: tuple[str, int] | None = None
        self.events: Iterator[GroundTruth | FallEvent] = iter(())
        self.phases = RecentPhases()

    def prepare(self, mode: str, repeat: int) -> None:
        if self.stack is None or self.serving != (mode, repeat):
            self.stack = InProcessStack(mode=mode, step_size=(self.c.walk.step_size, 0.0, 0.0), params=self.c.params)
            self.serving = (mode, repeat)

    def new_trial(self, mode: str, step_size: float, seed: int, learning: bool = True) -> int:
        self.stack.set_command(mode, (step_size, 0.0, 0.0), learning=learning)
        first = self.stack.reset(seed)
        self.phases.clear()
        self.events = self._events()
        return first.tick

    def _events(self) -> Iterator[GroundTruth | FallEvent | PushApplied]:
        """Push acknowledgements, ground truth and falls in the plant service's order (acknowledgements, then
        a fall, then the truth of the tick)."""
        for truth, fall, targets, _, applied in self.stack.run():
            self.phases.add(targets.tick, targets.phase)
            yield from (wire(a) for a in applied)
            if fall is not None:
                yield fall
            yield truth

    def push(self, push_id: int, at_tick: int, impulse: float, direction: tuple[float, float], duration: float) -> None:
        self.stack.request_push(Push(tick=at_tick, t=0.0, push_id=push_id, impulse=impulse, direction=list(direction),
                                     duration=duration))

    def next_event(self) -> GroundTruth | FallEvent | PushApplied:
        try:
            return next(self.events)
        except StopIteration:
            raise StackFailure(f"{self.robot}: no episode running") from None

    def phase_at(self, tick: int) -> float | None:
        return self.phases.get(tick)

    def abort(self) -> None:
        self.stack, self.serving = None, None

    def save_learner(self, models_dir: Path) -> Path | None:
        """Save the learner of the learning run this backend serves in ``models_dir/<mode>-r<repeat>`` (the
        layout of ``ServiceBackend``'s learning folders); its folder, or None if no stack runs (a stack
        failure dropped it). ModelStoreError if it cannot be saved."""
        if self.stack is None or self.serving is None:
            return None
        mode, repeat = self.serving
        return ModelStore(learner_folder(models_dir, mode, repeat)).save(self.stack.learner)


@lru_cache(maxsize=None)
def bench_stack(mode: str, step_x: float = 0.0, params: StackParams = StackParams()) -> InProcessStack:
    """One non-learning ``InProcessStack`` per (mode, step_x, params) and process, reused over the episodes
    of a benchmark (each episode resets the plant, estimator and CPG)."""
    return InProcessStack(mode=mode, step_size=(step_x, 0.0, 0.0), params=params, learning=False)
