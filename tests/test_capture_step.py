"""Tests of the capture-step controller in its own model: a 3D (sagittal + lateral) LIPM walk.

The helper ``walk`` closes the loop at 100 Hz: each tick the controller sees the
CoM state relative to the support foot (delayed by ``params.latency``, like a
real estimator), the ZMP it asks for is applied for the tick, and at the
planned time the support changes to the planned footstep.
"""

from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from services.analytic.capture_step import (
    CaptureStepInput,
    CaptureStepParams,
    StepPlan,
    capture_step,
    nominal_limit_cycle,
)
from model.lipm import capture_point, propagate

# the LIPM law around the foot itself: the CoM rest point at the foot frame's origin
P0 = CaptureStepParams(latency=0.0, com_offset_x=0.0)
P = CaptureStepParams(com_offset_x=0.0)
DT = 0.01


@dataclass
class Exchange:
    """State at one support exchange, relative to the foot that was the support."""

    support: str
    x: float
    v_x: float
    y: float
    v_y: float
    step_time: float
    footstep: tuple
    saturated: bool


@dataclass
class Walk:
    exchanges: list = field(default_factory=list)
    plans: list = field(default_factory=list)
    max_zmp: tuple = (0.0, 0.0)


def walk(params, n_steps, step_x=0.0, step_y=0.0, perturbation=(0.0, 0.0, 0.0, 0.0),
         push=None, support="left", t_max=20.0):
    """Closed-loop LIPM walk from the nominal support exchange onto the ``support`` foot.

    ``perturbation`` (dx, dy, dv_x, dv_y) is added to the initial state; ``push``
    = (step index, elapsed time, dv_x, dv_y) adds a velocity jump mid-step.
    """
    side, foot = support, np.zeros(2)
    nom = nominal_limit_cycle(params, step_x, step_y, "right" if side == "left" else "left")
    X = np.array([nom.x - nom.footstep_x, nom.y - nom.footstep_y]) + perturbation[:2]
    V = np.array([nom.v_x, nom.v_y]) + perturbation[2:]
    lag = int(round(params.latency / DT))
    history, out = [], Walk()
    elapsed = t = 0.0
    while len(out.exchanges) < n_steps and t < t_max:
        if push and len(out.exchanges) == push[0] and push[1] <= elapsed < push[1] + DT - 1e-9:
            V += push[2:]
        history.append((X.copy(), V.copy()))
        Xm, Vm = history[max(len(history) - 1 - lag, 0)]
        plan = capture_step(CaptureStepInput(Xm[0] - foot[0], Vm[0], Xm[1] - foot[1], Vm[1], side,
                                             elapsed - params.latency, step_x, step_y), params)
        out.plans.append(plan)
        out.max_zmp = (max(out.max_zmp[0], abs(plan.zmp_x)), max(out.max_zmp[1], abs(plan.zmp_y)))
        h = min(DT, plan.time_remaining)
        z = foot + (plan.zmp_x, plan.zmp_y)
        for i in range(2):
            X[i], V[i] = propagate(X[i], V[i], h, params.C, z[i])
        elapsed += h
        t += h
        if plan.time_remaining <= DT:
            rel = X - foot
            out.exchanges.append(Exchange(side, rel[0], V[0], rel[1], V[1], elapsed,
                                          (plan.footstep_x, plan.footstep_y), plan.saturated))
            foot = foot + (plan.footstep_x, plan.footstep_y)
            side = "right" if side == "left" else "left"
            elapsed = 0.0
    return out


def assert_on_cycle(params, ex, step_x, step_y, tol_x=2e-3, tol_v=1e-2):
    nom = nominal_limit_cycle(params, step_x, step_y, ex.support)
    assert ex.x == pytest.approx(nom.x, abs=tol_x)
    assert ex.y == pytest.approx(nom.y, abs=tol_x)
    assert ex.v_x == pytest.approx(nom.v_x, abs=tol_v)
    assert ex.v_y == pytest.approx(nom.v_y, abs=tol_v)
    assert ex.step_time == pytest.approx(nom.step_time, abs=DT + 1e-9)
    assert ex.footstep[0] == pytest.approx(nom.footstep_x, abs=tol_x)
    assert ex.footstep[1] == pytest.approx(nom.footstep_y, abs=tol_x)


# --- nominal limit cycle --------------------------------------------------------------------------

@pytest.mark.parametrize("step", [(0.0, 0.0), (0.12, 0.0), (-0.08, 0.0), (0.1, 0.06), (0.0, -0.05)])
@pytest.mark.parametrize("support", ["left", "right"])
def test_nominal_cycle_is_a_lipm_trajectory(step, support):
    """Start of a step (previous exchange seen from the new foot) + LIPM for T = end of the step."""
    other = "right" if support == "left" else "left"
    prev, nom = nominal_limit_cycle(P, *step, other), nominal_limit_cycle(P, *step, support)
    assert prev.step_time == pytest.approx(nom.step_time)
    x, v = propagate(prev.x - prev.footstep_x, prev.v_x, nom.step_time, P.C)
    y, v_y = propagate(prev.y - prev.footstep_y, prev.v_y, nom.step_time, P.C)
    assert (x, v, y, v_y) == pytest.approx((nom.x, nom.v_x, nom.y, nom.v_y), abs=1e-9)
    # lateral apex at alpha; sagittal: over the foot at mid-step with the apex velocity
    y_mid, vy_mid = propagate(prev.y - prev.footstep_y, prev.v_y, nom.step_time / 2, P.C)
    x_mid, vx_mid = propagate(prev.x - prev.footstep_x, prev.v_x, nom.step_time / 2, P.C)
    if step[1] == 0.0:
        assert abs(y_mid) == pytest.approx(P.lateral_apex) and vy_mid == pytest.approx(0.0, abs=1e-12)
    assert x_mid == pytest.approx(0.0, abs=1e-12) and vx_mid == pytest.approx(nom.apex_velocity)


def test_nominal_in_place_values():
    nom = nominal_limit_cycle(P, 0.0, 0.0, "left")
    assert nom.step_time == pytest.approx(P.nominal_step_time)
    assert (nom.x, nom.v_x, nom.footstep_x) == (0.0, 0.0, 0.0)
    assert nom.footstep_y == pytest.approx(-P.foot_separation)  # swing foot is the right one
    assert nominal_limit_cycle(P, 0.0, 0.0, "right").footstep_y == pytest.approx(P.foot_separation)
    assert 0.0 < P.lateral_apex < P.foot_separation / 2
    # stepping sideways is slower; the wide step is taken by the foot on the side of motion
    side = nominal_limit_cycle(P, 0.0, 0.06, "right")
    assert side.step_time > nom.step_time
    assert side.footstep_y == pytest.approx(P.foot_separation + 0.06)
    assert nominal_limit_cycle(P, 0.0, 0.06, "left").footstep_y == pytest.approx(-P.foot_separation)


@pytest.mark.parametrize("params", [P0, P], ids=["no latency", "latency"])
@pytest.mark.parametrize("step", [(0.0, 0.0), (0.1, 0.0), (0.08, 0.05)])
def test_controller_on_the_cycle_returns_the_cycle(params, step):
    """At every phase of the nominal step the plan is the nominal one and the ZMP stays centred."""
    prev, nom = nominal_limit_cycle(params, *step, "right"), nominal_limit_cycle(params, *step, "left")
    for t in np.arange(0.0, nom.step_time - 0.05, 0.05):
        t_meas = t - params.latency  # the state the estimator reports is latency old
        x, v = propagate(prev.x - prev.footstep_x, prev.v_x, t_meas, params.C)
        y, v_y = propagate(prev.y - prev.footstep_y, prev.v_y, t_meas, params.C)
        plan = capture_step(CaptureStepInput(x, v, y, v_y, "left", t_meas, *step), params)
        assert plan.time_remaining == pytest.approx(nom.step_time - t, abs=1e-9)
        assert plan.step_time == pytest.approx(nom.step_time, abs=1e-9)
        assert (plan.footstep_x, plan.footstep_y) == pytest.approx((nom.footstep_x, nom.footstep_y), abs=1e-9)
        assert (plan.zmp_x, plan.zmp_y) == pytest.approx((0.0, 0.0), abs=1e-9)
        assert not plan.saturated


# --- convergence to the limit cycle ---------------------------------------------------------------

@pytest.mark.parametrize("params", [P0, P], ids=["no latency", "latency"])
@pytest.mark.parametrize("step", [(0.0, 0.0), (0.1, 0.0), (-0.06, 0.0), (0.08, 0.05)])
def test_limit_cycle_attracts_perturbed_start(params, step):
    out = walk(params, 10, *step, perturbation=(0.015, -0.01, 0.12, 0.08))
    assert len(out.exchanges) == 10
    first = out.exchanges[0]
    nom = nominal_limit_cycle(params, *step, first.support)
    assert abs(first.v_x - nom.v_x) + abs(first.v_y - nom.v_y) > 0.02  # really perturbed
    for ex in out.exchanges[-4:]:
        assert_on_cycle(params, ex, *step)


def test_command_change_is_followed():
    """Start from the in-place cycle, command a forward step: its cycle is reached."""
    still, forward = nominal_limit_cycle(P, 0.0, 0.0, "right"), nominal_limit_cycle(P, 0.1, 0.0, "right")
    dx = (still.x - still.footstep_x) - (forward.x - forward.footstep_x)
    out = walk(P, 8, 0.1, 0.0, perturbation=(dx, 0.0, still.v_x - forward.v_x, 0.0))
    assert out.plans[0].zmp_x < -0.01  # the ZMP moves back to accelerate the CoM
    for ex in out.exchanges[-3:]:
        assert_on_cycle(P, ex, 0.1, 0.0)


# --- capture --------------------------------------------------------------------------------------

@pytest.mark.parametrize("dv", [0.15, 0.3])
@pytest.mark.parametrize("t_push", [0.05, 0.2])
def test_capture_step_brings_com_to_rest_over_new_foot(dv, t_push):
    """Pushed forward while stepping in place: simulate the step under the controller, switch
    support to its footstep, then with the ZMP at the new foot the sagittal CoM comes to rest
    over it (it was placed at the capture point) and the lateral apex is alpha."""
    prev = nominal_limit_cycle(P0, 0.0, 0.0, "right")
    x, v = propagate(prev.x - prev.footstep_x, prev.v_x, t_push, P0.C)
    y, v_y = propagate(prev.y - prev.footstep_y, prev.v_y, t_push, P0.C)
    v += dv
    elapsed = t_push
    while True:
        plan = capture_step(CaptureStepInput(x, v, y, v_y, "left", elapsed), P0)
        h = min(DT, plan.time_remaining)
        x, v = propagate(x, v, h, P0.C, plan.zmp_x)
        y, v_y = propagate(y, v_y, h, P0.C, plan.zmp_y)
        elapsed += h
        if plan.time_remaining <= DT:
            break
    assert plan.footstep_x >= -1e-12 and not plan.step_x_saturated
    if dv > 0.2:
        assert plan.footstep_x > 0.02  # beyond what the ZMP alone absorbs
    x, y = x - plan.footstep_x, y - plan.footstep_y
    assert capture_point(x, v, P0.C) == pytest.approx(0.0, abs=1e-6)
    for t in (0.5, 1.0, 2.0):  # xi = 0: x(t) = x0 e^{-wt}, v = -w x, to rest over the foot
        xt, vt = propagate(x, v, t, P0.C)
        assert abs(xt) <= abs(x) * np.exp(-P0.omega * t) + 1e-6
        assert abs(vt) <= P0.omega * abs(x) * np.exp(-P0.omega * t) + 1e-5
    yy, _ = propagate(y, v_y, np.linspace(0.0, 0.6, 601), P0.C)
    assert np.min(np.abs(yy)) == pytest.approx(P0.lateral_apex, abs=2e-4)


@pytest.mark.parametrize("params", [P0, P], ids=["no latency", "latency"])
@pytest.mark.parametrize("step_x", [0.0, 0.1])
@pytest.mark.parametrize("dv", [0.6, -0.6], ids=["from behind", "from the front"])
def test_big_push_is_recovered_in_a_few_steps(params, step_x, dv):
    """A push mid-step (0.6 m/s, ~4.5 N s on a 7.5 kg robot) saturates the first step, which is
    taken early; within four steps the walk is back on its limit cycle."""
    out = walk(params, 12, step_x, push=(2, 0.2, dv, 0.0))
    assert len(out.exchanges) == 12
    rescue = out.exchanges[2]
    assert rescue.saturated and rescue.footstep[0] == pytest.approx(np.sign(dv) * params.max_step_x)
    assert rescue.step_time < nominal_limit_cycle(params, step_x, 0.0, "left").step_time - 0.05
    for ex in out.exchanges[7:]:
        assert_on_cycle(params, ex, step_x, 0.0)
    assert out.max_zmp[0] <= params.max_zmp_x + 1e-12 and out.max_zmp[1] <= params.max_zmp_y + 1e-12


@pytest.mark.parametrize("dv_y", [-0.3, 0.2], ids=["towards swing side", "towards support side"])
def test_lateral_push_is_recovered(dv_y):
    """Pushed sideways on the left foot (swing foot right, -y): the step timing and width adapt."""
    out = walk(P, 10, 0.05, push=(2, 0.15, 0.0, dv_y))
    rescue = out.exchanges[2]
    nominal = nominal_limit_cycle(P, 0.05, 0.0, rescue.support)
    assert rescue.support == "left"
    if dv_y < 0:  # towards the swing foot: step early and wide
        assert rescue.step_time < nominal.step_time and rescue.footstep[1] < nominal.footstep_y - 0.02
    else:  # back over the stance foot: step late
        assert rescue.step_time > nominal.step_time
    for ex in out.exchanges[6:]:
        assert_on_cycle(P, ex, 0.05, 0.0)


def test_too_big_a_push_is_not_recovered():
    """Beyond the capturability of max_step_x the LIPM falls: the controller saturates, no miracle."""
    out = walk(P0, 6, push=(2, 0.2, 2.0, 0.0))
    assert all(ex.saturated for ex in out.exchanges[2:])
    assert out.exchanges[-1].v_x > 2.0


# --- limits and symmetry --------------------------------------------------------------------------

def _random_inputs(n, scale, rng):
    for _ in range(n):
        yield CaptureStepInput(
            x=rng.normal(0, 0.1 * scale), v_x=rng.normal(0, 0.5 * scale),
            y=rng.normal(0, 0.06 * scale), v_y=rng.normal(0, 0.3 * scale),
            support=rng.choice(["left", "right"]), elapsed=rng.uniform(0, 1.0 * scale),
            step_x=rng.normal(0, 0.2 * scale), step_y=rng.normal(0, 0.1 * scale),
            step_yaw=rng.normal(0, 0.5 * scale))


def _check_limits(plan: StepPlan, inp: CaptureStepInput, p: CaptureStepParams):
    values = [plan.time_remaining, plan.step_time, plan.footstep_x, plan.footstep_y, plan.footstep_yaw,
              plan.zmp_x, plan.zmp_y]
    assert np.all(np.isfinite(values))
    assert plan.time_remaining >= 0.0
    assert plan.step_time <= max(p.max_step_time, inp.elapsed + p.latency) + 1e-9
    assert plan.step_time >= min(p.min_step_time, p.max_step_time) - 1e-9 or plan.time_remaining == 0.0
    assert abs(plan.footstep_x) <= p.max_step_x + 1e-12
    assert p.min_step_y - 1e-12 <= abs(plan.footstep_y) <= p.max_step_y + 1e-12
    assert np.sign(plan.footstep_y) == (1.0 if inp.support == "right" else -1.0)  # no crossing steps
    assert abs(plan.footstep_yaw) <= p.max_step_yaw + 1e-12
    assert abs(plan.zmp_x) <= p.max_zmp_x + 1e-12 and abs(plan.zmp_y) <= p.max_zmp_y + 1e-12


@pytest.mark.parametrize("scale", [1.0, 10.0, 1000.0])
def test_limits_respected_for_extreme_inputs(scale):
    rng = np.random.default_rng(int(scale))
    n_sat = 0
    for inp in _random_inputs(300, scale, rng):
        plan = capture_step(inp, P)
        _check_limits(plan, inp, P)
        n_sat += plan.saturated
    assert n_sat > 0


def test_saturation_flags():
    plan = capture_step(CaptureStepInput(0.0, 3.0, -0.05, -0.2, "left", 0.1, step_yaw=2.0), P)
    assert plan.step_x_saturated and plan.footstep_x == P.max_step_x
    assert plan.zmp_x_saturated and plan.zmp_x == P.max_zmp_x
    assert plan.yaw_saturated and plan.footstep_yaw == P.max_step_yaw
    assert plan.step_time == pytest.approx(P.min_step_time)  # step as early as allowed
    late = capture_step(CaptureStepInput(0.0, 0.0, -0.03, 0.0, "left", 2.0), P)
    assert late.time_remaining == 0.0 and late.timing_saturated


def _mirror(inp: CaptureStepInput) -> CaptureStepInput:
    return replace(inp, y=-inp.y, v_y=-inp.v_y, step_y=-inp.step_y, step_yaw=-inp.step_yaw,
                   support="right" if inp.support == "left" else "left")


def test_left_right_mirror_symmetry():
    rng = np.random.default_rng(7)
    for inp in _random_inputs(200, 1.0, rng):
        a, b = capture_step(inp, P), capture_step(_mirror(inp), P)
        assert (b.time_remaining, b.step_time, b.footstep_x, b.zmp_x) == pytest.approx(
            (a.time_remaining, a.step_time, a.footstep_x, a.zmp_x), abs=1e-12)
        assert (b.footstep_y, b.footstep_yaw, b.zmp_y) == pytest.approx(
            (-a.footstep_y, -a.footstep_yaw, -a.zmp_y), abs=1e-12)
        assert b.saturated == a.saturated


def test_walk_mirror_symmetry():
    """A perturbed sideways walk starting on the left foot mirrors the one starting on the right."""
    a = walk(P, 8, 0.1, 0.04, perturbation=(0.01, 0.01, 0.1, 0.05), support="left")
    b = walk(P, 8, 0.1, -0.04, perturbation=(0.01, -0.01, 0.1, -0.05), support="right")
    assert len(a.exchanges) == len(b.exchanges) == 8
    for ea, eb in zip(a.exchanges, b.exchanges):
        assert ea.support != eb.support
        assert (eb.x, eb.v_x, eb.step_time, eb.footstep[0]) == pytest.approx(
            (ea.x, ea.v_x, ea.step_time, ea.footstep[0]), abs=1e-9)
        assert (eb.y, eb.v_y, eb.footstep[1]) == pytest.approx((-ea.y, -ea.v_y, -ea.footstep[1]), abs=1e-9)


def test_invalid_support_rejected():
    with pytest.raises(ValueError):
        capture_step(CaptureStepInput(0.0, 0.0, 0.0, 0.0, "middle"), P)


def test_params_and_io_are_frozen():
    with pytest.raises(AttributeError):
        P.C = 1.0
    assert P.omega == pytest.approx(np.sqrt(21.8))
