"""Tests of the kinematic capture-step law (the robot default, ``law = "kinematic"``)."""

from dataclasses import replace

import msgspec

import numpy as np
import pytest

from services.analytic.capture_step import (
    CaptureStepInput,
    CaptureStepParams,
    capture_step,
    kinematic_step,
    plan_step,
)

P = CaptureStepParams()


def on_reference(step_x: float, elapsed: float, params: CaptureStepParams = P) -> CaptureStepInput:
    """The undisturbed kinematic gait at S~_x: CoM at rest point + S~(t/T - 1/2), velocity S~/T."""
    T = params.nominal_step_time
    t = elapsed + params.latency + params.exchange_lag
    v = step_x / T
    x = params.com_offset_x + step_x * (t / T - 0.5) - v * params.latency
    return CaptureStepInput(x=x, v_x=v, y=-0.055, v_y=0.0, support="left", elapsed=elapsed, step_x=step_x)


@pytest.mark.parametrize("step_x", [0.0, 0.03, 0.06])
def test_standing_still_steps_in_place_and_commanded_steps_are_kept(step_x):
    # reference gait at about the plan's own step time (the LIPM lateral timing): S~ comes back
    params = msgspec.structs.replace(P, nominal_step_time=0.3)
    inp = on_reference(step_x, 0.1, params)
    plan = kinematic_step(inp, params)
    T_step = inp.elapsed + params.latency + params.exchange_lag + plan.time_remaining
    assert plan.footstep_x == pytest.approx(step_x, abs=0.004)
    assert plan.time_remaining >= 0.0 and T_step > 0.0


def test_footstep_grows_with_a_forward_push_and_shrinks_with_a_backward_one():
    base = on_reference(0.0, 0.1)
    steps = [kinematic_step(replace(base, v_x=v), P).footstep_x for v in (-0.3, -0.1, 0.0, 0.1, 0.3, 0.5)]
    assert all(np.diff(steps) > 0)
    assert steps[0] < 0 < steps[-1]


def test_push_gain_beyond_the_threshold():
    base = on_reference(0.0, 0.1)
    lo = kinematic_step(replace(base, v_x=0.01), P).footstep_x - kinematic_step(base, P).footstep_x
    d1 = kinematic_step(replace(base, v_x=0.31), P).footstep_x - kinematic_step(replace(base, v_x=0.30), P).footstep_x
    assert d1 / lo == pytest.approx(P.push_gain / P.sagittal_gain, rel=0.05)


def test_big_push_steps_early_within_the_limits():
    base = on_reference(0.0, 0.1)
    nominal = kinematic_step(base, P)
    pushed = kinematic_step(replace(base, v_x=0.8), P)
    assert abs(pushed.footstep_x) <= P.kinematic_max_step_x + 1e-12
    assert pushed.time_remaining <= nominal.time_remaining
    assert pushed.step_time >= P.kinematic_min_step_time - P.exchange_lag - 1e-9
    huge = kinematic_step(replace(base, v_x=5.0, x=0.2), P)
    assert huge.footstep_x == pytest.approx(P.kinematic_max_step_x) and huge.step_x_saturated


def test_lateral_part_is_the_lipm_law_and_mirrors():
    inp = on_reference(0.0, 0.1)
    lipm = capture_step(inp, msgspec.structs.replace(P, max_step_x=P.kinematic_max_step_x, min_step_time=P.kinematic_min_step_time))
    plan = kinematic_step(inp, P)
    assert plan.footstep_y == lipm.footstep_y < 0  # the right foot swings
    mirrored = kinematic_step(replace(inp, y=-inp.y, v_y=-inp.v_y, support="right"), P)
    assert mirrored.footstep_y == pytest.approx(-plan.footstep_y)
    assert mirrored.footstep_x == pytest.approx(plan.footstep_x)
    assert mirrored.time_remaining == pytest.approx(plan.time_remaining)


def test_plan_step_selects_the_law():
    inp = on_reference(0.03, 0.1)
    assert plan_step(inp, P) == kinematic_step(inp, P)
    lipm = msgspec.structs.replace(P, law="lipm")
    assert plan_step(inp, lipm) == capture_step(inp, lipm)
    with pytest.raises(ValueError):
        plan_step(inp, msgspec.structs.replace(P, law="nope"))


def test_the_unstable_deviation_is_where_the_kinematic_gain_repeats_a_deviation():
    """gain(e*) = e*: the step deviation the law plans equals the one it measured, at e* and nowhere else."""
    e = P.unstable_deviation
    assert e == pytest.approx(0.08)
    gain = lambda d: P.sagittal_gain * d + (P.push_gain - P.sagittal_gain) * max(d - P.push_threshold, 0.0)  # noqa
    assert gain(e) == pytest.approx(e) and gain(0.9 * e) < 0.9 * e and gain(1.1 * e) > 1.1 * e



@pytest.mark.parametrize("v_x", [0.35, -0.35])
def test_after_runaway_steps_the_footstep_has_the_sagittal_gain_only(v_x):
    inp = CaptureStepInput(x=P.com_offset_x, v_x=v_x, y=-0.05, v_y=0.0, support="left", elapsed=0.1)
    normal = plan_step(inp, P)
    assert abs(normal.deviation) > P.unstable_deviation  # a state the guard is for
    assert plan_step(replace(inp, runaway=P.runaway_steps - 1), P) == normal
    held = plan_step(replace(inp, runaway=P.runaway_steps), P)
    assert held == plan_step(inp, msgspec.structs.replace(P, push_gain=P.sagittal_gain))
    assert abs(held.footstep_x) < abs(normal.footstep_x)

