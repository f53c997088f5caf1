"""The walk control function W(theta, theta_dot, S~) -> (dS_x, dS_y, dT), learned online.

After Missura & Behnke, "Online Learning of Bipedal Walking Stabilization": W is
an LWPR model (Vijayakumar et al. 2005) that starts at zero, is queried every
tick and, at every step end, updated with W_{k+1}(x_i) = W_k(x_i) + eta G for
every input x_i seen during that step (G from gradient.py). The paper learned the
sagittal step size; here three independent instances learn:

===========  ===============================================  ===================
instance     inputs (normalised by)                           output
===========  ===============================================  ===================
sagittal     pitch (0.1 rad), pitch rate (1 rad/s),           dS_x, m
             S~_x (0.1 m), [step phase (1)]
lateral      outward roll (0.1 rad), outward roll rate        dS_y outward, m
             (1 rad/s), S~_y (0.1 m), [step phase (1)]
timing       pitch, pitch rate, outward roll, outward         dT, s
             roll rate, [step phase]
===========  ===============================================  ===================

"Outward" = toward the swing foot's side (+y when the left foot swings), so one
lateral model serves both feet. The optional step phase (time in step / nominal
step time, ``use_phase``) lets the model tell an early push from a late one. The
optional ``capture_input`` adds the estimated CoM capture point over the support
foot (x for sagittal, outward for lateral, both for timing; normalised by 0.1 m),
so that a trunk still pitched forward can be told apart from a CoM still moving
forward (after a braking capture step the first stays while the second is gone).
theta is the trunk angle (``theta_source = "trunk"``, the paper's choice) or the
angle of the CoM over the support foot (``"com"``: atan(x/z), rate v/z, so
h theta + (h/omega) theta_dot is about the capture point). Outputs are clipped
to ``max_step_offset`` (m) and ``max_time_offset`` (s).

Defaults: ``theta_source = "com"`` (the trunk pitch oscillates within every
quiet step, so a push hardly stands out in it; the CoM state is the capture point
itself); no phase input (one push then teaches the reaction for every phase);
eta 0.5 with G and the offsets clipped at 0.15 m, so that the few steps between a
push and a fall move W by a step correction of the size a push needs; ``timing_eta``
gives the timing instance a rate of its own (the footstep instances keep eta). The
measurements behind them, and the inputs the Fig. 4/5 campaigns set instead
(trunk angle and step phase), are in docs/experiments/learning.md. See
gradient.py for the quiet-step relaxation.
This module is pure (numpy in, numpy out); the service runs ``WalkLearner``
off the control path and queries copies of its models.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Annotated, Literal, NamedTuple

import msgspec
import numpy as np

from interfaces.params import NonNegative, Params, Positive

from services.learning import gradient as G
from services.learning.lwpr import LWPR

Dimension = Literal["sagittal", "lateral", "timing"]
DIMENSIONS: tuple[Dimension, ...] = ("sagittal", "lateral", "timing")


class ExploreParams(Params):
    """Self-exploration, the future work of Missura & Behnke: while it learns, the learner disturbs its own
    walk. From the ``start``-th step of an episode, every ``every``-th step is disturbed, each part drawn
    uniformly in [-limit, limit] from (``seed``, episode, step): offsets of the step size (``step``, m), the
    outward step width (``lateral``, m) and the step timing (``time``, s), and a burst at the support ankle
    (``ankle``, rad added to its pitch target for ``burst`` s from a time drawn uniformly in the first
    ``nominal_step_time - burst`` s of the step): the robot pushes itself, as a push would, through the
    ground. A step with a footstep or timing offset teaches nothing (its step error is the learner's own
    choice), the steps after it, the robot's recovery, teach as any step does; a step with only a burst
    teaches as a pushed step does. All limits 0 (the default): no exploration."""

    step: Annotated[float, msgspec.Meta(ge=0.0, le=0.15)] = 0.0  # m, sagittal footstep offset limit
    lateral: Annotated[float, msgspec.Meta(ge=0.0, le=0.1)] = 0.0  # m, outward footstep offset limit
    time: Annotated[float, msgspec.Meta(ge=0.0, le=0.2)] = 0.0  # s, step timing offset limit
    ankle: Annotated[float, msgspec.Meta(ge=0.0, le=0.3)] = 0.0  # rad, support ankle pitch burst limit
    burst: Annotated[float, msgspec.Meta(gt=0.0, le=0.4)] = 0.15  # s, length of an ankle burst
    every: Annotated[int, msgspec.Meta(ge=2, le=1000)] = 4  # steps from one explored step to the next
    start: Annotated[int, msgspec.Meta(ge=0, le=1000)] = 12  # steps of an episode before the first explored one
    seed: Annotated[int, msgspec.Meta(ge=0)] = 0

    @property
    def active(self) -> bool:
        return self.step > 0.0 or self.lateral > 0.0 or self.time > 0.0 or self.ankle > 0.0


class Disturbance(NamedTuple):
    """What the learner does to one explored step (ExploreParams)."""

    step_x: float  # m, added to the sagittal footstep
    step_out: float  # m, added to the footstep outward
    time: float  # s, added to the step timing
    ankle: float  # rad, added to the support ankle's pitch target from burst_at for burst s
    burst_at: float  # s after the step's start

    @property
    def teaches(self) -> bool:
        """Whether the step still teaches: only a burst, no footstep or timing offset of the learner's own."""
        return self.step_x == 0.0 and self.step_out == 0.0 and self.time == 0.0

    def ankle_at(self, time_in_step: float, burst: float) -> float:
        """The ankle burst (rad) at ``time_in_step`` s."""
        return self.ankle if self.burst_at <= time_in_step < self.burst_at + burst else 0.0


def exploration(p: ExploreParams, episode: int, step: int, nominal_step_time: float) -> Disturbance | None:
    """The self-inflicted disturbance of an episode's ``step``-th step (0 = the first; ``nominal_step_time`` s
    bounds the burst's start), or None for a step that is not explored."""
    if not p.active or step < p.start or (step - p.start) % p.every:
        return None
    u = np.random.default_rng([p.seed, episode, step]).uniform(-1.0, 1.0, 5)
    return Disturbance(float(u[0] * p.step), float(u[1] * p.lateral), float(u[2] * p.time), float(u[3] * p.ankle),
                       float((u[4] + 1.0) / 2.0 * max(nominal_step_time - p.burst, 0.0)))


class LearnerParams(Params):
    """The learner's parameters (units in the comments)."""

    eta: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.5  # learning rate of the update rule (1: W moves by G per step)
    timing_eta: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] | None = None  # the timing instance's rate (None: eta)
    dimensions: tuple[Dimension, ...] = DIMENSIONS  # which instances learn (the others stay zero)
    theta_source: Literal["trunk", "com"] = "com"
    use_phase: bool = False  # step phase as a further input
    capture_input: bool = False  # the estimated CoM capture point over the support foot as a further input
    capture_norm: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.1  # m
    nominal_step_time: Positive = 0.45  # s, normalises the step phase
    theta_norm: Positive = 0.1  # rad
    rate_norm: Positive = 1.0  # rad/s
    step_norm: Positive = 0.1  # m
    init_D: Annotated[float, msgspec.Meta(gt=0.0, le=1000.0)] = 1.0  # LWPR initial distance metric on normalised inputs (broad fields)
    init_alpha: Positive = 50.0
    w_gen: Positive = 0.2
    max_rfs: Annotated[int, msgspec.Meta(ge=1)] = 300
    max_step_offset: NonNegative = 0.15  # m, |dS_x|, |dS_y| limit
    max_time_offset: NonNegative = 0.12  # s, |dT| limit
    max_samples: Annotated[int, msgspec.Meta(ge=1)] = 120  # per step (ticks); older samples of a long step are thinned
    update_latency: NonNegative = 0.03  # s from a step's exchange until its update is queried (lockstep; service.py)
    gradient: G.GradientParams = msgspec.field(default_factory=G.GradientParams)
    explore: ExploreParams = msgspec.field(default_factory=ExploreParams)


@dataclass(frozen=True)
class Sample:
    """One tick's learner inputs, in physical units (see ``features``)."""

    pitch: float
    pitch_rate: float
    roll_out: float
    roll_rate_out: float
    step_x: float
    step_y: float
    phase: float
    outward: float  # +1 when the left foot swings, -1 when the right one does
    capture_x: float = 0.0  # m, estimated CoM capture point over the support foot (capture_input)
    capture_out: float = 0.0  # m, its outward component
    explored: bool = False  # a tick of a step whose footstep or timing the learner disturbed (ExploreParams)


def all_finite(samples: list[Sample], *ends: G.StepEnd) -> bool:
    """Whether every number of the samples and step ends is finite."""
    values = [getattr(x, f.name) for x in (*samples, *ends) for f in dataclasses.fields(x)]
    values = [v for v in values if isinstance(v, float)]
    return bool(np.isfinite(values).all()) if values else True


def features(pitch: float, pitch_rate: float, roll: float, roll_rate: float, support: str,
             time_in_step: float, command: tuple[float, float, float], params: LearnerParams,
             capture: tuple[float, float] = (0.0, 0.0)) -> Sample:
    """The learner's view of one tick: trunk (or CoM) angles in the sagittal and outward frames;
    ``capture`` (x, y m) the CoM capture point over the support foot."""
    outward = 1.0 if support == "right" else -1.0
    return Sample(pitch, pitch_rate, outward * roll, outward * roll_rate, command[0], command[1],
                  time_in_step / params.nominal_step_time, outward, capture[0], outward * capture[1])


def update_delay_ticks(p: LearnerParams, control_dt: float) -> int:
    """``update_latency`` in control ticks (at least 1: the tick of the exchange queries the old model)."""
    return max(1, round(p.update_latency / control_dt))


def com_angles(com: list[float], com_vel: list[float]) -> tuple[float, float, float, float]:
    """(pitch, pitch rate, roll, roll rate) of the CoM seen from the support foot (the "com" theta source)."""
    z = max(com[2], 0.1)
    return (math.atan2(com[0], z), com_vel[0] / z, math.atan2(com[1], z), com_vel[1] / z)


def _inputs(s: Sample, name: str, p: LearnerParams) -> list[float]:
    th, rt, st = p.theta_norm, p.rate_norm, p.step_norm
    if name == "sagittal":
        x = [s.pitch / th, s.pitch_rate / rt, s.step_x / st]
    elif name == "lateral":
        x = [s.roll_out / th, s.roll_rate_out / rt, s.step_y / st]
    else:
        x = [s.pitch / th, s.pitch_rate / rt, s.roll_out / th, s.roll_rate_out / rt]
    if p.capture_input:
        cx, cy = s.capture_x / p.capture_norm, s.capture_out / p.capture_norm
        x += [cx] if name == "sagittal" else [cy] if name == "lateral" else [cx, cy]
    if p.use_phase:
        x.append(min(s.phase, 1.5))
    return x


class WalkLearner:
    """The three LWPR instances, their gradient references and the update rule."""

    def __init__(self, params: LearnerParams = LearnerParams()) -> None:
        self.params = params
        self.models = {name: self._new_model(name) for name in DIMENSIONS}
        self.xi_ref = {"sagittal": 0.0, "lateral": 0.0}
        self.n_reference = {"sagittal": 0, "lateral": 0}  # steps that set each reference
        self.n_steps = 0
        self.n_updates = 0
        self.rejected_steps = 0  # step ends refused for a non-finite value

    def _new_model(self, name: str) -> LWPR:
        p = self.params
        n_in = len(_inputs(features(0.0, 0.0, 0.0, 0.0, "left", 0.0, (0.0, 0.0, 0.0), p), name, p))
        return LWPR(n_in, 1, init_D=p.init_D, init_alpha=p.init_alpha, w_gen=p.w_gen, max_rfs=p.max_rfs,
                    diag_only=True, update_D=True)

    # ------------------------------------------------------------------ query
    def offsets(self, s: Sample, models: dict[str, LWPR] | None = None) -> tuple[float, float, float]:
        """(dS_x m, dS_y m in the support frame, dT s) for one tick."""
        return query(models or self.models, s, self.params)

    # ------------------------------------------------------------------ learning
    def step_end(self, samples: list[Sample], sagittal: G.StepEnd, lateral: G.StepEnd) -> dict[str, float]:
        """Apply the update rule for one finished step; return the gradients used. A step with a value that
        is not finite (in its samples or step ends) changes nothing and counts in ``rejected_steps``."""
        if not all_finite(samples, sagittal, lateral):
            self.rejected_steps += 1
            return {}
        p, gp = self.params, self.params.gradient
        g_x, xi_x = G.step_gradient(sagittal, self.xi_ref["sagittal"], p.theta_source, gp)
        g_y, xi_y = G.step_gradient(lateral, self.xi_ref["lateral"], p.theta_source, gp)
        leans = {"sagittal": xi_x - self.xi_ref["sagittal"], "lateral": xi_y - self.xi_ref["lateral"]}
        for axis, end, xi in (("sagittal", sagittal, xi_x), ("lateral", lateral, xi_y)):
            if abs(end.step - end.commanded) < gp.ref_gate:  # only steps that walk the command (not the ramp)
                self.xi_ref[axis] = G.update_reference(self.xi_ref[axis], xi, self.n_reference[axis], gp)
                self.n_reference[axis] += 1
        self.n_steps += 1
        grads = {"sagittal": g_x, "lateral": g_y}
        if min(self.n_reference.values()) <= G.REFERENCE_STEPS or not samples:  # the first steps set the references
            return grads
        if len(samples) > p.max_samples:
            samples = samples[:: math.ceil(len(samples) / p.max_samples)]
        limits = {"sagittal": p.max_step_offset, "lateral": p.max_step_offset, "timing": p.max_time_offset}
        for name in p.dimensions:
            model = self.models[name]
            X = np.array([_inputs(s, name, p) for s in samples])
            W = model.predict_many(X)[:, 0]
            if name == "timing":
                direction = G.timing_sign(g_x, g_y, sagittal, lateral, gp)
                g = np.array([G.timing_gradient(g_x, g_y, w, gp, direction) for w in W])
            elif abs(grads[name]) < gp.quiet_band:
                end = sagittal if name == "sagittal" else lateral
                g = np.full(len(W), -(end.step - end.commanded)) if G.walks_its_own_error(leans[name], gp) else -W
            else:
                g = np.full(len(W), grads[name])
            grads[name] = float(np.mean(g))
            eta = p.timing_eta if name == "timing" and p.timing_eta is not None else p.eta
            Y = np.clip(W + eta * g, -limits[name], limits[name])
            if not np.isfinite(Y).all():  # clip keeps NaN: a model that answers NaN is not taught more of it
                self.rejected_steps += 1
                continue
            for x, y in zip(X, Y):
                model.update(x, [y])
        self.n_updates += 1
        return grads

    def state(self) -> dict:
        """Everything but the models, for the saved meta file."""
        return {"params": msgspec.to_builtins(self.params), "xi_ref": dict(self.xi_ref), "n_reference": dict(self.n_reference),
                "n_steps": self.n_steps, "n_updates": self.n_updates}

    def restore(self, state: dict, models: dict[str, LWPR]) -> None:
        self.xi_ref = dict(state["xi_ref"])
        self.n_reference = dict(state.get("n_reference", dict.fromkeys(self.xi_ref, G.REFERENCE_STEPS + 1)))  # older: set
        self.n_steps = int(state["n_steps"])
        self.n_updates = int(state["n_updates"])
        self.models = dict(models)


def query(models: dict[str, LWPR], s: Sample, p: LearnerParams) -> tuple[float, float, float]:
    """W at one sample: (dS_x m, dS_y m in the support frame, dT s), clipped; zero for instances not learning."""
    out = {}
    for name in DIMENSIONS:
        out[name] = float(models[name].predict(_inputs(s, name, p))[0]) if name in p.dimensions else 0.0
    dx = min(max(out["sagittal"], -p.max_step_offset), p.max_step_offset)
    dy = s.outward * min(max(out["lateral"], -p.max_step_offset), p.max_step_offset)
    dt = min(max(out["timing"], -p.max_time_offset), p.max_time_offset)
    return dx, dy, dt
