"""`biped walk`, `biped push`, `biped reset`: act on a running stack with the orchestrator's own messages.

For an operator at the host (or any machine on the Zenoh network) and a stack started by
`biped up`, docker compose or a gateway: each command opens a client session (the
orchestrator's role when credentials are configured), sends one message and, for push and
reset, waits for the plant to confirm it:

* ``walk``   WalkCommand (mode, step size, learning), latched by every controller; done when the
             motion service's health says it holds it (sent again until then);
* ``push``   Push scheduled ``--lead`` s after the plant's current tick; done when the plant's
             PushApplied arrives (a push it refuses, e.g. above its maximum, times out);
* ``reset``  Reset with ``--seed``; done when ground truth of the new episode arrives.

Each prints one line (or one JSON object with ``--json``) and exits 0; a user error or a stack
that does not answer within ``--timeout`` s is one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
import time

import zenoh

from interfaces import MODES, GroundTruth, PushApplied, WalkCommand
from interfaces.robot import CONTROL_DT
from orchestrator.arguments import non_negative_int, positive_float
from orchestrator.link import RobotLink
from services.runtime import health
from services.runtime.command import describe
from services.runtime.config import RuntimeConfig
from services.runtime.security import CredentialsError, one_line


class OperateError(RuntimeError):
    """The stack did not answer as expected (one line)."""


def configure_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default=None, help="robot namespace (default BIPED_ROBOT or r0)")
    parser.add_argument("--timeout", type=positive_float, default=10.0,
                        help="s to wait for the stack (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def configure_walk(parser: argparse.ArgumentParser) -> None:
    configure_common(parser)
    parser.add_argument("--mode", choices=MODES, required=True, help="controller mode")
    parser.add_argument("--step-size", type=float, nargs="+", default=[0.0], metavar="S",
                        help="sagittal x [lateral y [yaw]] in m/step, m/step, rad/step (default 0: in place)")
    parser.add_argument("--no-learning", action="store_true", help="the learner answers but does not update")


def configure_push(parser: argparse.ArgumentParser) -> None:
    configure_common(parser)
    parser.add_argument("impulse", type=float, help="impulse, N s")
    parser.add_argument("--direction", type=float, nargs=2, default=[1.0, 0.0], metavar=("X", "Y"),
                        help="world direction (default 1 0: from behind)")
    parser.add_argument("--duration", type=positive_float, default=0.1, help="s the force lasts (default %(default)s)")
    parser.add_argument("--lead", type=float, default=0.2,
                        help="s after the plant's current tick (default %(default)s)")


def configure_reset(parser: argparse.ArgumentParser) -> None:
    configure_common(parser)
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="noise seed of the new episode (default %(default)s)")


class Operator:
    """A client session on one robot's stack."""

    def __init__(self, robot: str | None, timeout: float) -> None:
        self.config = RuntimeConfig.from_env(robot=robot)
        self.timeout = timeout
        try:
            self.session = zenoh.open(self.config.zenoh_config("client"))
        except zenoh.ZError as exc:
            raise OperateError(f"cannot open a session to {', '.join(self.config.endpoints)}: {one_line(exc)}") from None
        self.link = RobotLink(self.session, self.config.robot)

    def truth(self) -> GroundTruth:
        """The next ground truth of the robot."""
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            ev = self.link.next_event(left)
            if isinstance(ev, GroundTruth):
                return ev
        raise OperateError(f"no ground truth from {self.config.robot} within {self.timeout:g} s: is its plant running?")

    def walk(self, mode: str, step_size: list[float], learning: bool) -> dict:
        size = (list(step_size) + [0.0, 0.0])[:3]
        try:
            expected = describe(WalkCommand(tick=0, t=0.0, mode=mode, step_size=size, learning=learning))
        except ValueError as exc:
            raise OperateError(f"--step-size: {str(exc).removeprefix('invalid: ').split(' - at ')[0]}") from None
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            self.link.command(mode, size, learning=learning)  # latched: sending it again changes nothing
            motion = health.ask(self.session, self.config.robot, "motion", timeout=min(1.0, left))
            if motion is not None and motion.info.get("command") == expected:
                return {"robot": self.config.robot, "mode": mode, "step_size": size, "learning": learning}
            time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))
        raise OperateError(f"the motion service of {self.config.robot} does not hold the command {expected!r} after "
                           f"{self.timeout:g} s: is it running?")

    def push(self, impulse: float, direction: list[float], duration: float, lead: float) -> dict:
        at = self.truth().tick + max(1, round(lead / CONTROL_DT))
        push_id = secrets.randbelow(2**31)
        self.link.push(at, impulse, direction, duration, push_id=push_id)
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            ev = self.link.next_event(left)
            if isinstance(ev, PushApplied) and ev.push_id == push_id:
                return {"robot": self.config.robot, "applied_tick": ev.tick, "planned_tick": at,
                        "impulse": ev.impulse, "direction": ev.direction, "duration": ev.duration,
                        "episode": ev.episode}
        raise OperateError(f"{self.config.robot} did not apply the push within {self.timeout:g} s (refused? "
                           "`biped status` lists the plant's rejections)")

    def episode(self) -> int:
        """The plant's current episode, from its health (answered whether ground truth flows or not)."""
        plant = health.ask(self.session, self.config.robot, "plant", timeout=self.timeout)
        if plant is None:
            raise OperateError(f"the plant of {self.config.robot} does not answer its health within "
                               f"{self.timeout:g} s: is it running?")
        return int(plant.info.get("episode") or 0)

    def reset(self, seed: int) -> dict:
        before = self.episode()
        self.link.reset(seed)
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            truth = self.truth()
            if truth.episode > before:
                return {"robot": self.config.robot, "episode": truth.episode, "tick": truth.tick, "seed": seed}
        raise OperateError(f"{self.config.robot} did not start a new episode within {self.timeout:g} s")

    def close(self) -> None:
        self.link.close()
        self.session.close()


def run(args: argparse.Namespace, action: str) -> int:
    """Run ``action`` ('walk', 'push', 'reset') of the parsed ``args``; the exit code."""
    try:
        if action == "push" and not 0.0 < args.impulse <= 100.0:
            raise OperateError(f"impulse: {args.impulse} N s is not in (0, 100]")
        op = Operator(args.robot, args.timeout)
        try:
            if action == "walk":
                result = op.walk(args.mode, args.step_size, not args.no_learning)
            elif action == "push":
                result = op.push(args.impulse, args.direction, args.duration, args.lead)
            else:
                result = op.reset(args.seed)
        finally:
            op.close()
    except (OperateError, CredentialsError, ValueError) as exc:
        print(f"biped {action}: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result) if args.json else " ".join(f"{k}={v}" for k, v in result.items()))
    return 0
