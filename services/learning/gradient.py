"""The learning gradient G(theta_E, S_E): how the last step should have differed.

Own derivation for the 3-D biped, after the idea of Missura & Behnke ("Online
Learning of Bipedal Walking Stabilization"): the trunk state at the end of a step
and the measured step size say whether the step was too short or too long.

Derivation (per horizontal axis; the pendulum-cart model of model.pendulum_cart)
-----------------------------------------------------------------------------------
At the support exchange the body is a pendulum of height h about the old support
foot. A pendulum at angle theta with rate theta_dot has its CoM at x = h tan(theta)
and moving at v = h theta_dot / cos^2(theta) (a LIPM of height h, omega = sqrt(g/h));
its capture point xi_E = x + v/omega (``pendulum_cart.capture_point``) is where a
foot would have to be for the body to come to rest above it. The step put the new
foot at S_E, so xi_E - S_E is the capture point relative to the new foot: positive
means the body keeps falling forward over it, the step was too short by about that
much. On the unperturbed limit cycle this quantity is not zero (walking needs the
CoM to move on), so the reference is its running mean xi_ref over unpushed
steps that walk the command (|S_E - S~| < ref_gate: walking forward, the
start-up ramp's short steps would otherwise set xi_ref for a slower gait and G
would ask for longer steps on every steady step), and the step-size command S~
enters the same way::

    G = (xi_E - S_E) - (xi_ref - S~)        [m]
      = (xi_E - xi_ref) - (S_E - S~)

* leaning / rotating forward more than usual at step end (xi_E > xi_ref)  -> G > 0,
  a longer step; backward -> shorter;
* a step longer than commanded with the usual trunk state (S_E > S~)  -> G < 0.

Without the step-size term G is a pure integrator of the lean and drifts into
overstepping; with it the fixed point is S_E = S~ at the usual trunk state.

``theta source``: the paper uses the trunk angle from the IMU ("trunk"). The
alternative "com" uses the angle of the CoM over the old support foot from the
state estimate, xi_E = x_E + v_E/omega with x_E, v_E the estimated CoM relative to
the old foot. Both plug into the same G.

Lateral: the same in the *outward* frame (+ = toward the side of the swing foot
that just landed), so one learner serves both feet; S~ = foot separation + S~_y.

Lean dead zone (``lean_deadband``, default 0): G = dz(xi_E - xi_ref) - (S_E - S~)
with dz(e) = sign(e) max(|e| - lean_deadband, 0). On this robot the stiff legs and
the CPG carry the CoM at the rate of the steps (``kinematic_step``), so after a
capture step has braked the body it walks on in short, slow steps with the trunk
a little behind its usual angle. With the full lean term the two cancel (G ~ 0),
and the learner sees nothing to correct in those short steps; but it is the step
size that brings the kinematic gait back up to speed. With a dead zone about twice
the lean's spread on quiet steps, a small lean leaves G to the step-size term,
while a push still drives it (measurements: docs/experiments/learning.md, "The
Fig. 5 learner").

Quiet steps: the update rule W += eta G holds whatever W is where G ~ 0, so a
correction learned on pushed states and generalised by the broad receptive
fields to quiet ones would stay there (with the analytic controller the sagittal
offset saturated and quiet walking fell: docs/experiments/learning.md). On a
step with |G| < quiet_band the target is therefore -W(x_i) (W relaxes to zero
where nothing happens), as for the timing below; with ``quiet_target``
"command", a quiet step that also ended with the usual lean (|xi_E - xi_ref| <
quiet_band: nothing was caught in it) teaches its step error instead,
G = -(S_E - S~), so that W settles where the steady steps walk the command. That
is the robot's own tracking error, which the lean reference xi_ref cannot show
(it is the running mean of the same steps): the analytic controller walking in
place steps ~7 mm forward every step, 1.3-1.9 m per minute.

Timing (s): stepping earlier is what catches a push early in a step, in either
direction. G_T = -k_T max(0, |G| - deadband) over the larger of the sagittal and
lateral errors: a step with a large capture error should have come sooner; on
quiet steps G_T = -W_T (decay to the nominal timing where nothing happens).

With ``timing_direction`` the sign follows the LIPM instead: the capture point
over the old foot diverges as d(xi_E)/dT = omega xi_E, so an exchange dT earlier
changes G by -omega xi_E dT. Stepping sooner lowers |G| only where G and xi_E
share a sign (a push from behind: G > 0, xi_E > 0; from the front: both < 0);
a capture step that overshot (G < 0 while the CoM still moves forward, xi_E > 0)
should have come later. G_T = -k_T s max(0, |G| - deadband) with
s = sign(G xi_E) of the axis with the larger |G|, xi_E from the estimated CoM
(the physical divergence, whatever the theta source).

Clipping: theta_E to +-theta_clip (trunk source; a step ending while falling still
teaches, bounded), G to +-max_step, G_T to +-max_dt.

Units: angles rad, rates rad/s, lengths m, time s. Defaults in GradientParams.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import msgspec
from dataclasses import dataclass

from interfaces.params import Fraction, NonNegative, Params, Positive

from model import lipm, pendulum_cart
from model.robot import FOOT_SEPARATION


#: steps that set a reference directly (their plain mean) before the running mean takes over
REFERENCE_STEPS = 5


class GradientParams(Params):
    """The gradient's parameters (units in the comments)."""

    h: Positive = 0.45  # m, CoM height of the pendulum -> LIPM mapping
    g: Positive = 9.81  # m/s^2
    theta_clip: Positive = 0.25  # rad
    max_step: Positive = 0.15  # m, |G| limit (about the largest step correction a push needs)
    max_dt: Positive = 0.12  # s, |G_T| limit
    foot_separation: Positive = FOOT_SEPARATION  # m, nominal lateral step in place (URDF)
    ref_rate: Fraction = 0.05  # 1/step, running-mean rate of xi_ref
    ref_gate: NonNegative = 0.02  # m, steps with |xi_E - xi_ref| above this are "pushed": no reference update;
    # steps with |S_E - S~| above it do not walk the command (start-up ramp, capture steps): none either
    timing_gain: NonNegative = 1.5  # s/m, k_T
    timing_deadband: NonNegative = 0.02  # m
    quiet_band: NonNegative = 0.02  # m, steps with |G| below this are "quiet" (see quiet_target)
    quiet_target: Literal["zero", "command"] = "command"  # on quiet steps W relaxes to zero (G_i = -W(x_i)), or
    # towards the offset that walks the command (G = -(S_E - S~))
    timing_direction: bool = False  # sooner only where sooner lowers |G|, later elsewhere (timing_sign)
    lean_deadband: Annotated[float, msgspec.Meta(ge=0.0, le=0.15)] = 0.0  # m, dead zone of the lean term xi_E - xi_ref

    @property
    def C(self) -> float:
        """LIPM constant g / h, 1/s^2."""
        return self.g / self.h


@dataclass(frozen=True)
class StepEnd:
    """What the gradient needs of one step end, per axis already in the axis' frame (outward for lateral)."""

    theta: float  # rad, trunk angle at step end (pitch, or outward roll)
    theta_rate: float  # rad/s
    com: float  # m, estimated CoM relative to the OLD support foot at the exchange
    com_vel: float  # m/s
    step: float  # m, measured step size S_E
    commanded: float  # m, S~ (for lateral: foot separation + S~_y)


def capture_point_at_step_end(s: StepEnd, source: str, p: GradientParams) -> float:
    """xi_E (m, relative to the old support foot) from the trunk angle or the estimated CoM."""
    if source == "trunk":
        theta = min(max(s.theta, -p.theta_clip), p.theta_clip)
        cart = pendulum_cart.PendulumCartParams(l=p.h, g=p.g)
        return pendulum_cart.capture_point(theta, s.theta_rate, cart)
    if source == "com":
        return float(lipm.capture_point(s.com, s.com_vel, p.C))
    raise ValueError(f"theta source must be 'trunk' or 'com', not {source!r}")


def step_gradient(s: StepEnd, xi_ref: float, source: str, p: GradientParams) -> tuple[float, float]:
    """(G in m, xi_E in m): G = dz(xi_E - xi_ref) - (S_E - S~), clipped to +-max_step; dz the lean dead
    zone (identity at lean_deadband 0)."""
    xi = capture_point_at_step_end(s, source, p)
    lean = xi - xi_ref
    lean = math.copysign(max(abs(lean) - p.lean_deadband, 0.0), lean)
    g = lean - (s.step - s.commanded)
    return min(max(g, -p.max_step), p.max_step), xi


def walks_its_own_error(lean: float, p: GradientParams) -> bool:
    """Whether a quiet step (|G| < quiet_band) teaches its step error -(S_E - S~) rather than the relaxation
    -W: with ``quiet_target`` "command", on a step that also ended with the usual lean (|xi_E - xi_ref| <
    quiet_band, so no push was caught in it). A step that is quiet because it caught a lean relaxes."""
    return p.quiet_target == "command" and abs(lean) < p.quiet_band


def update_reference(xi_ref: float, xi: float, n_steps: int, p: GradientParams) -> float:
    """Running mean of xi_E over unpushed steps (the first steps set it directly)."""
    if n_steps < REFERENCE_STEPS:
        return xi_ref + (xi - xi_ref) / (n_steps + 1)
    if abs(xi - xi_ref) > p.ref_gate:
        return xi_ref
    return xi_ref + p.ref_rate * (xi - xi_ref)


def timing_sign(g_sagittal: float, g_lateral: float, sagittal: StepEnd, lateral: StepEnd,
                p: GradientParams) -> float:
    """+1 where an earlier exchange would have lowered |G| (see the module docstring), -1 where a later one;
    always +1 without ``timing_direction``."""
    if not p.timing_direction:
        return 1.0
    g, end = (g_sagittal, sagittal) if abs(g_sagittal) >= abs(g_lateral) else (g_lateral, lateral)
    return math.copysign(1.0, g * capture_point_at_step_end(end, "com", p))


def timing_gradient(g_sagittal: float, g_lateral: float, current: float, p: GradientParams,
                    direction: float = 1.0) -> float:
    """G_T (s): move the exchange of steps that ended with a large capture error (sooner for
    ``direction`` +1, later for -1); relax to nominal elsewhere."""
    err = max(abs(g_sagittal), abs(g_lateral)) - p.timing_deadband
    g_t = -p.timing_gain * err * direction if err > 0 else -current
    return min(max(g_t, -p.max_dt), p.max_dt)
