"""Key-expression catalog: the only place a key is spelled.

``biped/<robot>/<producer>/<topic>``. Admin keys:
``biped/<robot>/alive/<service>`` (liveliness) and ``biped/<robot>/<service>/health``.
"""

from __future__ import annotations

import re

PREFIX = "biped"
_NAME = re.compile(r"^[A-Za-z0-9_\-]{1,32}$")


def _key(robot: str, *parts: str) -> str:
    if not _NAME.match(robot):
        raise ValueError(f"invalid robot name {robot!r}: use 1-32 of [A-Za-z0-9_-]")
    return "/".join((PREFIX, robot, *parts))


def sensors(robot: str) -> str:
    return _key(robot, "plant", "sensors")


def joint_targets(robot: str) -> str:
    return _key(robot, "motion", "joint_targets")


def state(robot: str) -> str:
    return _key(robot, "estimation", "state")


def step(robot: str) -> str:
    return _key(robot, "estimation", "step")


def footstep(robot: str) -> str:
    return _key(robot, "analytic", "footstep")


def offsets(robot: str) -> str:
    return _key(robot, "learning", "offsets")


def command(robot: str) -> str:
    return _key(robot, "orchestrator", "command")


def push(robot: str) -> str:
    return _key(robot, "plant", "push")


def push_applied(robot: str) -> str:
    """The plant's acknowledgement of each push it applied (PushApplied)."""
    return _key(robot, "plant", "push_applied")


def reset(robot: str) -> str:
    return _key(robot, "plant", "reset")


def fall(robot: str) -> str:
    return _key(robot, "plant", "fall")


def safety(robot: str) -> str:
    """SafetyEvent of a robot gateway: a watchdog or a guard told the robot to hold."""
    return _key(robot, "plant", "safety")


def truth(robot: str) -> str:
    """Ground truth of the simulator: evaluation only, never a controller input."""
    return _key(robot, "plant", "truth")


def alive(robot: str, service: str) -> str:
    return _key(robot, "alive", service)


def alive_all(robot: str) -> str:
    """Wildcard matching every liveliness token of a robot."""
    return _key(robot, "alive", "*")


def health(robot: str, service: str) -> str:
    return _key(robot, service, "health")


def service_of_alive_key(key: str) -> str:
    """``biped/r0/alive/motion`` -> ``motion``."""
    return key.rsplit("/", 1)[-1]
