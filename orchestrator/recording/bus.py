"""``BusRecorder``: a Recorder fed by one robot's keys on the bus (a trial, a campaign's push or a live view).

It only subscribes, so a lockstep stack runs exactly as without it. Undecodable samples are counted
(``decode_errors``) and dropped. ``ticks`` (optional (first, last) plant ticks, inclusive) and ``episode``
limit what is logged.
"""

from __future__ import annotations

import threading

import zenoh

from interfaces import (DecodeError, FallEvent, FootstepPlan, GroundTruth, LearnedOffsets, PushApplied, SafetyEvent,
                        SensorFrame, StepEvent, decode, keys)
from orchestrator.recording.writer import Recorder

#: what a recording listens to: key of the robot -> message type
SOURCES = ((keys.sensors, SensorFrame), (keys.truth, GroundTruth), (keys.footstep, FootstepPlan),
           (keys.step, StepEvent), (keys.offsets, LearnedOffsets), (keys.push_applied, PushApplied),
           (keys.fall, FallEvent), (keys.safety, SafetyEvent))


class BusRecorder:
    def __init__(self, session: zenoh.Session, robot: str, recorder: Recorder,
                 ticks: tuple[int, int] | None = None, episode: int | None = None) -> None:
        self.recorder = recorder
        self.ticks = ticks
        self.episode = episode
        self.decode_errors = 0
        self.last_tick: int | None = None
        self.seen = threading.Event()  # set at the first message logged
        self.heard: set[type] = set()  # the types received at all (before the tick and episode limits)
        self._heard_changed = threading.Condition()
        self._subs = [session.declare_subscriber(key(robot), self._on(msg_type)) for key, msg_type in SOURCES]

    def _on(self, msg_type: type):
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = decode(sample.payload.to_bytes(), msg_type)
            except DecodeError:
                self.decode_errors += 1
                return
            if msg_type not in self.heard:
                with self._heard_changed:
                    self.heard.add(msg_type)
                    self._heard_changed.notify_all()
            if self.ticks is not None and not self.ticks[0] <= msg.tick <= self.ticks[1]:
                return
            if self.episode is not None and getattr(msg, "episode", self.episode) != self.episode:
                return
            self.recorder.add(msg)
            if msg_type is GroundTruth:
                self.last_tick = msg.tick
            self.seen.set()

        return on_sample

    def wait_heard(self, types: tuple[type, ...], timeout: float) -> bool:
        """Wait until samples of all ``types`` arrived (the subscriptions reached their publishers); True if so."""
        with self._heard_changed:
            return self._heard_changed.wait_for(lambda: set(types) <= self.heard, timeout)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs = []


class FileRecording:
    """A BusRecorder writing the .rrd at ``path`` until ``close``; ``info`` (how it was made: command, code
    version, parameters) goes into the recording as its static ``info`` document."""

    def __init__(self, session: zenoh.Session, robot: str, path, info: dict, **limits) -> None:
        from orchestrator.recording import file_stream

        self.path = path
        self.stream = file_stream(path, recording_id=f"{robot}-{path.stem}")
        self.bus = BusRecorder(session, robot, Recorder(self.stream, info), **limits)

    def close(self) -> None:
        from orchestrator.recording import close_stream

        self.bus.close()
        close_stream(self.stream)
