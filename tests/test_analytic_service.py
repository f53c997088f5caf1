"""`plan_for`, the analytic law's tick: message in, message out, the rest point applied once; `AnalyticNode`, the
service's tick, and the runaway guard it counts the steps for."""

from dataclasses import astuple, replace

import msgspec

import pytest

from interfaces import StateEstimate, WalkCommand
from services.analytic.capture_step import CaptureStepInput, CaptureStepParams, capture_step, plan_step
from services.analytic.service import MAX_GAP_TICKS, AnalyticNode, plan_for

P = CaptureStepParams()


def estimate(x: float, y: float, support: str = "left", elapsed: float = 0.1, v_x: float = 0.0) -> StateEstimate:
    return StateEstimate(tick=7, t=0.07, pitch=0.0, roll=0.0, pitch_rate=0.0, roll_rate=0.0, support=support,
                         com=[x, y, 0.45], com_vel=[v_x, 0.0, 0.0], swing_foot=[0.0, 0.11, 0.0],
                         time_in_step=elapsed, step_index=3)


@pytest.mark.parametrize("support", ["left", "right"])
@pytest.mark.parametrize("v_x", [0.0, 0.12])
def test_plan_for_is_the_core_on_the_raw_estimate(support, v_x):
    side = -1.0 if support == "left" else 1.0
    est = estimate(0.02, side * 0.05, support, v_x=v_x)
    command = WalkCommand(tick=7, t=0.07, mode="analytic", step_size=[0.03, 0.0, 0.0])
    plan = plan_for(est, command, P)
    core = plan_step(CaptureStepInput(x=0.02, v_x=v_x, y=side * 0.05, v_y=0.0, support=support, elapsed=0.1,
                                      step_x=0.03), P)
    assert plan.footstep == [core.footstep_x, core.footstep_y, core.footstep_yaw]
    assert plan.time_remaining == core.time_remaining
    assert (plan.tick, plan.support) == (7, support)


def test_the_com_at_its_rest_point_plans_an_in_place_step():
    """In place, at rest on the rest point com_offset_x, the kinematic law steps on the spot (no drift)."""
    command = WalkCommand(tick=7, t=0.07, mode="analytic")
    plan = plan_for(estimate(P.com_offset_x, -0.055), command, P)
    assert plan.footstep[0] == pytest.approx(0.0, abs=1e-9)
    # and the offset counts once: away from the rest point by the offset, the step is the gain times it
    ahead = plan_for(estimate(2 * P.com_offset_x, -0.055), command, P)
    assert ahead.footstep[0] > 0.005


def test_the_lipm_law_measures_from_the_rest_point():
    shifted = msgspec.structs.replace(P, law="lipm", com_offset_x=0.02, com_offset_y=0.01)
    at_foot = msgspec.structs.replace(P, law="lipm", com_offset_x=0.0, com_offset_y=0.0)
    inp = CaptureStepInput(x=0.01, v_x=0.1, y=-0.04, v_y=0.05, support="left", elapsed=0.1)
    moved = replace(inp, x=inp.x + 0.02, y=inp.y - 0.01)  # swing side of a left support is -y
    assert astuple(capture_step(moved, shifted)) == pytest.approx(astuple(capture_step(inp, at_foot)), abs=1e-12)


COMMAND = WalkCommand(tick=0, t=0.0, mode="analytic")


def moving(k: int, v_x: float, episode: int = 0) -> StateEstimate:
    """Tick k of a robot at v_x m/s whose support changes every 30 ticks (left first)."""
    return msgspec.structs.replace(estimate(0.0, -0.05, "left" if k // 30 % 2 == 0 else "right",
                                            elapsed=(k % 30) * 0.01, v_x=v_x), tick=k, t=k * 0.01, episode=episode)


def test_the_analytic_node_counts_a_run_of_steps_and_starts_again_on_a_gap_a_new_episode_or_a_quiet_step():
    node = AnalyticNode(P)
    for k in range(1, 91):  # step ends at ticks 30, 60, 90, each 0.35 m/s backwards: beyond -e*
        node.tick(moving(k, -0.35), COMMAND)
    assert node.run == -P.runaway_steps
    assert node.tick(moving(91, -0.35), COMMAND) == plan_for(moving(91, -0.35), COMMAND, P, runaway=3)
    assert plan_for(moving(91, -0.35), COMMAND, P) != plan_for(moving(91, -0.35), COMMAND, P, runaway=3)
    node.tick(moving(92 + MAX_GAP_TICKS, -0.35), COMMAND)
    assert node.run == 0  # a gap (another mode ran): counted from zero
    for k in range(1, 91):
        node.tick(moving(k, -0.35, episode=1), COMMAND)
    assert node.run == -P.runaway_steps
    for k in range(91, 151):  # the run stopped: the step ending at 120 ended inside e*
        node.tick(moving(k, 0.0, episode=1), COMMAND)
    assert node.run == 0
    for k in range(1, 91):  # a new episode starts the count again, and a run the other way counts up
        node.tick(moving(k, 0.35, episode=2), COMMAND)
    assert node.run == P.runaway_steps
