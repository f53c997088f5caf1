"""The gateway's safety logic, without sockets or a bus: datagrams, bus messages and the clock go in, what to
send to the robot and to publish comes out (through an ``Outbox``). docs/robot-protocol.md is its spec.

Safety, as robot drivers do it (a joint command timeout that falls back to holding position, a firmware
watchdog that switches to stiff position mode, a servo timeout):

* **command watchdog**: ``command_timeout_ticks`` SensorFrames in a row without JointTargets (the
  controllers died) -> Hold. Counted in frames, in arrival order, so a gateway that was itself
  descheduled for a while does not mistake its backlog for silence;
* **link watchdog**: no SensorFrame for ``link_timeout`` s of wall time -> link ``lost`` and Hold;
  frames coming back do not end the Hold;
* a robot whose tick goes backwards restarted -> Hold; a fall (IMU tilt past ``fall_tilt``) -> Hold;
* every Hold is a SafetyEvent on the bus and is re-sent with every SensorFrame; while holding no
  JointTargets reach the robot. Only a Reset (a RobotReset the robot answers with a SensorFrame of the
  new episode) ends it, so a gait never resumes mid-step;
* the robot's address is configured or pinned at its first valid datagram; other sources are dropped;
* targets are clamped to the URDF limits and to ``max_joint_step`` rad per tick from the last sent
  target (from the measured angles after a Reset); a non-finite target is a Hold.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
from typing import Protocol

import numpy as np

from interfaces import FallEvent, Hold, JointTargets, Message, Push, Reset, RobotReset, SafetyEvent, SensorFrame
from interfaces.robot import CONTROL_DT
from model.robot import joint_limits
from plant.gateway.protocol import FROM_ROBOT, Datagram, ProtocolError, SequenceCheck, pack, unpack

Address = tuple[str, int]
MAX_SOURCES = 32  # distinct sources counted by name; the rest are counted as "other"
STALE_TICKS = 2  # JointTargets more than this many ticks behind the robot's last frame are dropped


def _counts(counter: collections.Counter[str]) -> str:
    """A counter as health info: "kind n, kind n" by kind, or "none"."""
    return ", ".join(f"{k} {n}" for k, n in sorted(counter.items())) or "none"


class GatewaySettingsError(ValueError):
    """A BIPED_GATEWAY_* variable that cannot be used, or a listen address that cannot be bound."""


class Outbox(Protocol):
    def to_robot(self, data: bytes) -> None:
        """Send a datagram to the robot."""

    def to_bus(self, msg: Message) -> None:
        """Publish a SensorFrame, FallEvent, SafetyEvent, PushApplied or GroundTruth on the robot's key."""


def tilt_of(quat: list[float]) -> float:
    """Angle between the trunk's z axis and the vertical, rad, from a (w, x, y, z) quaternion."""
    w, x, y, z = quat
    zz = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2] of a unit quaternion
    return math.acos(max(-1.0, min(1.0, zz / max(w * w + x * x + y * y + z * z, 1e-12))))


def address(text: str) -> Address:
    """``host:port`` as an address (port 0: any free port, for binding); ValueError naming the text if it is none."""
    host, sep, port = text.strip().rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ValueError(f"{text!r} is not host:port")
    return host, int(port)


@dataclasses.dataclass(frozen=True)
class GatewayConfig:
    """Where the gateway listens and how its guards act (environment: BIPED_GATEWAY_*)."""

    listen: Address = ("127.0.0.1", 7600)  # LISTEN: loopback unless configured otherwise
    robot: Address | None = None  # ROBOT: the robot's address; None pins the first valid sender
    command_timeout_ticks: int = 3  # COMMAND_TIMEOUT_TICKS: this many frames in a row without JointTargets -> Hold
    link_timeout: float = 5 * CONTROL_DT  # LINK_TIMEOUT_S: no SensorFrame this long -> link lost, Hold
    max_joint_step: float = 0.3  # MAX_JOINT_STEP: rad per tick a target may move (30 rad/s)
    fall_tilt: float = math.radians(45.0)  # rad of IMU tilt that is a fall
    reset_resend: float = 0.05  # s between repeats of an unanswered RobotReset
    reset_give_up: float = 2.0  # s after which an unanswered RobotReset is a SafetyEvent

    @classmethod
    def from_env(cls, env=os.environ) -> GatewayConfig:
        """The configuration from BIPED_GATEWAY_LISTEN, _ROBOT, _COMMAND_TIMEOUT_TICKS, _LINK_TIMEOUT_S and
        _MAX_JOINT_STEP; GatewaySettingsError naming the variable if one is not usable."""
        fields: dict = {}
        for name, var, parse in (("listen", "LISTEN", address), ("robot", "ROBOT", address),
                                 ("command_timeout_ticks", "COMMAND_TIMEOUT_TICKS", int),
                                 ("link_timeout", "LINK_TIMEOUT_S", float), ("max_joint_step", "MAX_JOINT_STEP", float)):
            text = env.get(f"BIPED_GATEWAY_{var}", "").strip()
            if not text:
                continue
            try:
                fields[name] = value = parse(text)
            except ValueError:
                expected = {address: "host:port", int: "a whole number", float: "a number"}[parse]
                raise GatewaySettingsError(f"BIPED_GATEWAY_{var}={text!r}: expected {expected}") from None
            if parse is not address and not (math.isfinite(value) and value > 0):
                raise GatewaySettingsError(f"BIPED_GATEWAY_{var}={text!r}: expected a positive number")
        return cls(**fields)


class GatewayCore:
    """One robot's link: the state machine of the module docstring. ``now`` is monotonic wall time, s."""

    def __init__(self, config: GatewayConfig, outbox: Outbox) -> None:
        self.config = config
        self.out = outbox
        self.robot: Address | None = config.robot
        self.link = "waiting"  # waiting (no frame yet) | up | lost
        self.frame: SensorFrame | None = None  # the robot's last SensorFrame
        self.frame_wall: float | None = None
        self.episode_tick = 0  # tick of the first SensorFrame of the robot's current episode
        self.unanswered: int | None = None  # frames since JointTargets last went to the robot (None: not walking)
        self.last_sent: np.ndarray | None = None  # the last positions sent (the rate limit's base)
        self.holding: list[str] = []  # the reasons of the current Hold, in order
        self.pending_reset: RobotReset | None = None
        self._reset_first = self._reset_last = 0.0
        self.fallen_episode = -1
        self.sequence = SequenceCheck()  # the robot's sequence numbers
        self._seq_out = 0
        self._lower, self._upper = joint_limits()["lower"], joint_limits()["upper"]
        self.trips: collections.Counter[str] = collections.Counter()  # SafetyEvents by kind
        self.dropped: collections.Counter[str] = collections.Counter()  # messages not passed on, by reason
        self.problems: collections.Counter[tuple[str, str]] = collections.Counter()  # (source, reason) dropped
        self.clamped = 0  # JointTargets with a joint clamped to its URDF limit
        self.rate_limited = 0  # JointTargets with a joint slowed to max_joint_step
        self.pushes_forwarded = 0

    # ------------------------------------------------------------------ from the robot
    def datagram(self, data: bytes, source: Address, now: float) -> None:
        """A datagram from ``source``: the robot's are checked and passed on, anything else counted and dropped."""
        if self.robot is not None and source != self.robot:
            self._problem(source, "foreign_source")
            return
        try:
            kind, seq, msg = unpack(data)
        except ProtocolError as exc:
            self._problem(source, exc.reason)
            return
        if kind not in FROM_ROBOT:
            self._problem(source, "direction")
            return
        if self.robot is None:
            self.robot = source
        if not self.sequence.take(seq):
            self._problem(source, "out_of_order")
            return
        if kind is Datagram.SENSOR_FRAME:
            self._frame(msg, now)
            if self.sequence.restarted:
                self._hold("robot_restarted", f"the robot's sequence numbers started again at {seq}")
        else:  # PushApplied, GroundTruth: evaluation and acknowledgements, passed on
            self.out.to_bus(msg)

    def _frame(self, frame: SensorFrame, now: float) -> None:
        was_holding = bool(self.holding)
        restarted = self.frame is not None and frame.tick <= self.frame.tick
        if self.frame is None or frame.episode != self.frame.episode:
            self.episode_tick = frame.tick
        self.frame, self.frame_wall, self.link = frame, now, "up"
        if self.pending_reset is not None and frame.episode == self.pending_reset.episode:
            self.pending_reset, self.holding, self.unanswered, self.last_sent = None, [], None, None
        self.out.to_bus(frame)
        if self.unanswered is not None and not self.holding:
            self.unanswered += 1
            if self.unanswered > self.config.command_timeout_ticks:  # this frame is the 4th since the last targets
                self._hold("command_timeout", f"{self.unanswered - 1} SensorFrames without JointTargets")
        if restarted:
            self._hold("robot_restarted", "the robot's tick went back to %d" % frame.tick)
        tilt = tilt_of(frame.imu_quat)
        if tilt > self.config.fall_tilt and self.fallen_episode != frame.episode:
            self.fallen_episode = frame.episode
            self.out.to_bus(FallEvent(tick=frame.tick, t=frame.t, reason="tilt", tilt=tilt,
                                      episode=frame.episode, detail=f"IMU tilt {math.degrees(tilt):.1f} deg"))
            self._hold("fallen", f"IMU tilt {math.degrees(tilt):.1f} deg")
        if was_holding and self.holding:  # held since an earlier frame: repeat (a lost Hold is repaired in a tick)
            self._send(Hold(tick=frame.tick, t=frame.t, reason=self.holding[0]))

    # ------------------------------------------------------------------ from the bus
    def targets(self, msg: JointTargets) -> None:
        """JointTargets from the controllers: to the robot, clamped, unless the gateway holds."""
        if self.frame is None or self.link != "up":
            self.dropped["no_link"] += 1
            return
        if self.holding or self.pending_reset is not None:
            self.dropped["holding"] += 1
            return
        if msg.tick < self.frame.tick - STALE_TICKS or msg.tick < self.episode_tick:  # late, or for the last episode
            self.dropped["stale"] += 1
            return
        q = np.asarray(msg.positions, dtype=float)
        if q.shape != self._lower.shape or not np.isfinite(q).all():
            self._hold("unsafe_targets", "non-finite joint targets")
            return
        clamped = np.clip(q, self._lower, self._upper)
        self.clamped += bool(np.any(clamped != q))
        base = self.last_sent if self.last_sent is not None else np.asarray(self.frame.joint_pos, dtype=float)
        step = self.config.max_joint_step
        too_fast = np.abs(clamped - base) > step
        limited = np.where(too_fast, base + np.sign(clamped - base) * step, clamped)
        self.rate_limited += bool(too_fast.any())
        self.last_sent, self.unanswered = limited, 0
        self._send(JointTargets(tick=msg.tick, t=msg.t, positions=limited.tolist(), phase=msg.phase,
                                support=msg.support))

    def reset(self, msg: Reset, now: float) -> None:
        """A bus Reset: a RobotReset of the next episode, repeated until the robot answers it."""
        tick, t, episode = (self.frame.tick, self.frame.t, self.frame.episode) if self.frame else (0, 0.0, -1)
        if self.pending_reset is None:
            self.pending_reset = RobotReset(tick=tick, t=t, seed=msg.seed, episode=episode + 1)
            self._reset_first = now
        else:  # a second Reset before the robot answered the first: the same episode, the new seed
            self.pending_reset = RobotReset(tick=tick, t=t, seed=msg.seed, episode=self.pending_reset.episode)
        self._reset_last = now
        self._send(self.pending_reset)

    def push(self, msg: Push) -> None:
        """A bus Push: to the robot's push device (a robot without one ignores it)."""
        self.pushes_forwarded += 1
        self._send(msg)

    # ------------------------------------------------------------------ the clock
    def poll(self, now: float, heard: float | None = None) -> None:
        """The link watchdog and the Reset repeats; call every few ms. ``heard``: when the robot's latest datagram
        reached the socket, if that is known before the datagram is handled (a backlog is not silence)."""
        c = self.config
        last = max(self.frame_wall or 0.0, heard or 0.0)
        if self.link == "up" and now - last > c.link_timeout:
            self.link = "lost"
            self._hold("link_lost", f"no SensorFrame for {now - last:.3f} s")
        if self.pending_reset is not None:
            if now - self._reset_first > c.reset_give_up:
                self._safety("reset_unanswered", f"no SensorFrame of episode {self.pending_reset.episode} "
                                                 f"{now - self._reset_first:.1f} s after the Reset")
                self.pending_reset = None
            elif now - self._reset_last >= c.reset_resend:
                self._reset_last = now
                self._send(self.pending_reset)

    # ------------------------------------------------------------------ state for health
    def describe(self, now: float) -> dict[str, str]:
        """The link's state as health info strings."""
        if self.frame is None:
            state = "no robot yet"
        elif self.pending_reset is not None:
            state = "resetting"
        elif self.holding:
            state = "holding: " + ", ".join(self.holding)
        else:
            state = "fallen" if self.fallen_episode == self.frame.episode else "upright"
        return {
            "plant": "gateway", "timing": "realtime", "state": state, "link": self.link,
            "episode": "" if self.frame is None else str(self.frame.episode),
            "robot": "" if self.robot is None else f"{self.robot[0]}:{self.robot[1]}",
            "since_datagram_s": "" if self.frame_wall is None else f"{now - self.frame_wall:.3f}",
            "watchdog_trips": _counts(self.trips),
            "clamped": str(self.clamped), "rate_limited": str(self.rate_limited),
            "targets_dropped": _counts(self.dropped),
            "datagrams_lost": str(self.sequence.lost), "pushes_forwarded": str(self.pushes_forwarded),
        }

    # ------------------------------------------------------------------ internals
    def _hold(self, reason: str, detail: str) -> None:
        if reason in self.holding:
            return
        self.holding.append(reason)
        self.unanswered = None
        tick, t = (self.frame.tick, self.frame.t) if self.frame else (0, 0.0)
        self._send(Hold(tick=tick, t=t, reason=reason))
        self._safety(reason, detail)

    def _safety(self, kind: str, detail: str) -> None:
        self.trips[kind] += 1
        tick, t, episode = (self.frame.tick, self.frame.t, self.frame.episode) if self.frame else (0, 0.0, 0)
        self.out.to_bus(SafetyEvent(tick=tick, t=t, kind=kind, detail=detail[:500], episode=episode))

    def _send(self, msg: Message) -> None:
        if self.robot is None:
            return
        self._seq_out += 1
        self.out.to_robot(pack(msg, self._seq_out))

    def _problem(self, source: Address, reason: str) -> None:
        known = {s for s, _ in self.problems}
        name = f"{source[0]}:{source[1]}"
        if name not in known and len(known) >= MAX_SOURCES:
            name = "other"
        self.problems[(name, reason)] += 1
