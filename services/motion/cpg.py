"""Central Pattern Generator: gait phase + motion primitives -> 12 joint targets.

Follows the open-loop gait of S. Behnke, "Online trajectory generation for
omnidirectional biped walking", ICRA 2006: motion primitives are layered on a
gait phase in the abstract leg space (leg extension, leg angle, foot angle; see
``leg_ik``), which is then mapped to joint angles. Own implementation.

Phase and steps
===============
The gait phase ``phase`` in [0, 2 pi) advances by ``pi f dt`` (f in steps/s),
so one step spans pi. ``support`` is "left" for phase in [0, pi) and "right"
for [pi, 2 pi); each pi crossing is a support exchange (``step_index`` += 1,
``time_in_step`` restarts). The step-local progress s = (phase mod pi) / pi.
``time_remaining`` (s) sets the rate for the rest of the step to
(pi - phase mod pi) / time_remaining, clipped to pi [freq_min, freq_max];
None uses the nominal ``step_freq``.

Footstep command
================
``footstep = (sx, sy, syaw)`` (m, m, rad): where the swing foot's frame (ankle
point) should be relative to the support foot's frame at touchdown, expressed
in the trunk's heading frame (x forward, y left; the support foot frame when
syaw = 0). Stepping in place is (0, +hip_width, 0) when the left leg swings and
(0, -hip_width, 0) when the right leg swings; None means stepping in place.
sx is clipped to +-max_step_x, |sy| to [min_step_y, max_step_y] with the sign
of the swing side, syaw to +-max_step_yaw. The displacement d = s - (0, +-w, 0)
is split symmetrically: at the support exchange the swing foot is at +d/2 and
the support foot at -d/2 relative to their hips (x, y of the ankle; yaw = hip
yaw).

Motion primitives (per leg, summed in abstract leg space)
=========================================================
=============  ==============================================================
primitive      definition
=============  ==============================================================
stance         support foot moves linearly in s to -d/2; a swing foot that
               touches the floor (double support, first and last
               double_support/2 of the step) moves with it
swing          in the swing window the swing foot moves to its touchdown
               target along a cosine profile in s ("remaining distance"
               update: a command change alters the velocity, never the pose)
lift           swing-leg extension += lift sin(pi u), u in [0, 1] over the
               swing window (0.085 -> 3.4 cm shortening, ~2.5 cm sole clearance)
sway           leg roll of both legs -= sway sin(phase + sway_lead): the trunk
               moves over the support foot
lean           trunk lean (pitch, roll in the project convention): ankle
               targets are rotated about the trunk origin into the leaning
               trunk frame and the feet counter-rotated, so footsteps and
               flat feet hold in the upright heading frame
tilt           swing-foot tilt compensation (every mode but open_loop): the swing
               leg is mapped with lean + e, where e is the measured trunk
               attitude minus its slow mean (``tilt_reference_tau``), less
               ``tilt_deadband``, times ``tilt_gain``; so after a push, when
               the whole robot rotates about the support toe, the swing foot
               still lands at its footstep in the heading frame and flat
               (uncompensated, placed in the trunk frame, it touched down
               early and short). e follows the attitude in the swing window,
               is held through the final double support and fades with
               ``tilt_fade`` once the leg supports
=============  ==============================================================

Start-up: the first output is ``plant.sim.biped_sim.standing_pose()`` (for the
default extension); the lean ramps in over ``stand_time`` s of standing (phase
frozen), then sway, lift and the footstep displacement are scaled by a
smoothstep gain ramping 0 -> 1 over ``ramp_time`` s. Outputs are clipped to the
URDF joint limits.

Parameters (``CPGParams``)
==========================
==============  ========  ==========  ==========================================
name            default   unit        notes
==============  ========  ==========  ==========================================
step_freq       2.2       steps/s     nominal; freq_min 1.2, freq_max 4.0 bound
                                      the rate set by time_remaining
extension       0.04      1           standing leg shortening (knee 0.57 rad)
hip_width       0.11      m           nominal lateral ankle distance (URDF)
sway            0.02      rad         leg-roll amplitude; sway_lead 0.3 rad
lift            0.085     1           swing-leg shortening peak (larger lifts
                                      fell open loop in the sim)
double_support  0.2       1           fraction of each step on both feet
lean_pitch      0.05      rad         forward lean: halves the open-loop
                                      forward drift of stepping in place
lean_roll       0.0       rad         lateral lean (+ = left)
stand_time      1.0       s           standing before stepping
ramp_time       4.0       s           1-3 s ramps fell sideways in the sim
                                      (lateral roll resonance near the stride
                                      frequency)
max_step_x      0.25      m           (capture steps after pushes; the open
                                      loop uses <= 0.06) also min_step_y
                                      0.09, max_step_y 0.2 m,
                                      max_step_yaw 0.3 rad
max_foot_speed  1.0       m/s         cap of foot-offset rates (command jumps
                                      late in a step); max_yaw_speed 4 rad/s
tilt_gain       1.0, 0.0  1           tilt compensation gain (pitch, roll);
                                      roll off: pushes here are sagittal and
                                      roll feedback was not measured
tilt_reference  3.0       s           tilt_reference_tau: the tilt error is
                                      taken from a low-pass of the measured
                                      attitude (not the commanded lean): a
                                      steady offset is no error
tilt_deadband   0.03      rad         error ignored; 0 let quiet walking fall
                                      into a backward-walking mode (so did
                                      0.02 against the commanded lean,
                                      before the slow reference)
tilt_max        0.35      rad         clip of the compensated tilt error
tilt_fade       0.03      s           time constant of the support-leg fade
                                      (docs/experiments/motion.md)
carry_urgency   False     --          read by the motion service (modes.py),
                                      not the CPG: an "exchange now" plan of
                                      the old support also starts the new step
                                      at the top rate (experiment)
==============  ========  ==========  ==========================================
"""

from __future__ import annotations

import numpy as np

from interfaces.params import Params
from model.robot import FOOT_SEPARATION, SEGMENT, joint_limits
from services.motion.leg_ik import joints_from_leg, leg_from_ankle


class CPGParams(Params):
    """Gait parameters (SI units, angles in rad, frequencies in steps/s)."""

    step_freq: float = 2.2
    freq_min: float = 1.2
    freq_max: float = 4.0
    extension: float = 0.04
    hip_width: float = FOOT_SEPARATION
    sway: float = 0.02
    sway_lead: float = 0.3
    lift: float = 0.085
    double_support: float = 0.2
    lean_pitch: float = 0.05
    lean_roll: float = 0.0
    stand_time: float = 1.0
    ramp_time: float = 4.0
    max_step_x: float = 0.25
    min_step_y: float = 0.09
    max_step_y: float = 0.2
    max_step_yaw: float = 0.3
    max_foot_speed: float = 1.0
    max_yaw_speed: float = 4.0
    tilt_gain: tuple[float, float] = (1.0, 0.0)
    tilt_deadband: float = 0.03
    tilt_reference_tau: float = 3.0
    tilt_max: float = 0.35
    tilt_fade: float = 0.03
    carry_urgency: bool = False  # motion service, not the CPG: modes.footstep_and_timing


def _cosine(u: float) -> float:
    """Cosine ease 0 -> 1 for u in [0, 1] (clipped)."""
    return 0.5 * (1.0 - np.cos(np.pi * min(max(u, 0.0), 1.0)))


class CPG:
    """Open-loop omnidirectional gait generator; see the module docstring."""

    def __init__(self, params: CPGParams = CPGParams()):
        self.params = params
        lim = joint_limits()
        self._lower, self._upper = lim["lower"], lim["upper"]
        self._leg_len = 2.0 * SEGMENT * (1.0 - params.extension)
        self._hips = np.array([[0.0, 0.5 * params.hip_width, 0.0], [0.0, -0.5 * params.hip_width, 0.0]])
        self.reset()

    def reset(self) -> None:
        """Standing, phase 0 (left support next), start-up ramp restarted."""
        self.phase = 0.0
        self.step_index = 0
        self.time_in_step = 0.0
        self.time = 0.0
        self.offsets = np.zeros((2, 3))  # per leg (left, right): ankle x, y (m), hip yaw (rad) vs nominal
        self.tilt = np.zeros((2, 2))  # per leg: compensated tilt error (pitch, roll), rad
        self.tilt_reference: np.ndarray | None = None  # slow mean of the measured attitude, rad

    @property
    def support(self) -> str:
        return "left" if self.phase < np.pi else "right"

    def gain(self) -> float:
        """Start-up amplitude gain in [0, 1]."""
        p = self.params
        u = min(max((self.time - p.stand_time) / max(p.ramp_time, 1e-9), 0.0), 1.0)
        return u * u * (3.0 - 2.0 * u)

    def step(self, dt: float, footstep=None, time_remaining: float | None = None,
             attitude: tuple[float, float] | None = None) -> np.ndarray:
        """Advance by ``dt`` s and return the 12 joint targets (rad, JOINT_NAMES order).

        ``attitude``: measured trunk (pitch, roll), rad, for the swing-foot tilt
        compensation; None (open loop) keeps the compensation at zero.
        """
        p = self.params
        self.time += dt
        g = self.gain()
        self._update_tilt(dt, attitude)
        if self.time > p.stand_time:
            in_step = self.phase % np.pi
            rate = np.pi * p.step_freq
            if time_remaining is not None:
                rate = (np.pi - in_step) / max(time_remaining, 1e-6)
            rate = min(max(rate, np.pi * p.freq_min), np.pi * p.freq_max)
            ds = rate * dt / np.pi
            s0 = in_step / np.pi
            while ds > 0.0:
                s1 = min(s0 + ds, 1.0)
                if s1 > 1.0 - 1e-9:  # else phase + (s1 - s0) pi can round to exactly 2 pi (or pi) without an exchange
                    s1 = 1.0
                self._advance(s0, s1, footstep, g, rate)
                ds -= s1 - s0
                self.phase += (s1 - s0) * np.pi
                self.time_in_step += (s1 - s0) * np.pi / rate
                if s1 < 1.0:
                    break
                self.phase = np.pi if self.phase < 1.5 * np.pi else 0.0
                self.step_index += 1
                self.time_in_step = 0.0
                s0 = 0.0
        return self._joints(g)

    # ------------------------------------------------------------------ primitives
    def _targets(self, footstep, side: float, g: float) -> np.ndarray:
        """Touchdown displacement d (x, y, yaw) of swing vs support from the command, ramp-scaled."""
        p = self.params
        if footstep is None:
            footstep = (0.0, side * p.hip_width, 0.0)
        sx, sy, syaw = (float(v) for v in footstep)
        sx = min(max(sx, -p.max_step_x), p.max_step_x)
        sy = side * min(max(side * sy, p.min_step_y), p.max_step_y)
        syaw = min(max(syaw, -p.max_step_yaw), p.max_step_yaw)
        return g * np.array([sx, sy - side * p.hip_width, syaw])

    def _advance(self, s0: float, s1: float, footstep, g: float, rate: float) -> None:
        """Move the foot offsets from step progress s0 to s1 (split at the double-support edges)."""
        d = 0.5 * self.params.double_support
        for a, b in ((s0, min(s1, d)), (max(s0, d), min(s1, 1.0 - d)), (max(s0, 1.0 - d), s1)):
            if b > a:
                self._advance_piece(a, b, footstep, g, (b - a) * np.pi / rate, d)

    def _advance_piece(self, s0: float, s1: float, footstep, g: float, dt: float, d: float) -> None:
        p = self.params
        sup, sw = (0, 1) if self.phase < np.pi else (1, 0)
        side = 1.0 if sw == 0 else -1.0
        disp = self._targets(footstep, side, g)
        cap = np.array([p.max_foot_speed, p.max_foot_speed, p.max_yaw_speed]) * dt
        sup_goal = -0.5 * disp
        d_sup = np.clip((sup_goal - self.offsets[sup]) * (s1 - s0) / (1.0 - s0), -cap, cap)
        self.offsets[sup] += d_sup
        if s0 < d or s0 >= 1.0 - d:
            self.offsets[sw] += d_sup
            return
        # touchdown target: +disp/2 plus what the support foot still travels during the final double support
        td = 0.5 * disp + (self.offsets[sup] - sup_goal) * d / (1.0 - s1)
        u0, u1 = (s0 - d) / (1.0 - 2.0 * d), (s1 - d) / (1.0 - 2.0 * d)
        c0, c1 = _cosine(u0), _cosine(u1)
        self.offsets[sw] += np.clip((td - self.offsets[sw]) * (c1 - c0) / (1.0 - c0), -cap, cap)

    def _update_tilt(self, dt: float, attitude: tuple[float, float] | None) -> None:
        """Swing leg: follow the tilt error in the swing window, hold it after; support leg: fade it out."""
        p = self.params
        sup, sw = (0, 1) if self.phase < np.pi else (1, 0)
        fade = np.exp(-dt / max(p.tilt_fade, 1e-9))
        self.tilt[sup] *= fade
        if attitude is None:
            self.tilt[sw] *= fade
            return
        attitude = np.asarray(attitude, dtype=float)
        if self.tilt_reference is None:
            self.tilt_reference = attitude.copy()
        self.tilt_reference += (attitude - self.tilt_reference) * min(dt / max(p.tilt_reference_tau, 1e-9), 1.0)
        if _swing_u(self.phase % np.pi / np.pi, 0.5 * p.double_support) > 0.0:
            error = attitude - self.tilt_reference
            error = np.sign(error) * np.maximum(np.abs(error) - p.tilt_deadband, 0.0)
            self.tilt[sw] = np.clip(np.asarray(p.tilt_gain) * error, -p.tilt_max, p.tilt_max)

    def lean(self) -> tuple[float, float]:
        """Current trunk lean (pitch, roll) in rad: ramped in over the stand time."""
        p = self.params
        u = min(self.time / p.stand_time, 1.0) if p.stand_time > 0.0 else 1.0
        k = u * u * (3.0 - 2.0 * u)
        return k * p.lean_pitch, k * p.lean_roll

    def _joints(self, g: float) -> np.ndarray:
        """Abstract legs from offsets + lift + sway + lean, mapped to joint targets and clipped."""
        p = self.params
        lean = self.lean()
        d = 0.5 * p.double_support
        s = (self.phase % np.pi) / np.pi
        lift = g * p.lift * np.sin(np.pi * _swing_u(s, d))
        sway = -g * p.sway * np.sin(self.phase + p.sway_lead)
        sw = 1 if self.phase < np.pi else 0
        q = np.empty(12)
        ell = self._leg_len
        for leg in (0, 1):
            pitch, roll = lean[0] + self.tilt[leg, 0], lean[1] + self.tilt[leg, 1]
            x, y, yaw = self.offsets[leg]
            upright = self._hips[leg] + [x, y, -np.sqrt(max(ell * ell - x * x - y * y, 1e-6))]
            abstract = leg_from_ankle(_unlean(pitch, roll) @ upright - self._hips[leg], yaw)
            abstract[0] += lift if leg == sw else 0.0
            abstract[1] += sway
            abstract[4] = roll
            abstract[5] = -pitch
            q[6 * leg : 6 * leg + 6] = joints_from_leg(abstract)
        return np.clip(q, self._lower, self._upper)


def _unlean(pitch: float, roll: float) -> np.ndarray:
    """Rotation from the upright (heading) frame to a trunk leaning by (pitch, roll): Rx(roll) Ry(-pitch)."""
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    return np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]]) @ np.array(
        [[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])


def _swing_u(s: float, d: float) -> float:
    """Swing-window coordinate u in [0, 1] of step progress s (0 outside the window)."""
    u = (s - d) / (1.0 - 2.0 * d)
    return u if 0.0 < u < 1.0 else 0.0
