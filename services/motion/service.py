"""The `motion` service: the CPG driven by the controllers, one JointTargets per tick.

Inputs per tick k (lockstep join; which are required depends on the mode, see
modes.mode_inputs): SensorFrame (the clock, always), FootstepPlan (analytic),
StateEstimate (trunk attitude for the tilt compensation, every mode but open_loop),
LearnedOffsets (learning: its footstep and timing offsets go to the CPG, its ankle burst
``d_ankle`` onto the support ankle's pitch target, within the URDF limits). Latched:
WalkCommand. A new SensorFrame episode (after a Reset), or ticks starting again (a restarted
plant), restarts the CPG with its start-up ramp.

Parameters: the ``cpg`` section of BIPED_PARAMS (CPGParams; services/runtime/params.py).
"""

from __future__ import annotations

import numpy as np

from interfaces import (FootstepPlan, JointTargets, LearnedOffsets, SensorFrame, StateEstimate, WalkCommand, keys,
                        mode_uses)
from interfaces.robot import CONTROL_DT, JOINT_NAMES
from model.robot import joint_limits
from services.motion.cpg import CPG, CPGParams
from services.motion.modes import footstep_and_timing, mode_inputs, uses_attitude
from services.runtime import RuntimeConfig, Service
from services.runtime.command import startup_command
from services.runtime.params import digest, section_from_env


class MotionNode:
    """Messages in, JointTargets out around the CPG core (no I/O)."""

    def __init__(self, params: CPGParams = CPGParams()) -> None:
        self.cpg = CPG(params)
        self.episode = -1
        self.last_tick = -1

    def nominal_remaining(self) -> float:
        """Time to the next support exchange at the nominal step frequency, s."""
        return (np.pi - self.cpg.phase % np.pi) / (np.pi * self.cpg.params.step_freq)

    def tick(self, frame: SensorFrame, command: WalkCommand, plan: FootstepPlan | None = None,
             offsets: LearnedOffsets | None = None, state: StateEstimate | None = None) -> JointTargets:
        if frame.episode != self.episode or frame.tick < self.last_tick:  # a Reset, or a restarted plant
            self.episode = frame.episode
            self.cpg.reset()
        self.last_tick = frame.tick
        footstep, timing = footstep_and_timing(command, self.cpg.support, self.nominal_remaining(),
                                               self.cpg.params.hip_width, plan, offsets,
                                               self.cpg.params.carry_urgency)
        attitude = None
        if state is not None and uses_attitude(command.mode) and state.episode == frame.episode:
            attitude = (state.pitch, state.roll)
        q = self.cpg.step(CONTROL_DT, footstep, timing, attitude)
        if offsets is not None and offsets.d_ankle != 0.0 and mode_uses(command.mode, "learning"):
            i = JOINT_NAMES.index(f"{self.cpg.support[0]}_ankle_pitch")
            lim = joint_limits()
            q[i] = min(max(q[i] + offsets.d_ankle, lim["lower"][i]), lim["upper"][i])
        return JointTargets(tick=frame.tick, t=frame.t, positions=q.tolist(), phase=float(self.cpg.phase),
                            support=self.cpg.support)


def serve(config: RuntimeConfig) -> None:
    params = section_from_env("cpg", CPGParams)
    node = MotionNode(params)
    svc = Service("motion", config=config)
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
