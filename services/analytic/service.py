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


def plan_for(est: StateEstimate, command: WalkCommand, params: CaptureStepParams, runaway: int = 0) -> FootstepPlan:
    """One tick of the law, message in, message out, ``runaway`` steps in a row beyond its unstable deviation
    (AnalyticNode counts them)."""
    return _plan(est, command, params, runaway)[0]


def _plan(est: StateEstimate, command: WalkCommand, params: CaptureStepParams,
          runaway: int) -> tuple[FootstepPlan, float]:
    sx, sy, syaw = command.step_size
    p = plan_step(CaptureStepInput(x=est.com[0], v_x=est.com_vel[0], y=est.com[1], v_y=est.com_vel[1],
                                   support=est.support, elapsed=est.time_in_step,
                                   step_x=sx, step_y=sy, step_yaw=syaw, runaway=runaway), params)
    plan = FootstepPlan(tick=est.tick, t=est.t, support=est.support,
                        footstep=[p.footstep_x, p.footstep_y, p.footstep_yaw],
                        time_remaining=max(0.0, p.time_remaining), zmp_offset=[p.zmp_x, p.zmp_y],
                        saturated=p.saturated)
    return plan, p.deviation


MAX_GAP_TICKS = 10  # ticks between two estimates beyond which the step count starts again (0.1 s)


class AnalyticNode:
    """The controller's tick with the one memory its law needs: how many steps in a row have ended with the
    footstep deviation beyond ``unstable_deviation`` on one side (capture_step.kinematic_step, runaway guard).
    A step ends where the estimate's support changes; the count starts again on a new episode or a gap in
    the ticks of more than ``MAX_GAP_TICKS`` (a mode without the analytic controller in between, a restarted
    plant)."""

    def __init__(self, params: CaptureStepParams = CaptureStepParams()) -> None:
        self.params = params
        self.episode, self.last_tick = -1, -1
        self.support: str | None = None
        self.deviation = 0.0  # m: the law's deviation at the last tick
        self.run = 0  # steps in a row beyond +e* (> 0) or -e* (< 0)

    def tick(self, est: StateEstimate, command: WalkCommand) -> FootstepPlan:
        if est.episode != self.episode or not self.last_tick < est.tick <= self.last_tick + MAX_GAP_TICKS:
            self.episode, self.support, self.run = est.episode, None, 0
        elif est.support != self.support:  # the step planned with self.deviation has ended
            e, limit = self.deviation, self.params.unstable_deviation
            side = 1 if e > limit else -1 if e < -limit else 0
            self.run = self.run + side if side and self.run * side >= 0 else side
        self.last_tick, self.support = est.tick, est.support
        plan, self.deviation = _plan(est, command, self.params, abs(self.run))
        return plan


def serve(config: RuntimeConfig) -> None:
    params = section_from_env("capture_step", CaptureStepParams)
    svc = Service("analytic", config=config)
    svc.info["params"] = digest(params)
    robot = svc.robot
    out = svc.publisher(keys.footstep(robot))
    state = {"command": startup_command()}
    svc.on_command(lambda m: state.__setitem__("command", m))
    node = AnalyticNode(params)
    svc.on_tick({"state": (keys.state(robot), StateEstimate)},
                lambda tick, msgs: out.put(node.tick(msgs["state"], state["command"])), trigger="state")
    svc.run()
