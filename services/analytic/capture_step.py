"""Analytic capture-step controller: step timing, footstep and ZMP from the LIPM.

A closed-form controller in the spirit of Missura & Behnke's capture steps
("Lateral capture steps for bipedal walking", Humanoids 2011; "Self-stable
omnidirectional walking with compliant joints", Humanoids 2013; "Balanced
walking with capture steps", RoboCup 2014). Evaluated once per control tick;
pure function of its inputs (no memory), numpy only. The derivation below is
this project's own; the papers are credited for the strategy (limit cycle,
lateral timing, apex-based foot placement, ZMP as the fine strategy).

Frames: everything is relative to the current support foot, x forward, y left.
The sagittal (x) and lateral (y) axes are two independent LIPMs
x'' = C (x - z_x), y'' = C (y - z_y) (``lipm.py``). Yaw is passed through (the
successive support frames are treated as parallel).

Inputs (``CaptureStepInput``)
=============  ======  =====================================================
field          unit    meaning
=============  ======  =====================================================
x, v_x         m, m/s  CoM sagittal position/velocity in the support-foot frame
y, v_y         m, m/s  CoM lateral position/velocity in the support-foot frame
                       (both laws measure x, y from the CoM rest point
                       com_offset_x, +-com_offset_y; the caller does not)
support        --      ``"left"`` or ``"right"``: the foot currently loaded
elapsed        s       time since the last support exchange
step_x         m       commanded sagittal step size S~_x (+ forward)
step_y         m       commanded additional lateral step beyond hip width
                       S~_y (+ left, 0 = in place)
step_yaw       rad     commanded yaw step (+ counter-clockwise)
runaway        --      steps in a row that ended beyond ``unstable_deviation``
                       on one side (kinematic law's guard; AnalyticNode counts)
=============  ======  =====================================================

Outputs (``StepPlan``)
================  ====  ====================================================
field             unit  meaning
================  ====  ====================================================
time_remaining    s     time from now (input instant + latency) to the
                        support exchange, >= 0
step_time         s     elapsed + latency + time_remaining (step duration)
footstep_x        m     swing-foot landing point rel. to the support foot
footstep_y        m     ... lateral; +-foot_separation in place, + = left foot
footstep_yaw      rad   swing-foot yaw rel. to the support foot
zmp_x, zmp_y      m     ZMP offset inside the support foot for the rest of the
                        step (ankle strategy)
*_saturated       --    True where a limit clipped the value
deviation         m     kinematic law: the momentum step deviation e (0: lipm)
================  ====  ====================================================

Parameters (``CaptureStepParams``; defaults: kid-size robot, CoM height
~0.45 m, leg 0.4 m, i.e. NimbRo-OP cap_gait values scaled to half size)
==================  =====  =====  =============================================
field               unit   dflt   meaning
==================  =====  =====  =============================================
C                   1/s^2  21.8   LIPM constant (g / 0.45 m)
foot_separation     m      0.11   lateral foot distance when stepping in place (URDF)
nominal_step_time   s      0.45   step time of the in-place limit cycle (2.2/s)
latency             s      0.03   age of the input state (sensing, filtering)
max_step_x          m      0.15   |footstep_x| and |step_x| limit
min_step_y          m      0.08   min lateral foot separation |footstep_y|
max_step_y          m      0.20   max lateral foot separation |footstep_y|
max_step_yaw        rad    0.40   |footstep_yaw| and |step_yaw| limit
max_zmp_x           m      0.05   |zmp_x| limit (half the usable foot length)
max_zmp_y           m      0.03   |zmp_y| limit (half the usable foot width)
min_step_time       s      0.25   step_time limits (swing must fit; no stalling)
max_step_time       s      0.70
law                 --     kinem. "kinematic" (``kinematic_step``, the robot
                                  default) or "lipm" (``capture_step`` alone)
com_offset_x        m      0.034  CoM rest point ahead of the foot frame
                                  (calibrated on the simulated robot: in place
                                  it steps ~2 mm forward per step)
com_offset_y        m      0.0    lateral one, towards the swing side
exchange_lag        s      0.08   estimator exchange after the CPG's (kinematic)
sagittal_gain       --     0.5    footstep gain on the momentum step deviation
push_gain           --     1.3    ... beyond push_threshold (capture steps)
push_threshold      m      0.03   deviation where push_gain takes over
runaway_steps       --     3      steps in a row beyond the unstable deviation
                                  (``unstable_deviation``) after which
                                  push_gain is off (kinematic law; see there)
kinematic_max_...   m      0.25   kinematic_max_step_x, kinematic_min_step_time
                    s      0.20   (0.20 s): max_step_x, min_step_time of the
                                  kinematic law (the LIPM values are kept for
                                  law = "lipm")
==================  =====  =====  =============================================
Derived: ``omega = sqrt(C)``; ``lateral_apex`` alpha, the closest lateral
distance of the CoM to the support foot on the in-place limit cycle.

Nominal limit cycle (``nominal_limit_cycle``)
--------------------------------------------
Lateral, with eta = the lateral CoM offset from the support foot measured
towards the swing foot: on every support the CoM comes in, turns at the apex
eta = alpha (v = 0) and leaves, eta(t) = alpha cosh(w (t - t_apex)); orbital
energy -1/2 C alpha^2. Two feet with equal apex distance exchange support
where the energies match, i.e. at the midpoint eta = w_s / 2 of the step width
w_s. In place w_s = d = foot_separation and the step time fixes alpha:
d / 2 = alpha cosh(w T0 / 2). A lateral command S~_y alternates a wide step
(w_s = d + |S~_y|, swing foot on the side of motion) and a closing step
(w_s = d); both last T = (acosh(w1 / 2 alpha) + acosh(w2 / 2 alpha)) / w.
Sagittal, step length S~_x: the CoM enters at -S~_x/2, passes over the foot
at mid-step with the apex velocity v_a and leaves at +S~_x/2:
x(t) = (v_a / w) sinh(w (t - T/2)), so v_a = S~_x w / (2 sinh(w T / 2)) and the
exchange velocity is v_a cosh(w T / 2).

Control law (``capture_step``), each tick
-----------------------------------------
1. Latency: the input describes the robot ``latency`` seconds ago; propagate
   it to now (ZMP at the foot centre) and add the latency to ``elapsed``.
2. Lateral ZMP (timing fine strategy): the constant ZMP that would bring eta
   to the nominal exchange location w_s/2 at the nominal time (``constant_zmp``),
   clipped to the foot.
3. Lateral timing (Missura & Behnke 2011): T = time until eta reaches w_s/2
   while moving towards the swing side (``time_to_position``), under that ZMP;
   never reached -> inf, already past it -> 0; then clipped to the step-time
   limits.
4. Sagittal ZMP (fine strategy, used first): the constant ZMP that brings the
   capture point xi = x + v/w to its nominal exchange value
   xi_n = S~_x/2 + v_n/w at the exchange time T (``capture_point_zmp``),
   clipped to the foot. Unsaturated, this alone keeps the footstep nominal.
   Sagittal timing (this project's addition): if the footstep of step 7
   would exceed max_step_x at T, step earlier, when the capture point reaches
   the farthest capturable value xi_start +- max_step_x
   (``time_to_capture_point``; at once if it is already beyond), but not
   before the minimum step time. The capture point runs away from the ZMP
   exponentially, so the earliest step is the smallest one.
5. Predict the exchange state (x_e, v_e, eta_e, u_e) at T with these ZMPs.
6. Lateral foot placement: step width w_s such that the next apex passes at
   alpha: in the new foot's frame eta' = w_s - eta_e, velocity -u_e, so
   w_s = eta_e + sqrt(alpha^2 + u_e^2 / C) (``distance_for_energy``).
7. Sagittal foot placement. The nominal law is the tanh law
   S = x_e + (v_e / w) tanh(w T/2) (T the nominal step time): the new foot
   lies where the CoM, with the ZMP on it, arrives half a step (tau = T/2)
   after the exchange; from v_e = v_n it arrives there with the nominal apex
   velocity v_a = v_n / cosh(w T/2). A deviation v_e - v_n of the exchange
   velocity is captured in full, not only by its tanh share:
       S = x_e + (v_e / w) tanh(w T/2) + (v_e - v_n)(1 - tanh(w T/2)) / w
         = xi_e - xi_s,      xi_s = -S~_x/2 + v_n/w = (v_a / w) e^{-w T/2},
   i.e. the capture point relative to the new foot starts the next step at its
   nominal value xi_s. For S~_x = 0 this is the capture point. (The pure tanh law,
   and the law matching the apex velocity by energy, leave the sagittal phase
   marginally stable (eigenvalue -1 of the step-to-step map); this one makes
   the divergent component dead-beat and the convergent one decay by
   e^{-w T} per step.)
8. Clip the footstep to the limits (saturated steps are the best feasible:
   each coordinate is the nearest admissible value).

On the simulated robot (stiff servos, CPG-driven) the sagittal LIPM law walks
off: the CPG's stance motion, not a free pendulum, moves the CoM, and stepping
to the capture point keeps any velocity (eigenvalue ~1). ``kinematic_step``
(the default, ``law = "kinematic"``) keeps this law's lateral timing and width
and replaces the sagittal footstep and its early-step timing; see its docstring.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import msgspec
import numpy as np

from interfaces.params import Params
from model import lipm
from model.lipm import (
    capture_point,
    capture_point_zmp,
    constant_zmp,
    distance_for_energy,
    propagate,
    time_to_capture_point,
    time_to_position,
)
from model.robot import FOOT_SEPARATION

Side = Literal["left", "right"]


class CaptureStepParams(Params):
    """Controller parameters; see the module docstring table for units."""

    C: float = 21.8
    foot_separation: float = FOOT_SEPARATION
    nominal_step_time: float = 0.45
    latency: float = 0.03
    max_step_x: float = 0.15
    min_step_y: float = 0.08
    max_step_y: float = 0.20
    max_step_yaw: float = 0.40
    max_zmp_x: float = 0.05
    max_zmp_y: float = 0.03
    min_step_time: float = 0.25
    max_step_time: float = 0.70
    law: Literal["kinematic", "lipm"] = "kinematic"
    com_offset_x: float = 0.034
    com_offset_y: float = 0.0
    exchange_lag: float = 0.08
    sagittal_gain: float = 0.5
    push_gain: float = 1.3
    push_threshold: float = 0.03
    runaway_steps: int = 3
    kinematic_max_step_x: float = 0.25
    kinematic_min_step_time: float = 0.20

    @property
    def omega(self) -> float:
        """omega = sqrt(C), 1/s."""
        return lipm.omega(self.C)

    @property
    def unstable_deviation(self) -> float:
        """e* = push_threshold (push_gain - sagittal_gain) / (push_gain - 1), m: the step deviation the kinematic
        law repeats (gain(e*) = e*); beyond it a deviation the body follows grows step by step (inf if
        push_gain <= 1)."""
        k, k2, e0 = self.sagittal_gain, self.push_gain, self.push_threshold
        return e0 * (k2 - k) / (k2 - 1.0) if k2 > 1.0 else float("inf")

    @property
    def lateral_apex(self) -> float:
        """alpha = (d / 2) / cosh(omega T0 / 2), m: in-place apex distance."""
        return 0.5 * self.foot_separation / float(np.cosh(0.5 * self.omega * self.nominal_step_time))


@dataclass(frozen=True)
class CaptureStepInput:
    """Estimated state and command at one tick; see the module docstring table."""

    x: float
    v_x: float
    y: float
    v_y: float
    support: Side
    elapsed: float = 0.0
    step_x: float = 0.0
    step_y: float = 0.0
    step_yaw: float = 0.0
    runaway: int = 0  # steps in a row that ended beyond unstable_deviation on one side (AnalyticNode counts)


@dataclass(frozen=True)
class StepPlan:
    """Controller output; see the module docstring table."""

    time_remaining: float
    step_time: float
    footstep_x: float
    footstep_y: float
    footstep_yaw: float
    zmp_x: float
    zmp_y: float
    timing_saturated: bool
    step_x_saturated: bool
    step_y_saturated: bool
    yaw_saturated: bool
    zmp_x_saturated: bool
    zmp_y_saturated: bool
    deviation: float = 0.0  # m: the kinematic law's momentum step deviation e at this tick (0 for "lipm")

    @property
    def saturated(self) -> bool:
        """True if any limit was active."""
        return (self.timing_saturated or self.step_x_saturated or self.step_y_saturated
                or self.yaw_saturated or self.zmp_x_saturated or self.zmp_y_saturated)


@dataclass(frozen=True)
class NominalCycle:
    """Nominal state at the end of a step on ``support`` (support-foot frame).

    ``x, v_x, y, v_y`` (m, m/s) is the CoM at the support exchange,
    ``footstep_x, footstep_y`` (m) the nominal landing point of the swing foot,
    ``step_time`` (s) the nominal duration, ``apex_velocity`` (m/s) the
    sagittal CoM velocity at mid-step (over the foot).
    """

    step_time: float
    x: float
    v_x: float
    y: float
    v_y: float
    footstep_x: float
    footstep_y: float
    apex_velocity: float


def _swing_sign(support: Side) -> float:
    """+1 if the swing foot is the left one (support right), else -1: eta = sign * y."""
    if support == "right":
        return 1.0
    if support == "left":
        return -1.0
    raise ValueError(f"support must be 'left' or 'right', not {support!r}")


def _clip(value: float, lo: float, hi: float) -> tuple[float, bool]:
    """(value clipped to [lo, hi], whether it was clipped); nan counts as 0."""
    value = 0.0 if np.isnan(value) else float(value)
    clipped = min(max(value, lo), hi)
    return clipped, clipped != value


def nominal_limit_cycle(params: CaptureStepParams, step_x: float = 0.0, step_y: float = 0.0,
                        support: Side = "left") -> NominalCycle:
    """The limit cycle the controller drives to, at the end of a step on ``support``.

    Commands are clipped like in ``capture_step``. Lateral: apex alpha on both
    feet, exchange at half the step width, widths alternating d + |S~_y| (swing
    foot on the side of motion) and d; T = (acosh(w1/2a) + acosh(w2/2a)) / w.
    Sagittal: exchange at S~_x/2 with velocity v_a cosh(wT/2),
    v_a = S~_x w / (2 sinh(wT/2)). See the module docstring for the derivation.
    """
    sign = _swing_sign(support)
    w, alpha, d = params.omega, params.lateral_apex, params.foot_separation
    sx = float(np.clip(step_x, -params.max_step_x, params.max_step_x))
    sy = float(np.clip(step_y, -(params.max_step_y - d), params.max_step_y - d))
    wide = d + abs(sy)
    width = wide if sign * sy > 0 else d
    other = d if sign * sy > 0 else wide
    T = float((np.arccosh(width / (2 * alpha)) + np.arccosh(other / (2 * alpha))) / w)
    v_apex = sx * w / (2.0 * np.sinh(0.5 * w * T))
    eta = 0.5 * width
    u = float(np.sqrt(params.C * (eta * eta - alpha * alpha)))
    return NominalCycle(step_time=T, x=0.5 * sx, v_x=float(v_apex * np.cosh(0.5 * w * T)),
                        y=sign * eta, v_y=sign * u, footstep_x=sx, footstep_y=sign * width,
                        apex_velocity=float(v_apex))


def _zmp(law, x0: float, v0: float, target: float, T: float, C: float,
         limit: float) -> tuple[float, bool]:
    """A constant-ZMP ``law`` clipped to +-limit; T = 0 gives the limit towards the target (or 0)."""
    z = float(law(x0, v0, target, max(T, 0.0), C))
    if np.isinf(z):
        z = float(np.sign(z)) * limit
    return _clip(z, -limit, limit)


def capture_step(inp: CaptureStepInput, params: CaptureStepParams = CaptureStepParams()) -> StepPlan:
    """One controller evaluation: timing, footstep and ZMP (module docstring, steps 1-8)."""
    p = params
    sign = _swing_sign(inp.support)
    nominal = nominal_limit_cycle(p, inp.step_x, inp.step_y, inp.support)
    eta_out = sign * nominal.y
    xi_out = float(capture_point(nominal.x, nominal.v_x, p.C))
    xi_start = float(capture_point(nominal.x - nominal.footstep_x, nominal.v_x, p.C))

    # 1. latency: from the measurement instant to now, measured from the CoM rest point
    x, v = propagate(inp.x - p.com_offset_x, inp.v_x, p.latency, p.C)
    eta, u = propagate(sign * inp.y - p.com_offset_y, sign * inp.v_y, p.latency, p.C)
    elapsed = inp.elapsed + p.latency

    # 2.-3. lateral ZMP towards nominal timing, then lateral timing
    z_eta, zmp_y_sat = _zmp(constant_zmp, eta, u, eta_out, nominal.step_time - elapsed, p.C, p.max_zmp_y)
    past = eta >= eta_out and u >= 0.0
    T = 0.0 if past else float(time_to_position(eta, u, eta_out, p.C, z_eta, direction=1))
    T, timing_sat = _clip(T, p.min_step_time - elapsed, p.max_step_time - elapsed)
    T = max(T, 0.0)

    # 4. sagittal ZMP towards the nominal exchange capture point; sagittal timing
    z_x, zmp_x_sat = _zmp(capture_point_zmp, x, v, xi_out, T, p.C, p.max_zmp_x)
    overshoot = float(capture_point(*propagate(x, v, T, p.C, z_x), p.C)) - xi_start
    if abs(overshoot) > p.max_step_x:
        xi_limit = xi_start + np.sign(overshoot) * p.max_step_x
        beyond = np.sign(overshoot) * (float(capture_point(x, v, p.C)) - xi_limit) >= 0.0
        T_early = 0.0 if beyond else float(time_to_capture_point(x, v, xi_limit, p.C, z_x))
        T_first = p.min_step_time - elapsed
        timing_sat = timing_sat or T_early < T_first
        T = max(min(T, T_early), T_first, 0.0)
        z_x, zmp_x_sat = _zmp(capture_point_zmp, x, v, xi_out, T, p.C, p.max_zmp_x)

    # 5. exchange state
    x_e, v_e = propagate(x, v, T, p.C, z_x)
    eta_e, u_e = propagate(eta, u, T, p.C, z_eta)

    # 6.-8. foot placement, clipped
    width = float(eta_e + distance_for_energy(u_e, -0.5 * p.C * p.lateral_apex ** 2, p.C))
    width, step_y_sat = _clip(width, p.min_step_y, p.max_step_y)
    step_x, step_x_sat = _clip(float(capture_point(x_e, v_e, p.C)) - xi_start,
                               -p.max_step_x, p.max_step_x)
    yaw, yaw_sat = _clip(inp.step_yaw, -p.max_step_yaw, p.max_step_yaw)

    return StepPlan(time_remaining=T, step_time=elapsed + T,
                    footstep_x=step_x, footstep_y=sign * width, footstep_yaw=yaw,
                    zmp_x=z_x, zmp_y=sign * z_eta,
                    timing_saturated=timing_sat, step_x_saturated=step_x_sat,
                    step_y_saturated=step_y_sat, yaw_saturated=yaw_sat,
                    zmp_x_saturated=zmp_x_sat, zmp_y_saturated=zmp_y_sat)


def kinematic_step(inp: CaptureStepInput, params: CaptureStepParams = CaptureStepParams()) -> StepPlan:
    """The capture-step law for a stiff, position-controlled robot driven by a CPG (``law = "kinematic"``).

    On such a robot the CoM does not swing like a free LIPM: with flat feet the
    CPG's stance motion carries it over the support foot at the kinematic rate
    (S_prev / 2 + S / 2) / T0, and a push shows up as extra velocity that the
    ZMP (inside the foot) brakes only if the next footstep asks for less than
    the robot's momentum carries it. Measured on the simulated robot: walking
    at S~_x, the capture point at the exchange is com_offset_x + 0.975 S~_x,
    which is the kinematic value xi_n = c S~_x, c = 1/2 + 1/(w T0) = 0.976.

    Each tick: t = elapsed + latency + exchange_lag (the estimator reports the
    CPG's exchange ``exchange_lag`` s late), T = T0 - t; the capture point at
    the exchange, extrapolated with the current velocity (the kinematic model;
    exponential LIPM extrapolation would feed the CPG's own stance motion back
    into the footstep with a gain > 1):
        xi_e = (x - com_offset_x) + v (T + 1 / w),
    and the footstep
        S = S~_x + sagittal_gain (xi_e - c S~_x).
    sagittal_gain = 1 steps where the momentum carries the robot (a capture
    point law: any velocity persists); < 1 walks the deviation back to the
    command by a factor ~gain per step. If |S| would exceed max_step_x, step
    earlier (not before min_step_time): at the T where S reaches the limit.
    Lateral: the nominal step width (foot_separation + |S~_y| on the side of
    motion). The ZMP outputs are 0 (the CPG does not realize them).

    Runaway guard (this project's addition): where the body follows the feet, a
    deviation e maps to about gain(e) at the next step, which repeats at
    e* = ``unstable_deviation`` (8 cm) and grows beyond it: a steady run
    (measured: 0.3 m/s backwards under an in-place command after a switch from
    open loop) is as consistent as the command. A push is a transient: once
    ``runaway_steps`` steps in a row have ended beyond e* on one side
    (``inp.runaway``), the footstep is S~ + sagittal_gain e, which walks the
    deviation back, until a step ends inside e* again.
    """
    p = msgspec.structs.replace(params, max_step_x=params.kinematic_max_step_x, min_step_time=params.kinematic_min_step_time)
    w = p.omega
    lateral = capture_step(inp, p)  # lateral timing and width (and the sagittal limits) from the LIPM law
    sx = float(np.clip(inp.step_x, -p.max_step_x, p.max_step_x))
    t = inp.elapsed + p.latency + p.exchange_lag
    x = inp.x - p.com_offset_x + inp.v_x * p.latency
    v = inp.v_x
    k, k2, e0 = p.sagittal_gain, p.push_gain, p.push_threshold
    if inp.runaway >= p.runaway_steps:
        k2 = k
    T = lateral.time_remaining

    def gain(e: float) -> float:
        return k * e + (k2 - k) * float(np.sign(e)) * max(abs(e) - e0, 0.0)

    def kinematic_c(T: float) -> float:
        return 0.5 + 1.0 / (w * max(t + T, p.min_step_time))

    def deviation(T: float) -> float:
        return (x + v * (T + 1.0 / w)) / kinematic_c(T) - sx

    def footstep(T: float) -> float:
        return sx + gain(deviation(T))

    step = footstep(T)
    timing_sat = lateral.timing_saturated
    if abs(step) > p.max_step_x and v * (step - sx) > 0.0 and k2 > 0.0:
        limit = float(np.sign(step)) * p.max_step_x
        c = kinematic_c(T)
        need = (limit - sx) - float(np.sign(limit - sx)) * (k - k2) * e0  # gain(e) = limit - sx
        e_limit = need / k2 if abs(need) > k * e0 else need / max(k, 1e-9)
        T_early = max((c * (e_limit + sx) - x) / v - 1.0 / w, 0.0)
        T_first = max(p.min_step_time - t, 0.0)
        timing_sat = timing_sat or T_early < T_first
        T = max(min(T, T_early), T_first)
        step = footstep(T)
    step, step_x_sat = _clip(step, -p.max_step_x, p.max_step_x)
    return StepPlan(time_remaining=T, step_time=inp.elapsed + p.latency + T, footstep_x=step,
                    footstep_y=lateral.footstep_y, footstep_yaw=lateral.footstep_yaw, zmp_x=0.0,
                    zmp_y=lateral.zmp_y, timing_saturated=timing_sat, step_x_saturated=step_x_sat,
                    step_y_saturated=lateral.step_y_saturated, yaw_saturated=lateral.yaw_saturated,
                    zmp_x_saturated=False, zmp_y_saturated=lateral.zmp_y_saturated, deviation=deviation(T))


def plan_step(inp: CaptureStepInput, params: CaptureStepParams = CaptureStepParams()) -> StepPlan:
    """The law selected by ``params.law``: "kinematic" (``kinematic_step``) or "lipm" (``capture_step``)."""
    if params.law == "kinematic":
        return kinematic_step(inp, params)
    if params.law == "lipm":
        return capture_step(inp, params)
    raise ValueError(f"law must be 'kinematic' or 'lipm', not {params.law!r}")
