"""The walk command a service holds until the orchestrator sends one, from the environment.

=================  ========  =====================================================
variable           default   meaning
=================  ========  =====================================================
BIPED_MODE         open_loop controller mode (interfaces.MODES)
BIPED_STEP_SIZE    0         step size: ``x[,y[,yaw]]`` in m/step, m/step, rad/step
BIPED_LEARNING     1         ``1``: the learner updates its models, ``0``: it only answers
=================  ========  =====================================================

Every controller latches the same command, so a stack started with these variables (docker
compose with no orchestrator, `biped up`) walks in that mode from its first tick; a
WalkCommand on the bus replaces it. A value that is not a valid WalkCommand is a
ParamsError naming the variable.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from interfaces import MODES, WalkCommand
from services.runtime.params import ParamsError


def startup_command(env: Mapping[str, str] = os.environ) -> WalkCommand:
    """The WalkCommand of BIPED_MODE, BIPED_STEP_SIZE and BIPED_LEARNING (module docstring)."""
    mode = env.get("BIPED_MODE", "").strip() or "open_loop"
    if mode not in MODES:
        raise ParamsError(f"BIPED_MODE: {mode!r} is not one of {', '.join(MODES)}")
    text = env.get("BIPED_STEP_SIZE", "").strip() or "0"
    try:
        size = [float(v) for v in text.split(",")]
    except ValueError:
        raise ParamsError(f"BIPED_STEP_SIZE: {text!r} is not x[,y[,yaw]] (numbers)") from None
    if len(size) > 3:
        raise ParamsError(f"BIPED_STEP_SIZE: {text!r} has more than 3 components (x, y, yaw)")
    learning = env.get("BIPED_LEARNING", "").strip() or "1"
    if learning not in ("0", "1"):
        raise ParamsError(f"BIPED_LEARNING: {learning!r} is not 0 or 1")
    try:
        return WalkCommand(tick=0, t=0.0, mode=mode, step_size=(size + [0.0, 0.0])[:3], learning=learning == "1")
    except ValueError as exc:
        raise ParamsError(f"BIPED_STEP_SIZE: {str(exc).removeprefix('invalid: ').split(' - at ')[0]}") from None


def describe(command: WalkCommand) -> str:
    """A WalkCommand in one line, as a controller reports the one it holds (health ``info["command"]``)."""
    size = ",".join(f"{v:g}" for v in command.step_size)
    since = f" from episode {command.from_episode}" if command.learning and command.from_episode else ""
    return f"{command.mode} {size} learning {'on' if command.learning else 'off'}{since}"
