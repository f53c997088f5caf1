"""What the CPG is asked to do in each controller mode (interfaces.control.MODE_CONTROLLERS).

=============  ==============================================  =====================
mode           footstep (swing foot rel. to support foot)      step timing
=============  ==============================================  =====================
open_loop      S~ + nominal separation                          nominal frequency
analytic       FootstepPlan.footstep                            FootstepPlan.time_remaining
learned        FootstepPlan.footstep + dS                       FootstepPlan.time_remaining + dT
learned_only   S~ + nominal separation + dS                     nominal remaining + dT
=============  ==============================================  =====================

In every mode with a balance controller (the estimator runs: analytic, learned,
learned_only) the CPG also gets the estimated trunk attitude (StateEstimate) for its
swing-foot tilt compensation, so that a footstep lands where the controller put it in
the heading frame while a push tips the robot; open_loop stays free of state feedback.
Without it the swing foot of a tipped robot touches down early and short of the footstep
asked for (measurements: docs/experiments/learning.md, "Fig. 6 with the swing-foot tilt
compensation").
``cpg.tilt_gain = [0, 0]`` turns it off.

A plan made for the other support foot (estimation and CPG disagree around the
exchange: the estimator declares it when the old support foot lifts, ~0.08 s
after the CPG's phase boundary) is not used: the CPG then steps to S~, the last
valid command of the open-loop kind, at the nominal rate. With ``carry_urgency``
(off by default; an experiment, see services/learning/README.md) a plan that
asked for the exchange at once (time_remaining 0) also makes the new step start
at once (timing 0: the CPG's top rate) until the estimator catches up.
"""

from __future__ import annotations

from interfaces import FootstepPlan, LearnedOffsets, WalkCommand, mode_uses


def mode_inputs(mode: str) -> tuple[str, ...]:
    """The messages the motion service waits for each tick in ``mode``, besides the SensorFrame:
    "plan" from the analytic modes, "offsets" from the learning ones, "state" (the attitude) wherever
    the CPG compensates the trunk tilt."""
    return (*(("plan",) if mode_uses(mode, "analytic") else ()), *(("offsets",) if mode_uses(mode, "learning") else ()),
            *(("state",) if uses_attitude(mode) else ()))


def uses_attitude(mode: str) -> bool:
    """Whether the CPG compensates the measured trunk tilt in this mode: every mode with a balance controller
    (the estimator runs), not open_loop."""
    return mode_uses(mode, "estimation")


def commanded_footstep(command: WalkCommand, support: str, separation: float) -> tuple[float, float, float]:
    """S~ as a footstep: the swing foot lands S~ ahead of, and separation + S~_y beside, the support foot."""
    side = -1.0 if support == "left" else 1.0  # the right foot swings while the left supports
    sx, sy, syaw = command.step_size
    return sx, side * (separation + sy), syaw


def footstep_and_timing(
    command: WalkCommand,
    support: str,
    nominal_remaining: float,
    separation: float,
    plan: FootstepPlan | None = None,
    offsets: LearnedOffsets | None = None,
    carry_urgency: bool = False,
) -> tuple[tuple[float, float, float], float | None]:
    """(footstep (m, m, rad), time_remaining (s) or None = nominal) for the CPG this tick."""
    mode = command.mode
    base = commanded_footstep(command, support, separation)
    timing: float | None = None
    if mode_uses(mode, "analytic") and plan is not None:
        if plan.support == support:
            base = (plan.footstep[0], plan.footstep[1], plan.footstep[2])
            timing = plan.time_remaining
        elif carry_urgency and plan.time_remaining == 0.0:
            timing = 0.0
    if mode_uses(mode, "learning") and offsets is not None:
        base = (base[0] + offsets.d_step[0], base[1] + offsets.d_step[1], base[2])
        if offsets.d_time != 0.0:
            timing = max(0.0, (nominal_remaining if timing is None else timing) + offsets.d_time)
    return base, timing
