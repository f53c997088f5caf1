"""The whole control chain in one process, without the bus: the same nodes the services wrap.

Every message still goes through the codec (encode, then decode), so what runs
here is exactly what the services exchange.

plant (SimPlant) -> estimation (EstimationNode) -> analytic (plan_for) and
learning (LearningNode; each step's update made at once and swapped in at its due tick, as in lockstep) -> motion
(MotionNode) -> plant, tick by tick, exactly the lockstep order. For quick
experiments, tuning sweeps and benchmarks; campaigns and trials use the real
services (orchestrator.trial, orchestrator.campaign_runner).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from interfaces import LEARNING_MODES, FootstepPlan, LearnedOffsets, Push, WalkCommand, decode, encode
from interfaces.robot import CONTROL_DT
from orchestrator.trial import PushSpec, Recording
from plant.sim.biped_sim import SimConfig
from plant.sim.service import SimPlant
from services.analytic.capture_step import CaptureStepParams
from services.analytic.service import plan_for
from services.estimation.estimator import EstimatorParams
from services.estimation.service import EstimationNode
from services.learning.learner import LearnerParams, WalkLearner
from services.learning.service import LearningNode, UpdateJob, step_ends
from services.motion.cpg import CPGParams
from services.motion.service import MotionNode
from services.runtime.params import params_from_env


def wire(msg):
    """The message as the receiver sees it: through the codec."""
    return decode(encode(msg), type(msg))


@dataclass
class InProcessStack:
    mode: str = "open_loop"
    step_size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sim: SimConfig = field(default_factory=SimConfig)
    cpg: CPGParams = field(default_factory=CPGParams)
    capture: CaptureStepParams = field(default_factory=CaptureStepParams)
    learner_params: LearnerParams = field(default_factory=LearnerParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    learning: bool = True

    def __post_init__(self) -> None:
        self.plant = SimPlant(self.sim, 0)
        self.estimation = EstimationNode(self.estimator)
        self.motion = MotionNode(self.cpg)
        self.learner = WalkLearner(self.learner_params)
        self.learning_node = LearningNode(self.learner_params, copy.deepcopy(self.learner.models))
        self.command = WalkCommand(tick=0, t=0.0, mode=self.mode, step_size=list(self.step_size),
                                   learning=self.learning)

    @classmethod
    def from_env(cls, mode: str, step_x: float = 0.0, ramp_time: float | None = None,
                 learning: bool = False, learner_params: LearnerParams = LearnerParams()) -> "InProcessStack":
        """A stack whose CPG, capture-step and estimator parameters honour BIPED_CPG / BIPED_CAPTURE_STEP /
        BIPED_ESTIMATOR like the services do; ``ramp_time`` (s) overrides CPGParams.ramp_time."""
        cpg = params_from_env(CPGParams, "BIPED_CPG")
        if ramp_time is not None:
            cpg = replace(cpg, ramp_time=ramp_time)
        return cls(mode=mode, step_size=(step_x, 0.0, 0.0), cpg=cpg, learning=learning,
                   capture=params_from_env(CaptureStepParams, "BIPED_CAPTURE_STEP"), learner_params=learner_params,
                   estimator=params_from_env(EstimatorParams, "BIPED_ESTIMATOR"))

    def _learn(self, job: UpdateJob | None) -> None:
        """The update the service's worker makes, done at once; the node swaps a copy of the models in at
        the job's due tick, as the learning service does in lockstep."""
        if job is not None:
            seq = self.learning_node.expect(job)
            self.learner.step_end(job.samples, *step_ends(job.event, self.learner_params.gradient.foot_separation))
            self.learning_node.deliver(seq, copy.deepcopy(self.learner.models), self.learner.n_updates)

    def episode(self, seed: int, duration: float, pushes: list[PushSpec] = (),
                on_tick: Callable[[int, FootstepPlan | None, LearnedOffsets | None], None] | None = None) -> Recording:
        """Reset with ``seed`` and run ``duration`` s (or until a fall); the learner keeps what it learned.
        ``on_tick(tick, plan, offsets)``, if given, sees the controllers' outputs of every tick."""
        self.plant.request_reset(seed)
        self.plant.advance(np.asarray(self.plant.sim.sense().joint_pos))
        start = self.plant.tick
        for i, p in enumerate(pushes):
            self.plant.request_push(Push(tick=start + int(round(p.at / CONTROL_DT)), t=0.0, push_id=i,
                                         impulse=p.impulse, direction=list(p.direction), duration=p.duration))
        rec = Recording(truth=[self.plant.ground_truth()])
        end = start + int(round(duration / CONTROL_DT))
        while self.plant.tick < end:
            frame = wire(self.plant.sensor_frame())
            state, step = self.estimation.tick(frame, self.command)
            state, step = wire(state), step and wire(step)
            plan = wire(plan_for(state, self.command, self.capture)) if self.mode in ("analytic", "learned") else None
            offsets = None
            if self.mode in LEARNING_MODES:
                offsets = wire(self.learning_node.tick(state, self.command))
            if step is not None:
                rec.steps.append(step)
                self._learn(self.learning_node.step_job(step, self.command))
            if on_tick is not None:
                on_tick(self.plant.tick, plan, offsets)
            targets = wire(self.motion.tick(frame, self.command, plan, offsets, state))
            fall = self.plant.advance(np.asarray(targets.positions))
            rec.truth.append(self.plant.ground_truth())
            if fall is not None:
                rec.fall = fall
                if self.mode in LEARNING_MODES:
                    self._learn(self.learning_node.fall_job(wire(fall), self.command))
                break
        return rec


@lru_cache(maxsize=None)
def bench_stack(mode: str, step_x: float = 0.0, ramp_time: float | None = None) -> InProcessStack:
    """One non-learning ``InProcessStack.from_env`` per (mode, step_x, ramp_time) and process, reused over the
    episodes of a benchmark (each episode resets the plant, estimator and CPG)."""
    return InProcessStack.from_env(mode, step_x, ramp_time)
