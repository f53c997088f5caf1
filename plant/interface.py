"""What a plant is: the one interface a simulator (or a robot driver in process) implements.

A ``Plant`` owns the clock and the episode: ``tick`` counts control ticks monotonically
over resets (``t = tick * dt``), ``episode`` counts Resets. Each control tick the
caller reads ``sensor_frame()`` (SensorFrame of tick k), computes JointTargets(k) and
calls ``advance(targets)``, which applies the pushes due, steps the physics one control
tick (k -> k + 1), detects a fall (a FallEvent, once per episode) and applies a requested
Reset at the tick's end; ``take_applied()`` then acknowledges the pushes it applied.
``ground_truth()`` is the noise-free state for evaluation only; no controller may read it.
``idle_targets()`` are the joint targets held when none arrived in time (real-time timing).

``plant.shell.serve_plant`` puts any Plant on the bus (lockstep or real time) as the
``plant`` service, and ``orchestrator.inproc.InProcessStack`` drives one without a bus:
a new plant is a class implementing this protocol, a ``serve(config)`` calling
``serve_plant``, and one line in ``orchestrator.stack.PLANTS``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from interfaces import FallEvent, GroundTruth, Push, PushApplied, SensorFrame


class Plant(Protocol):
    tick: int  # control ticks since start, monotonic over resets
    episode: int  # Resets applied so far
    dt: float  # s per control tick

    def request_reset(self, seed: int) -> None:
        """Reset with ``seed`` at the end of the next ``advance`` (a new episode)."""

    def request_push(self, push: Push) -> str | None:
        """Queue a push (it starts on the first tick at or after ``push.tick``); or refuse it: the reason
        (e.g. ``push_limit``: above the plant's maximum impulse)."""

    def take_applied(self) -> list[PushApplied]:
        """The acknowledgements of the pushes applied since the last call (they started this tick)."""

    def advance(self, targets: np.ndarray) -> FallEvent | None:
        """One control tick with ``targets`` (rad, interfaces.robot.JOINT_NAMES order); a new fall or None."""

    def sensor_frame(self) -> SensorFrame:
        """What the robot's sensors read now (tick ``tick``)."""

    def ground_truth(self) -> GroundTruth:
        """The noise-free state now (evaluation only)."""

    def idle_targets(self) -> np.ndarray:
        """The joint targets held when none arrived in time."""
