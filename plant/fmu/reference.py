"""Reference simulation of the pendulum-cart model: the nonlinear equations integrated by scipy.

What the FMU (``src/``) is checked against (``check.py``, ``tests/test_fmu.py``): the
model equations of ``model.pendulum_cart`` integrated with ``solve_ivp`` at tight
tolerances. Units SI, angles rad; state order ``model.pendulum_cart.STATE_NAMES``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from model.pendulum_cart import PendulumCartParams, derivatives, derivatives_force


@dataclass(frozen=True)
class Trajectory:
    """Result of :func:`simulate`: samples at ``t`` (s); states in SI units."""

    t: np.ndarray
    x: np.ndarray  # m
    v: np.ndarray  # m/s
    theta: np.ndarray  # rad
    theta_dot: np.ndarray  # rad/s

    @property
    def states(self) -> np.ndarray:
        """(len(t), 4) array in :data:`STATE_NAMES` order."""
        return np.column_stack([self.x, self.v, self.theta, self.theta_dot])


def simulate(
    params: PendulumCartParams,
    t: Sequence[float] | np.ndarray,
    a_of_t: Callable[[float], float],
    x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    *,
    breakpoints: Sequence[float] = (),
    input_is_force: bool = False,
    method: str = "DOP853",
    rtol: float = 1e-12,
    atol: float = 1e-13,
) -> Trajectory:
    """Integrate the nonlinear model with scipy's solve_ivp at tight tolerances.

    ``t``: increasing sample times (s), t[0] is the initial time. ``a_of_t(t)``:
    cart acceleration (m/s^2), or the cart force (N) if ``input_is_force``.
    ``x0``: initial [x, v, theta, theta_dot]. ``breakpoints``: times where the
    input or its slope jumps; the integration restarts there so that the adaptive
    solver never steps across a kink (``a_of_t`` is evaluated strictly inside each
    interval, so at a jump either side's value may be returned).
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 1 or np.any(np.diff(t) < 0):
        raise ValueError("t must be a non-empty increasing 1-D array")
    rhs_model = derivatives_force if input_is_force else derivatives

    cuts = sorted({float(b) for b in breakpoints if t[0] < b < t[-1]})
    edges = [float(t[0]), *cuts, float(t[-1])]
    out = np.empty((t.size, 4))
    y = np.asarray(x0, dtype=float)
    out[t == t[0]] = y
    for t_lo, t_hi in zip(edges[:-1], edges[1:]):
        if t_hi <= t_lo:
            continue
        mask = (t > t_lo) & (t <= t_hi)
        t_eval = np.unique(np.append(t[mask], t_hi))
        # the Runge-Kutta stages also sample the interval's end points; there the
        # input is read one ulp inside, so a jump at a breakpoint is never seen
        inner_lo, inner_hi = np.nextafter(t_lo, t_hi), np.nextafter(t_hi, t_lo)

        def rhs(time: float, y: np.ndarray, lo=inner_lo, hi=inner_hi) -> np.ndarray:
            return rhs_model(y, a_of_t(min(max(time, lo), hi)), params)

        # a first step of at most 1 ms: on the short intervals between input kinks
        # the automatic initial-step guess wastes many rejected steps
        sol = solve_ivp(rhs, (t_lo, t_hi), y, method=method, rtol=rtol, atol=atol, t_eval=t_eval,
                        first_step=min(t_hi - t_lo, 1e-3))
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on [{t_lo}, {t_hi}]: {sol.message}")
        out[mask] = sol.y.T[np.searchsorted(t_eval, t[mask])]
        y = sol.y[:, -1]
    return Trajectory(t=t, x=out[:, 0], v=out[:, 1], theta=out[:, 2], theta_dot=out[:, 3])

