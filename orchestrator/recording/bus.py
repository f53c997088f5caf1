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

DRAIN_S = 10.0  # s a recorder may trail the caller's subscriptions before it is closed incomplete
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
        self.last_tick: int | None = None  # the last GroundTruth tick logged
        self._through = {SensorFrame: -1, GroundTruth: -1}  # the last tick handled (logged or left out) of each
        self._logged = threading.Condition()  # notified when one of them moves
        self._closed = False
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
            with self._logged:
                if self._closed:  # a callback still under way when the subscriptions went
                    return
                if self._wanted(msg):
                    self.recorder.add(msg)
                    if msg_type is GroundTruth:
                        self.last_tick = msg.tick
                    self.seen.set()
                if msg_type in self._through:
                    self._through[msg_type] = max(self._through[msg_type], msg.tick)
                    self._logged.notify_all()

        return on_sample

    def _wanted(self, msg) -> bool:
        """Whether ``msg`` lies within the tick and episode limits."""
        if self.ticks is not None and not self.ticks[0] <= msg.tick <= self.ticks[1]:
            return False
        return self.episode is None or getattr(msg, "episode", self.episode) == self.episode

    def wait_heard(self, types: tuple[type, ...], timeout: float) -> bool:
        """Wait until samples of all ``types`` arrived (the subscriptions reached their publishers); True if so."""
        with self._heard_changed:
            return self._heard_changed.wait_for(lambda: set(types) <= self.heard, timeout)

    def wait_logged(self, tick: int, timeout: float) -> bool:
        """Wait until the SensorFrames and GroundTruths up to ``tick`` are through (logged, or outside the limits):
        the recorder's callbacks can trail the caller's own subscriptions on a loaded machine. True if they are."""
        with self._logged:
            return self._logged.wait_for(lambda: min(self._through.values()) >= tick, timeout)

    def close(self) -> None:
        """Stop listening; a message whose callback is still running is not logged after this returns."""
        for sub in self._subs:
            sub.undeclare()
        self._subs = []
        with self._logged:
            self._closed = True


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
