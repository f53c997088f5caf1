"""Pendulum-cart reference model: the trunk as an inverted pendulum on the legs.

This is the model from which the learning gradient G(theta_E, S_E) is derived
(Missura & Behnke, "Online Learning of Bipedal Walking Stabilization": "a gradient
function G(theta_E, S_E) based on the pendulum-cart model that resembles the
angular dynamics of a biped and suggests a change of the step size"). The same
equations are implemented in C in ``plant/fmu/src`` and exported as the FMI 2.0
FMU ``PendulumCart.fmu``; ``tests/test_fmu.py`` proves the two agree.

Physics
-------
A point mass ``m`` on a massless rod of length ``l`` is hinged on a cart of mass
``M`` that moves along the horizontal x axis (x forward). The cart stands for the
legs / the support point, the pendulum for the trunk (in fact for the whole body
tipping about the foot, see *Parameters*). ``theta`` is the pendulum angle from
the vertical, **positive = leaning forward** (mass at x + l sin(theta), i.e. on the
+x side of the pivot), the same sign as trunk pitch in ``interfaces.robot``.
A viscous rotational damper ``d`` acts in the hinge.

Lagrange's equations with T = 1/2 (M+m) v^2 + m l cos(theta) v theta_dot
+ 1/2 m l^2 theta_dot^2 and V = m g l cos(theta) give::

    m l^2 theta''  =  m g l sin(theta) - m l a cos(theta) - d theta'        (1)
    (M+m) a + m l (cos(theta) theta'' - sin(theta) theta'^2)  =  F           (2)

Dividing (1) by m l gives the model equation of the learning gradient plus damping::

    l theta''  =  g sin(theta) - a cos(theta) - (d / (m l)) theta'

The input is the cart acceleration ``a`` (the legs are position controlled, so
their acceleration is what the robot commands). Equation (2) gives the horizontal
force ``F`` the legs must exert on the cart to realise ``a`` (output
:func:`cart_force`); solving (1) and (2) together for (a, theta'') with F as
input gives the force-input variant :func:`derivatives_force`.

Sign check: a forward cart acceleration (a > 0) with the pendulum upright gives
theta'' = -a/l < 0: the trunk tips **backward** (the legs run away under it).

State (``state`` arrays are ordered like this table)
----------------------------------------------------

=====  ===========  =======  =============================================
index  name         unit     meaning
=====  ===========  =======  =============================================
0      x            m        cart (pivot / support point) position
1      v            m/s      cart velocity
2      theta        rad      pendulum angle from vertical, + = forward
3      theta_dot    rad/s    pendulum angular rate
=====  ===========  =======  =============================================

Input
-----

=====  =======  ============================================================
name   unit     meaning
=====  =======  ============================================================
a      m/s^2    cart acceleration (force-input variant: ``F`` in N instead)
=====  =======  ============================================================

Parameters (:class:`PendulumCartParams`; the FMU uses the same names/defaults)
-------------------------------------------------------------------------------

=====  ============  ========  ==================================================
name   unit          default   meaning
=====  ============  ========  ==================================================
l      m             0.45      pendulum length (pivot to point mass)
m      kg            4.0       pendulum mass (trunk, arms, head)
M      kg            2.5       cart mass (legs); force-input variant, F output
g      m/s^2         9.81      gravitational acceleration
d      N·m·s/rad     0.0       hinge damping; as a rate constant
                               zeta = d / (m l^2) in 1/s (``params.zeta``)
=====  ============  ========  ==================================================

Why l = 0.45 m: the robot (model/README.md, NimbRo-OP-like kid size, legs
0.2 + 0.2 m, trunk 0.23 m) has its whole-body CoM about 0.45 m above the ground
in the walking posture. The position-controlled hip holds the trunk rigidly on the
stance leg, so after a push the trunk does not swing about the hip (a ~0.1 m
pendulum) but the whole robot tips about the support foot; the IMU trunk angle is
then the angle of that CoM pendulum. With l = h_CoM = 0.45 m the model shares its
time constant omega = sqrt(g/l) = 4.67 1/s with the LIPM (C = g/h) of the analytic
capture-step controller, so the gradient and the controller agree on how fast a
lean grows. m + M = 6.5 kg is the middle of the 6-8 kg mass range; the masses do
not enter the acceleration-input dynamics when d = 0.

Closed forms used by the learning gradient
------------------------------------------
* ``omega = sqrt(g/l)`` (1/s): :func:`omega`.
* Linearised about upright, l theta'' = g theta - a - (d/(m l)) theta'. For a
  constant a: theta_p = a/g, roots r1,2 = (-zeta +- sqrt(zeta^2 + 4 omega^2))/2;
  with zeta = 0, theta(t) = a/g + (theta0 - a/g) cosh(omega t)
  + (theta_dot0/omega) sinh(omega t): :func:`linear_solution`.
* Linear state-space model (A, B) about any operating point, by default upright
  at rest: :func:`linearize`.
* Capture point of the LIPM of height h seen through the trunk angle:
  x = h tan(theta), v = h theta_dot / cos^2(theta), xi = x + v/omega_h with
  omega_h = sqrt(g/h): :func:`capture_point`.
* Step-size correction dS (m) that would have brought the pendulum upright:
  :func:`step_correction` (derivation there).

Units are SI throughout; angles in rad. Credits: the model and its use for the
gradient follow Missura & Behnke; the FMU implements the FMI 2.0 standard of the
Modelica Association (https://fmi-standard.org).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

__all__ = [
    "STATE_NAMES",
    "PendulumCartParams",
    "derivatives",
    "derivatives_force",
    "cart_force",
    "energy",
    "omega",
    "linearize",
    "linear_solution",
    "capture_point",
    "step_correction",
]

#: names of the state components, in ``state`` order (same names in the FMU)
STATE_NAMES: tuple[str, str, str, str] = ("x", "v", "theta", "theta_dot")


@dataclass(frozen=True)
class PendulumCartParams:
    """Model parameters (SI units). Field names equal the FMU parameter names."""

    l: float = 0.45  # m, pendulum length = CoM height of the kid-size robot
    m: float = 4.0  # kg, pendulum (trunk) mass
    M: float = 2.5  # kg, cart (legs) mass
    g: float = 9.81  # m/s^2
    d: float = 0.0  # N·m·s/rad, hinge damping

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {value!r}")
        if self.l <= 0 or self.m <= 0 or self.M < 0 or self.g <= 0 or self.d < 0:
            raise ValueError(f"need l > 0, m > 0, M >= 0, g > 0, d >= 0; got {self}")

    @property
    def zeta(self) -> float:
        """Damping as a rate constant d / (m l^2), 1/s (theta'' gets -zeta theta')."""
        return self.d / (self.m * self.l**2)

    def as_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


DEFAULT_PARAMS = PendulumCartParams()


def derivatives(state: Sequence[float], a: float, params: PendulumCartParams = DEFAULT_PARAMS) -> np.ndarray:
    """d/dt [x, v, theta, theta_dot] for the cart acceleration ``a`` (m/s^2).

    Returns [v (m/s), a (m/s^2), theta_dot (rad/s), theta'' (rad/s^2)] with
    theta'' = (g sin(theta) - a cos(theta)) / l - zeta theta_dot.
    """
    _, v, theta, theta_dot = state
    theta_ddot = (params.g * math.sin(theta) - a * math.cos(theta)) / params.l - params.zeta * theta_dot
    return np.array([v, a, theta_dot, theta_ddot])


def cart_force(state: Sequence[float], a: float, params: PendulumCartParams = DEFAULT_PARAMS) -> float:
    """Horizontal force on the cart (N, + = +x) that produces the acceleration ``a``.

    F = (M + m) a + m l (cos(theta) theta'' - sin(theta) theta_dot^2), eq. (2);
    its negative is the reaction of the trunk on the legs.
    """
    _, _, theta, theta_dot = state
    theta_ddot = derivatives(state, a, params)[3]
    return (params.M + params.m) * a + params.m * params.l * (
        math.cos(theta) * theta_ddot - math.sin(theta) * theta_dot**2
    )


def derivatives_force(state: Sequence[float], F: float, params: PendulumCartParams = DEFAULT_PARAMS) -> np.ndarray:
    """Force-input variant: d/dt [x, v, theta, theta_dot] for a cart force ``F`` (N).

    Solves eqs. (1) and (2) for (a, theta'')::

        [M+m        m l cos]   [a      ]   [F + m l sin theta_dot^2        ]
        [m l cos    m l^2  ] . [theta''] = [m g l sin - d theta_dot        ]
    """
    _, v, theta, theta_dot = state
    m, M, l, g, d = params.m, params.M, params.l, params.g, params.d
    s, c = math.sin(theta), math.cos(theta)
    r1 = F + m * l * s * theta_dot**2
    r2 = m * g * l * s - d * theta_dot
    det = (M + m) * m * l**2 - (m * l * c) ** 2  # = m l^2 (M + m sin^2) > 0 for M > 0
    a = (r1 * m * l**2 - m * l * c * r2) / det
    theta_ddot = ((M + m) * r2 - m * l * c * r1) / det
    return np.array([v, a, theta_dot, theta_ddot])


def energy(state: Sequence[float], params: PendulumCartParams = DEFAULT_PARAMS) -> float:
    """Pendulum energy in the cart frame, J: 1/2 m l^2 theta_dot^2 + m g l cos(theta).

    Conserved for a = 0 and d = 0; with damping dE/dt = -d theta_dot^2.
    """
    _, _, theta, theta_dot = state
    return 0.5 * params.m * params.l**2 * theta_dot**2 + params.m * params.g * params.l * math.cos(theta)


def omega(params: PendulumCartParams = DEFAULT_PARAMS) -> float:
    """Natural rate of the inverted pendulum sqrt(g/l), 1/s."""
    return math.sqrt(params.g / params.l)


def linearize(
    params: PendulumCartParams = DEFAULT_PARAMS,
    state: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    a: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians (A = d f/d state, B = d f/d a) of :func:`derivatives` at (state, a).

    About upright at rest (the default)::

        A = [[0, 1, 0,     0    ],      B = [[ 0  ],
             [0, 0, 0,     0    ],           [ 1  ],
             [0, 0, 0,     1    ],           [ 0  ],
             [0, 0, g/l,  -zeta ]]           [-1/l]]

    Units: A in 1/s resp. 1/s^2 entries, B in s^0 (v row) and rad/m (theta'' row).
    """
    _, _, theta, _ = state
    s, c = math.sin(theta), math.cos(theta)
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[3, 2] = (params.g * c + a * s) / params.l
    A[3, 3] = -params.zeta
    B = np.array([[0.0], [1.0], [0.0], [-c / params.l]])
    return A, B


def linear_solution(
    t: float | np.ndarray,
    theta0: float,
    theta_dot0: float,
    a: float,
    params: PendulumCartParams = DEFAULT_PARAMS,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form (theta(t), theta_dot(t)) of the linearised model for constant ``a``.

    theta'' + zeta theta' - omega^2 theta = -a/l has the particular solution
    theta_p = a/g (the lean that balances the acceleration) and the homogeneous
    roots r1,2 = (-zeta +- sqrt(zeta^2 + 4 omega^2)) / 2 (both real, r1 > 0 > r2)::

        theta(t) = theta_p + c1 exp(r1 t) + c2 exp(r2 t)
        c1 = (theta_dot0 - r2 (theta0 - theta_p)) / (r1 - r2)
        c2 = (r1 (theta0 - theta_p) - theta_dot0) / (r1 - r2)

    Without damping this is theta_p + (theta0 - theta_p) cosh(omega t)
    + (theta_dot0/omega) sinh(omega t). t in s (scalar or array), angles in rad.
    """
    t = np.asarray(t, dtype=float)
    w = omega(params)
    zeta = params.zeta
    theta_p = a / params.g
    e0 = theta0 - theta_p
    if zeta == 0.0:
        theta = theta_p + e0 * np.cosh(w * t) + theta_dot0 / w * np.sinh(w * t)
        theta_dot = e0 * w * np.sinh(w * t) + theta_dot0 * np.cosh(w * t)
        return theta, theta_dot
    root = math.sqrt(zeta**2 + 4.0 * w**2)
    r1, r2 = (-zeta + root) / 2.0, (-zeta - root) / 2.0
    c1 = (theta_dot0 - r2 * e0) / (r1 - r2)
    c2 = (r1 * e0 - theta_dot0) / (r1 - r2)
    theta = theta_p + c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)
    theta_dot = c1 * r1 * np.exp(r1 * t) + c2 * r2 * np.exp(r2 * t)
    return theta, theta_dot


def capture_point(
    theta: float, theta_dot: float, params: PendulumCartParams = DEFAULT_PARAMS, h: float | None = None
) -> float:
    """Capture point xi = x + v/omega_h (m, ahead of the pivot) seen through the trunk angle.

    The CoM of a Linear Inverted Pendulum of constant height ``h`` (m, default
    ``params.l``) that lies on the pendulum's ray sits at x = h tan(theta) ahead of
    the pivot and moves with v = h theta_dot / cos^2(theta); omega_h = sqrt(g/h).
    Defined for |theta| < pi/2.
    """
    h = params.l if h is None else h
    if h <= 0:
        raise ValueError("h must be positive")
    c = math.cos(theta)
    x = h * math.tan(theta)
    v = h * theta_dot / (c * c)
    return x + v / math.sqrt(params.g / h)


def step_correction(
    theta_E: float, theta_dot_E: float = 0.0, params: PendulumCartParams = DEFAULT_PARAMS, h: float | None = None
) -> float:
    """Step-size correction dS (m) that would have brought the pendulum upright.

    Derivation. At the end of a step (support exchange) the new support foot is the
    pivot. Seen as a LIPM of height h about a pivot at position p (relative to the
    foot just placed), the CoM obeys x'' = omega^2 (x - p), omega = sqrt(g/h), with
    x = h tan(theta_E), x' = h theta_dot_E / cos^2(theta_E) at the exchange. Split
    into the divergent component xi = x + x'/omega and the convergent one
    x - x'/omega: xi' = omega (xi - p) and (x - x'/omega)' = -omega (x - x'/omega - p).
    Only p = xi keeps xi from running away; then x -> p and x' -> 0, i.e. the
    pendulum ends at rest upright above the pivot. Had the foot been placed farther
    by dS = xi(theta_E, theta_dot_E) = :func:`capture_point`, the robot would come to
    rest over it. Hence:

    * leaning (or rotating) forward at step end, xi > 0  ->  dS > 0, a longer step;
    * leaning backward, xi < 0  ->  dS < 0, a shorter step;
    * to first order dS = h theta_E + (h/omega) theta_dot_E (m per rad, m per rad/s).

    With theta_dot_E = 0 (the paper's G uses theta_E only) dS = h tan(theta_E).
    """
    return capture_point(theta_E, theta_dot_E, params, h)
