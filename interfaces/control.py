"""Commands and controller outputs: WalkCommand, FootstepPlan, LearnedOffsets."""

from __future__ import annotations

from typing import Literal

import msgspec

from interfaces.base import Count, Message, bounded, vector
from interfaces.robot import STEP_REACH

#: Controller modes: which controllers the CPG listens to.
Mode = Literal["open_loop", "analytic", "learned", "learned_only"]
#: mode -> the controllers whose outputs drive the CPG (the one place the mode topology is spelled):
#: ``analytic`` gives the FootstepPlan (and with it the trunk attitude for the CPG's tilt
#: compensation), ``learning`` the LearnedOffsets; both need ``estimation``.
MODE_CONTROLLERS: dict[str, tuple[str, ...]] = {
    "open_loop": (),
    "analytic": ("estimation", "analytic"),
    "learned": ("estimation", "analytic", "learning"),
    "learned_only": ("estimation", "learning"),
}
MODES: tuple[str, ...] = tuple(MODE_CONTROLLERS)
#: the modes in which the learning service updates its models
LEARNING_MODES: tuple[str, ...] = tuple(m for m, c in MODE_CONTROLLERS.items() if "learning" in c)


def mode_uses(mode: str, controller: str) -> bool:
    """Whether ``controller`` ("estimation", "analytic", "learning") drives the CPG in ``mode``."""
    return controller in MODE_CONTROLLERS[mode]


def mode_services(mode: str) -> tuple[str, ...]:
    """The services a stack runs in ``mode``, in start order (the plant last: it starts the clock)."""
    return (*MODE_CONTROLLERS[mode], "motion", "plant")


class WalkCommand(Message, kw_only=True):
    """Orchestrator -> all controllers. Latched: the latest command holds until the next.

    mode        controller mode, one of MODES
    step_size   commanded step size S~: sagittal x (m/step), lateral y (m/step, added to the
                nominal foot separation; 0 = in place), yaw (rad/step); each within
                the robot's reach interfaces.robot.STEP_REACH
    learning    whether the learning service updates its models (it still answers queries)
    from_episode  the learning service learns (and explores) only in episodes from this one on:
                the one a Reset sent after this command starts, so that the steps the robot takes
                before the Reset do not change what it learns; 0 = at once
    """

    mode: Mode
    step_size: vector(3, -1.0, 1.0) = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    learning: bool = True
    from_episode: Count = 0

    def __post_init__(self) -> None:
        for axis, value, reach in zip("xy", self.step_size, STEP_REACH):
            if abs(value) > reach:
                raise ValueError(f"invalid: step size {axis} {value} beyond the robot's reach {reach} - at `$.step_size`")
        if abs(self.step_size[2]) > STEP_REACH[2]:
            raise ValueError(f"invalid: step yaw {self.step_size[2]} beyond the robot's reach {STEP_REACH[2]} - at `$.step_size`")


class FootstepPlan(Message, kw_only=True):
    """Analytic -> motion, learning. Published every tick.

    support         current support foot
    footstep        where the swing foot lands, relative to the support foot in the
                    support frame: x (m), y (m, positive when the left foot swings), yaw (rad)
    time_remaining  step timing T: time until the next support exchange, s
    zmp_offset      ZMP offset within the support foot (x, y), m
    saturated       True if a step-size, ZMP or timing limit clipped the plan
    """

    support: Literal["left", "right"]
    footstep: vector(3, -1.0, 1.0, "m, m, rad")
    time_remaining: bounded(0.0, 10.0, "s")
    zmp_offset: vector(2, -0.5, 0.5, "m") = msgspec.field(default_factory=lambda: [0.0, 0.0])
    saturated: bool = False


class LearnedOffsets(Message, kw_only=True):
    """Learning -> motion. Published every tick: W(theta, theta_dot, S~) -> (dS, dT).

    d_step   offset added to the footstep (x, y), m
    d_time   offset added to the step timing, s
    d_ankle  offset added to the support ankle's pitch target (a self-exploration burst), rad
    n_updates  number of model updates so far (0 = untrained)
    """

    d_step: vector(2, -0.5, 0.5, "m")
    d_time: bounded(-2.0, 2.0, "s") = 0.0
    d_ankle: bounded(-0.5, 0.5, "rad") = 0.0
    n_updates: Count = 0
