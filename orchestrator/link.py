"""The orchestrator's connection to one robot's stack: commands out, events in.

Commands: WalkCommand, Reset, Push (scheduled at a plant tick, so lockstep
trials stay deterministic). Events (FallEvent, StepEvent, GroundTruth, PushApplied, and a robot
gateway's SafetyEvent) arrive on Zenoh threads and are queued in order for the caller.
"""

from __future__ import annotations

import queue
from typing import Union

import zenoh

from interfaces import (DecodeError, FallEvent, GroundTruth, JointTargets, Push, PushApplied, Reset, SafetyEvent,
                        StepEvent, WalkCommand, decode, encode, keys)
from orchestrator.protocol import RecentPhases

Event = Union[GroundTruth, FallEvent, StepEvent, PushApplied, SafetyEvent]


class RobotLink:
    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.robot = robot
        self.session = session
        self.events: queue.Queue[Event] = queue.Queue()  # not SimpleQueue: its get(timeout) can outlast the timeout
        self.decode_errors = 0
        self._phases = RecentPhases()  # before the subscribers: their callbacks may fire at once
        self._pubs = {name: session.declare_publisher(key(robot)) for name, key in
                      (("command", keys.command), ("reset", keys.reset), ("push", keys.push))}
        self._subs = [self._subscribe(keys.truth(robot), GroundTruth), self._subscribe(keys.fall(robot), FallEvent),
                      self._subscribe(keys.step(robot), StepEvent), self._subscribe(keys.push_applied(robot), PushApplied),
                      self._subscribe(keys.safety(robot), SafetyEvent),
                      session.declare_subscriber(keys.joint_targets(robot), self._on_targets)]

    def _on_targets(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), JointTargets)
        except DecodeError:
            self.decode_errors += 1
            return
        self._phases.add(msg.tick, msg.phase)

    def phase_at(self, tick: int) -> float | None:
        """The CPG's gait phase at a recent tick (rad), if seen."""
        return self._phases.get(tick)

    def drain(self) -> None:
        """Forget queued events and the gait phases seen (after a stack restart: its ticks start again at 0)."""
        while self.next_event(0.0) is not None:
            pass
        self._phases.clear()

    def _subscribe(self, key: str, msg_type: type) -> zenoh.Subscriber:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                self.events.put(decode(sample.payload.to_bytes(), msg_type))
            except DecodeError:
                self.decode_errors += 1

        return self.session.declare_subscriber(key, on_sample)

    def command(self, mode: str, step_size=(0.0, 0.0, 0.0), learning: bool = True, from_episode: int = 0) -> None:
        """WalkCommand; ``from_episode``: learn only from that episode on (the next Reset's, for a trial)."""
        self._pubs["command"].put(encode(WalkCommand(tick=0, t=0.0, mode=mode, step_size=list(step_size),
                                                     learning=learning, from_episode=from_episode)))

    def reset(self, seed: int) -> None:
        self._pubs["reset"].put(encode(Reset(tick=0, t=0.0, seed=seed)))

    def push(self, at_tick: int, impulse: float, direction=(1.0, 0.0), duration: float = 0.1, push_id: int = 0) -> None:
        self._pubs["push"].put(encode(Push(tick=at_tick, t=0.0, push_id=push_id, impulse=impulse,
                                           direction=list(direction), duration=duration)))

    def next_event(self, timeout: float) -> Event | None:
        try:
            return self.events.get(timeout=timeout)
        except queue.Empty:
            return None

    def wait_episode_start(self, min_episode: int, timeout: float = 20.0) -> GroundTruth:
        """Skip events until the first GroundTruth of an episode >= ``min_episode``."""
        while True:
            ev = self.next_event(timeout)
            if ev is None:
                raise TimeoutError(f"robot {self.robot}: no ground truth of episode >= {min_episode} in {timeout} s")
            if isinstance(ev, GroundTruth) and ev.episode >= min_episode:
                return ev

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


class Liveliness:
    """Tracks which services of a robot are alive; remembers those that vanished since ``reset``, in order
    (``vanished``; ``lost`` is the first)."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.alive: set[str] = set()
        self.vanished: list[str] = []
        self._sub = session.liveliness().declare_subscriber(keys.alive_all(robot), self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        name = keys.service_of_alive_key(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(name)
        else:
            self.alive.discard(name)
            self.vanished.append(name)

    @property
    def lost(self) -> str | None:
        """The first service that vanished since ``reset``, or None."""
        return self.vanished[0] if self.vanished else None

    def reset(self) -> None:
        """Forget the vanished services (after a stack restart)."""
        self.vanished = []

    def close(self) -> None:
        self._sub.undeclare()
