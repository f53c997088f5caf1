"""The `motion` service: the CPG driven by the controllers, one PreviewedTargets (JointTargets) per tick.

Inputs per tick k (lockstep join; which are required depends on the mode, see
modes.mode_inputs): SensorFrame (the clock, always), FootstepPlan (analytic),
StateEstimate (trunk attitude for the tilt compensation, every mode but open_loop),
LearnedOffsets (learning: its footstep and timing offsets go to the CPG, its ankle burst
``d_ankle`` onto the support ankle's pitch target, within the URDF limits). Latched:
WalkCommand. A new SensorFrame episode (after a Reset), or ticks starting again (a restarted
plant), restarts the CPG with its start-up ramp. In realtime timing every PreviewedTargets carries
a preview (``PREVIEW_ROWS`` rows ``PREVIEW_EVERY`` ticks apart: the CPG run on with the tick's inputs
held) that the plant plays while the next targets are late; lockstep sends none.

Parameters: the ``cpg`` section of BIPED_PARAMS (CPGParams; services/runtime/params.py).
"""

from __future__ import annotations

import copy

import msgspec
import numpy as np

from interfaces import (FootstepPlan, LearnedOffsets, PreviewedTargets, SensorFrame, StateEstimate, WalkCommand, keys,
                        mode_uses)
from interfaces.robot import CONTROL_DT, JOINT_NAMES
from model.robot import joint_limits
from services.motion.cpg import CPG, CPGParams
from services.motion.modes import footstep_and_timing, mode_inputs, uses_attitude
from services.runtime import RuntimeConfig, Service
from services.runtime.command import startup_command
from services.runtime.params import digest, section_from_env


PREVIEW_ROWS, PREVIEW_EVERY = 4, 5  # realtime: a JointTargets preview of 4 rows, 5 ticks apart (0.2 s ahead)


class MotionNode:
    """Messages in, PreviewedTargets out around the CPG core (no I/O).

    ``preview_rows`` > 0 adds a preview to the targets: the CPG run on (a copy of it) for
    ``preview_rows`` x ``preview_every`` ticks with this tick's inputs held, one row every ``preview_every``
    ticks, for a realtime plant to play when the next targets are late (a stalled controller), rather than
    freeze the legs mid-step. The CPG itself is untouched by it."""

    def __init__(self, params: CPGParams = CPGParams(), preview_rows: int = 0, preview_every: int = 5) -> None:
        self.cpg = CPG(params)
        self.episode = -1
        self.last_tick = -1
        self.preview_rows, self.preview_every = preview_rows, preview_every

    def tick(self, frame: SensorFrame, command: WalkCommand, plan: FootstepPlan | None = None,
             offsets: LearnedOffsets | None = None, state: StateEstimate | None = None) -> PreviewedTargets:
        if frame.episode != self.episode or frame.tick < self.last_tick:  # a Reset, or a restarted plant
            self.episode = frame.episode
            self.cpg.reset()
        self.last_tick = frame.tick
        attitude = None
        if state is not None and uses_attitude(command.mode) and state.episode == frame.episode:
            attitude = (state.pitch, state.roll)
        q = self._step(self.cpg, CONTROL_DT, command, plan, offsets, attitude)
        preview = self._preview(command, plan, offsets, attitude) if self.preview_rows else []
        return PreviewedTargets(tick=frame.tick, t=frame.t, positions=q.tolist(), phase=float(self.cpg.phase),
                                support=self.cpg.support, preview=preview, preview_every=self.preview_every)

    def _step(self, cpg: CPG, dt: float, command: WalkCommand, plan: FootstepPlan | None,
              offsets: LearnedOffsets | None, attitude: tuple[float, float] | None, held: float = 0.0) -> np.ndarray:
        """One CPG step of ``dt`` s with the footstep and timing of these inputs; ``held``: s since the plan was
        made (a preview), taken off its time remaining. The joint targets, with the learner's ankle burst."""
        if plan is not None and held > 0.0:
            plan = msgspec.structs.replace(plan, time_remaining=max(plan.time_remaining - held, 0.0))
        footstep, timing = footstep_and_timing(command, cpg.support, nominal_remaining(cpg), cpg.params.hip_width,
                                               plan, offsets, cpg.params.carry_urgency)
        q = cpg.step(dt, footstep, timing, attitude)
        if offsets is not None and offsets.d_ankle != 0.0 and mode_uses(command.mode, "learning"):
            i = JOINT_NAMES.index(f"{cpg.support[0]}_ankle_pitch")
            lim = joint_limits()
            q[i] = min(max(q[i] + offsets.d_ankle, lim["lower"][i]), lim["upper"][i])
        return q

    def _preview(self, command: WalkCommand, plan: FootstepPlan | None, offsets: LearnedOffsets | None,
                 attitude: tuple[float, float] | None) -> list[list[float]]:
        """The preview rows (class docstring), from a copy of the CPG after this tick's step; the plan's time
        remaining counts down from this tick's."""
        ahead = copy.deepcopy(self.cpg)
        dt = self.preview_every * CONTROL_DT
        rows = []
        for i in range(self.preview_rows):
            q = self._step(ahead, dt, command, plan, offsets, attitude, held=CONTROL_DT + i * dt)
            rows.append(q.tolist())
        return rows


def nominal_remaining(cpg: CPG) -> float:
    """Time to the next support exchange at the nominal step frequency, s."""
    return (np.pi - cpg.phase % np.pi) / (np.pi * cpg.params.step_freq)


def serve(config: RuntimeConfig) -> None:
    params = section_from_env("cpg", CPGParams)
    svc = Service("motion", config=config)
    node = MotionNode(params, preview_rows=PREVIEW_ROWS if svc.timing == "realtime" else 0, preview_every=PREVIEW_EVERY)
    svc.info["params"] = digest(params)
    robot = svc.robot
    out = svc.publisher(keys.joint_targets(robot))
    latched = {"command": startup_command()}
    join = svc.on_tick(
        {"sensors": (keys.sensors(robot), SensorFrame), "plan": (keys.footstep(robot), FootstepPlan),
         "offsets": (keys.offsets(robot), LearnedOffsets), "state": (keys.state(robot), StateEstimate)},
        lambda tick, msgs: out.put(node.tick(msgs["sensors"], latched["command"], msgs.get("plan"),
                                             msgs.get("offsets"), msgs.get("state"))),
        trigger="sensors", required=["sensors", *mode_inputs(latched["command"].mode)],
    )

    def on_command(cmd: WalkCommand) -> None:
        latched["command"] = cmd
        join.set_required(["sensors", *mode_inputs(cmd.mode)])

    svc.on_command(on_command)
    svc.run()
