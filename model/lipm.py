"""Closed-form Linear Inverted Pendulum Model (LIPM), one horizontal axis.

The CoM moves at constant height over a point foot whose Zero Moment Point
(ZMP) ``z`` is held constant during a segment::

    x'' = C (x - z),        omega = sqrt(C),        C ~ g / h_CoM   (often tuned)

Every function below is a closed-form consequence of this one equation, as used
by the capture-step controllers of Missura & Behnke ("Lateral capture steps for
bipedal walking", Humanoids 2011; "Self-stable omnidirectional walking with
compliant joints", Humanoids 2013; "Balanced walking with capture steps",
RoboCup 2014). The derivations are written out in each docstring.

=========  ======  ==========================================================
symbol     unit    meaning
=========  ======  ==========================================================
x, x0      m       CoM position along the axis, relative to the foot frame
v, v0      m/s     CoM velocity along the axis
z          m       ZMP (constant during the segment), same frame as x
t, T       s       time since the state (x0, v0)
C          1/s^2   pendulum constant, omega = sqrt(C) in 1/s
E          m^2/s^2 orbital energy per unit mass (``orbital_energy``)
=========  ======  ==========================================================

=========================  =====================================================
function                   closed form
=========================  =====================================================
``propagate``              x(t) = z + (x0-z) cosh(wt) + (v0/w) sinh(wt), v(t)
``orbital_energy``         E = 1/2 (v^2 - C (x-z)^2), constant along a segment
``capture_point``          xi = x + v/w
``distance_for_energy``    |x - z| = sqrt((v^2 - 2E) / C)
``time_to_position``       smallest root u = e^{wt} >= 1 of c1 u^2 - (x_T-z) u + c2
``time_to_velocity``       smallest root u >= 1 of c1 u^2 - (v_T/w) u - c2
``time_to_capture_point``  t = ln((xi_T - z) / (xi0 - z)) / w
``constant_zmp``           z with x(T) = x_T
``capture_point_zmp``      z with xi(T) = xi_T
=========================  =====================================================

All functions take floats or numpy arrays and broadcast; scalars in give numpy
scalars (0-d) or floats out. Nothing here knows about feet, sides or steps; that
lives in ``capture_step.py``.
"""

from __future__ import annotations

import math

import numpy as np

#: Tolerance for accepting a root at (numerically) t = 0 in the inverse functions.
_ROOT_TOL = 1e-12


def propagate(x0, v0, t, C, z=0.0):
    """State after time ``t`` under constant ZMP ``z``.

    Solution of x'' = C (x - z)::

        x(t) = z + c1 e^{wt} + c2 e^{-wt},     c1,2 = 1/2 ((x0 - z) +- v0 / w)
        v(t) = w (c1 e^{wt} - c2 e^{-wt})

    equivalently x(t) = z + (x0 - z) cosh(wt) + (v0/w) sinh(wt) and
    v(t) = (x0 - z) w sinh(wt) + v0 cosh(wt). Valid for negative ``t`` too
    (backward propagation). Returns ``(x, v)``.
    """
    w = np.sqrt(C)
    ch, sh = np.cosh(w * t), np.sinh(w * t)
    d0 = np.asarray(x0, dtype=float) - z
    return z + d0 * ch + v0 / w * sh, d0 * w * sh + v0 * ch


def orbital_energy(x, v, C, z=0.0):
    """Orbital energy E = 1/2 (v^2 - C (x - z)^2), conserved while z is constant.

    d/dt E = v x'' - C (x - z) v = 0. E > 0: the CoM passes over the ZMP;
    E < 0: it turns back before reaching it (at the apex |x - z| = sqrt(-2E/C));
    E = 0: it comes to rest over the ZMP or leaves from rest (capture).
    """
    return 0.5 * (np.square(v) - C * np.square(np.asarray(x, dtype=float) - z))


def omega(C: float) -> float:
    """omega = sqrt(C) (1/s): the LIPM's time constant, C = g / h (1/s^2)."""
    return math.sqrt(C)


def capture_point(x, v, C):
    """Instantaneous capture point (divergent component) xi = x + v / omega.

    With the ZMP placed at xi the LIPM comes to rest exactly over it
    (orbital_energy(x, v, C, z=xi) = 0 on the converging branch, c1 = 0). Under a
    constant ZMP it diverges as xi(t) = z + (xi0 - z) e^{wt}.
    """
    return np.asarray(x, dtype=float) + v / np.sqrt(C)


def distance_for_energy(v, E, C):
    """Distance |x - z| from the ZMP at which a CoM with velocity v has orbital energy E.

    Inverts E = 1/2 (v^2 - C d^2):  d = sqrt((v^2 - 2E) / C)  (nan if v^2 < 2E).
    Foot placement by energy (Missura & Behnke): with E = -1/2 C alpha^2 the
    CoM turns back at the apex distance alpha from the new foot (the lateral
    law of ``capture_step``); with E = 1/2 v_apex^2 it passes over the new foot
    at speed v_apex; with E = 0 the foot is at the capture point, d = |v| / w.
    """
    with np.errstate(invalid="ignore"):
        return np.sqrt((np.square(v) - 2.0 * np.asarray(E, dtype=float)) / C)


def _first_time(x0, v0, C, z, a, b, c, direction):
    """Smallest t >= 0 with a u^2 + b u + c = 0, u = e^{wt}; inf if there is none.

    ``direction`` (+1/-1/0, broadcastable) keeps only roots where the velocity
    at the root has that sign (0 keeps all). Uses the cancellation-free quadratic formula
    q = -1/2 (b + sign(b) sqrt(b^2 - 4ac)), u = {q/a, c/q}, which also covers the
    linear case a = 0.
    """
    w = np.sqrt(C)
    a, b, c = np.broadcast_arrays(*(np.asarray(k, dtype=float) for k in (a, b, c)))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4.0 * a * c
        q = -0.5 * (b + np.where(b >= 0, 1.0, -1.0) * np.sqrt(disc))
        best = np.full(a.shape, np.inf)
        for u in (q / a, c / q):
            ok = np.isfinite(u) & (u >= 1.0 - _ROOT_TOL) & (disc >= 0)
            t = np.where(ok, np.log(np.where(ok, u, 1.0)) / w, np.inf)
            t = np.maximum(t, 0.0)
            _, v = propagate(x0, v0, t, C, z)
            ok &= (direction == 0) | (direction * v >= 0)
            best = np.where(ok & (t < best), t, best)
    return best[()]


def time_to_position(x0, v0, x_target, C, z=0.0, direction=0):
    """Earliest time t >= 0 at which the CoM is at ``x_target`` (inf if never).

    With u = e^{wt} the solution of ``propagate`` reads
    x_target - z = c1 u + c2 / u, i.e. the quadratic

        c1 u^2 - (x_target - z) u + c2 = 0,      c1,2 = 1/2 ((x0 - z) +- v0 / w).

    Of its (up to two) roots with u >= 1 the smaller one is returned as
    t = ln(u) / w. ``direction = +1`` (-1) accepts only crossings with v >= 0
    (v <= 0), e.g. "the CoM reaches the support-exchange location while moving
    away from the support foot" (Missura & Behnke 2011/2013, lateral timing).
    """
    w = np.sqrt(C)
    d0 = np.asarray(x0, dtype=float) - z
    c1, c2 = 0.5 * (d0 + v0 / w), 0.5 * (d0 - v0 / w)
    t = _first_time(x0, v0, C, z, c1, -(np.asarray(x_target, dtype=float) - z), c2, direction)
    here = (np.asarray(x0) == x_target) & ((direction == 0) | (direction * np.asarray(v0) >= 0))
    return np.where(here, 0.0, t)[()]  # covers the degenerate c1 = c2 = 0 (at rest on z)


def time_to_velocity(x0, v0, v_target, C, z=0.0):
    """Earliest time t >= 0 at which the CoM velocity is ``v_target`` (inf if never).

    From v(t) = w (c1 u - c2 / u), u = e^{wt}:

        c1 u^2 - (v_target / w) u - c2 = 0,

    smallest root u >= 1, t = ln(u) / w. (E.g. v_target = 0: the time to the
    apex, where the CoM turns back.)
    """
    w = np.sqrt(C)
    d0 = np.asarray(x0, dtype=float) - z
    c1, c2 = 0.5 * (d0 + v0 / w), 0.5 * (d0 - v0 / w)
    return _first_time(x0, v0, C, z, c1, -np.asarray(v_target, dtype=float) / w, -c2, 0)


def constant_zmp(x0, v0, x_T, T, C):
    """The constant ZMP z that brings the CoM from x0 (velocity v0) to x_T in time T.

    Setting x(T) = x_T in x(T) = z + (x0 - z) cosh(wT) + (v0/w) sinh(wT) and
    solving the linear equation for z gives

        z = (x0 cosh(wT) + (v0/w) sinh(wT) - x_T) / (cosh(wT) - 1).

    (It is exact: v0 enters fully through the (v0/w) sinh(wT) term of x(T).) Only the position is
    matched; the arrival velocity is whatever the dynamics give. Undefined for
    T = 0 (cosh(0) - 1 = 0): returns +-inf or nan there, callers clamp.
    """
    w = np.sqrt(C)
    ch = np.cosh(w * np.asarray(T, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (x0 * ch + v0 / w * np.sinh(w * T) - x_T) / (ch - 1.0)


def capture_point_zmp(x0, v0, xi_T, T, C):
    """The constant ZMP z that brings the capture point from xi0 = x0 + v0/w to xi_T in time T.

    The divergent component obeys xi' = w (xi - z), so under a constant ZMP
    xi(T) = z + (xi0 - z) e^{wT}; solving xi(T) = xi_T for z gives

        z = (xi_T - xi0 e^{wT}) / (1 - e^{wT}).

    Controls only the unstable half of the LIPM; the convergent component
    x - v/w decays towards z by itself. Undefined for T = 0 (+-inf / nan).
    """
    e = np.exp(np.sqrt(C) * np.asarray(T, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (xi_T - capture_point(x0, v0, C) * e) / (1.0 - e)


def time_to_capture_point(x0, v0, xi_target, C, z=0.0):
    """Time t >= 0 at which the capture point reaches ``xi_target`` (inf if never).

    From xi(t) = z + (xi0 - z) e^{wt}:  t = ln((xi_target - z) / (xi0 - z)) / w,
    defined when the ratio is >= 1 (xi moves away from z, towards the target).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = (np.asarray(xi_target, dtype=float) - z) / (capture_point(x0, v0, C) - z)
        t = np.log(np.where(ratio >= 1.0 - _ROOT_TOL, ratio, np.nan)) / np.sqrt(C)
    return np.where(np.isnan(t), np.inf, np.maximum(t, 0.0))[()]
