"""The `analytic` service: StateEstimate + WalkCommand -> FootstepPlan, every tick.

The capture-step controller (capture_step.py) in closed form on the CoM state
relative to the support foot. Parameters: the ``capture_step`` section of BIPED_PARAMS
(CaptureStepParams; services/runtime/params.py). See README.md.
"""

from __future__ import annotations

from interfaces import FootstepPlan, StateEstimate, WalkCommand, keys
from services.analytic.capture_step import CaptureStepInput, CaptureStepParams, plan_step
from services.runtime import RuntimeConfig, Service
from services.runtime.command import startup_command
from services.runtime.params import digest, section_from_env


def plan_for(est: StateEstimate, command: WalkCommand, params: CaptureStepParams) -> FootstepPlan:
    """One tick of the controller, message in, message out."""
    sx, sy, syaw = command.step_size
    p = plan_step(CaptureStepInput(x=est.com[0], v_x=est.com_vel[0], y=est.com[1], v_y=est.com_vel[1],
                                   support=est.support, elapsed=est.time_in_step,
                                   step_x=sx, step_y=sy, step_yaw=syaw), params)
    return FootstepPlan(tick=est.tick, t=est.t, support=est.support,
                        footstep=[p.footstep_x, p.footstep_y, p.footstep_yaw],
                        time_remaining=max(0.0, p.time_remaining), zmp_offset=[p.zmp_x, p.zmp_y],
                        saturated=p.saturated)


def serve(config: RuntimeConfig) -> None:
    params = section_from_env("capture_step", CaptureStepParams)
    svc = Service("analytic", config=config)
    svc.info["params"] = digest(params)
    robot = svc.robot
    out = svc.publisher(keys.footstep(robot))
    state = {"command": startup_command()}
    svc.on_command(lambda m: state.__setitem__("command", m))
    svc.on_tick({"state": (keys.state(robot), StateEstimate)},
                lambda tick, msgs: out.put(plan_for(msgs["state"], state["command"], params)), trigger="state")
    svc.run()
