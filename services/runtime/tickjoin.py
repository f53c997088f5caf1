"""The lockstep/realtime tick join of the service runtime, as a pure state machine (no I/O).

A handler with several inputs declares them by name, one of them the *trigger*.

lockstep
    Messages are buffered per tick. Tick k becomes ready once every *required*
    input of tick k is in; ready ticks are released in order. Older ticks still
    incomplete at that point can never complete and are dropped (``dropped``).
    A trigger for the tick just handled is a *replay* (the plant re-sent a tick
    nobody answered); the service then re-publishes its outputs of that tick.
    A trigger behind the last handled tick means the tick clock restarted (a new
    plant; the trigger has one publisher, whose messages arrive in order): the join
    starts over.
realtime
    The handler runs on every trigger with the latest message of each other
    input; an input whose latest tick is older than the trigger's is *late*
    (``late``, the deadline misses), an input never received is missing and the
    tick is skipped (``dropped``).

Ticks from the future: ``accepts`` refuses a tick more than ``max_ahead`` ticks past the
last handled one (lockstep: the plant waits for every tick, so its clock cannot jump; in
realtime the allowance grows by twice the real-time rate with the wall time since the last
handled tick). A refused message never enters the join, so one message with a forged tick
cannot make the join wait for a tick that never comes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Literal

from interfaces.robot import CONTROL_DT

MAX_AHEAD = 10  # ticks a message may be ahead of the last handled tick (plus, in realtime, the time since)


@dataclass
class Ready:
    """A tick to handle: ``inputs`` maps input name -> message (latest, in realtime)."""

    tick: int
    inputs: dict[str, Any]
    replay: bool = False


@dataclass
class TickJoin:
    inputs: tuple[str, ...]
    trigger: str
    timing: Literal["lockstep", "realtime"] = "lockstep"
    max_pending: int = 64
    required: frozenset[str] = frozenset()
    last_tick: int = -1
    max_ahead: int = MAX_AHEAD
    late: int = 0
    dropped: int = 0
    last_wall: float = 0.0  # wall time (s, the caller's clock) of the last handled tick
    _pending: dict[int, dict[str, Any]] = field(default_factory=dict)
    _latest: dict[str, tuple[int, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.trigger not in self.inputs:
            raise ValueError(f"trigger {self.trigger!r} is not one of the inputs {self.inputs}")
        self.set_required(self.required or self.inputs)

    def set_required(self, names: Iterable[str]) -> None:
        """Inputs a tick waits for (the trigger always); the others are passed along when present."""
        names = frozenset(names) | {self.trigger}
        unknown = names - set(self.inputs)
        if unknown:
            raise ValueError(f"unknown inputs {sorted(unknown)}")
        self.required = names

    def accepts(self, tick: int, now: float) -> bool:
        """Whether a message of ``tick`` arriving at wall time ``now`` (s) is within the window (module docstring)."""
        if self.last_tick < 0:
            return True
        allowance = self.max_ahead
        if self.timing == "realtime":
            allowance += int(2.0 * max(0.0, now - self.last_wall) / CONTROL_DT)
        return tick <= self.last_tick + allowance

    def offer(self, name: str, tick: int, msg: Any, now: float = 0.0) -> list[Ready]:
        """Add one message (received at wall time ``now``, s); return the ticks that became ready, oldest first."""
        if name not in self.inputs:
            raise ValueError(f"unknown input {name!r}")
        if name == self.trigger and tick < self.last_tick:
            self._restart()
        self._latest[name] = (tick, msg)
        if self.timing == "realtime":
            return self._offer_realtime(name, tick, now)
        if tick <= self.last_tick:
            if name == self.trigger and tick == self.last_tick:
                return [Ready(tick, {}, replay=True)]
            return []
        slot = self._pending.setdefault(tick, {})
        slot[name] = msg
        if not self.required <= slot.keys():
            if len(self._pending) > self.max_pending:
                del self._pending[min(self._pending)]
                self.dropped += 1
            return []
        for old in [k for k in self._pending if k < tick]:
            del self._pending[old]
            self.dropped += 1
        del self._pending[tick]
        self.last_tick, self.last_wall = tick, now
        return [Ready(tick, slot)]

    def _offer_realtime(self, name: str, tick: int, now: float) -> list[Ready]:
        if name != self.trigger:
            return []
        inputs: dict[str, Any] = {}
        for other in self.inputs:
            if other not in self._latest:
                if other in self.required:
                    self.dropped += 1
                    return []
                continue
            other_tick, other_msg = self._latest[other]
            if other in self.required and other_tick < tick:
                self.late += 1
            inputs[other] = other_msg
        self.last_tick, self.last_wall = tick, now
        return [Ready(tick, inputs)]

    def _restart(self) -> None:
        self._pending.clear()
        self._latest.clear()
        self.last_tick = -1
