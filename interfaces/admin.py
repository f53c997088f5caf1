"""Administration: the health report every service answers on its queryable."""

from __future__ import annotations

import msgspec

from interfaces.base import Message, bounded


class ServiceHealth(Message, kw_only=True):
    """Service -> anyone asking ``biped/<robot>/<service>/health``.

    tick, t           last tick handled and its plant time (0 before the first)
    service, robot    who answers
    pid               process id
    uptime            wall time since start, s
    mode              'lockstep' | 'realtime'
    msgs_in           messages received per key expression
    msgs_out          messages published per key expression
    decode_errors     malformed messages dropped (bytes that are no message of the key's type), per key
    rejected          messages that decoded but made no sense, dropped: key -> reason -> count
                      (reasons: 'range:<field>' out of physical range or not finite, 'tick_ahead' a
                      tick far ahead of the service's clock, and the consumer's own, e.g. 'push_limit')
    rejected_out      outputs the service did not publish because they broke the same rules, per key
    since_last_tick_s wall time since the service last handled a tick (joined inputs), s; 0 before
                      the first; a running stack whose services show this growing is stalled
    tick_rate         ticks handled per wall second over the last 2 s (100 = real time)
    info              what the service says of itself, e.g. the plant: plant (sim | gateway),
                      state (upright | fallen), episode
    handler_p50_ms, handler_p99_ms, handler_max_ms
                      handler latency over the recent window (last 4096 calls), ms
    handler_calls     handler invocations since start
    deadline_misses   realtime: ticks handled with a late input; lockstep: ticks dropped
                      from the join buffer unjoined
    handler_errors    handler calls that raised (logged, the service keeps running)
    """

    service: str
    robot: str
    pid: int
    uptime: bounded(0.0, 1e10, "s")
    mode: str
    msgs_in: dict[str, int] = msgspec.field(default_factory=dict)
    msgs_out: dict[str, int] = msgspec.field(default_factory=dict)
    decode_errors: dict[str, int] = msgspec.field(default_factory=dict)
    rejected: dict[str, dict[str, int]] = msgspec.field(default_factory=dict)
    rejected_out: dict[str, int] = msgspec.field(default_factory=dict)
    since_last_tick_s: bounded(0.0, 1e10, "s") = 0.0
    tick_rate: bounded(0.0, 1e7, "ticks/s") = 0.0
    info: dict[str, str] = msgspec.field(default_factory=dict)
    handler_p50_ms: bounded(0.0, 1e10, "ms") = 0.0
    handler_p99_ms: bounded(0.0, 1e10, "ms") = 0.0
    handler_max_ms: bounded(0.0, 1e10, "ms") = 0.0
    handler_calls: int = 0
    deadline_misses: int = 0
    handler_errors: int = 0

    @property
    def total_decode_errors(self) -> int:
        return sum(self.decode_errors.values())

    @property
    def total_rejected(self) -> int:
        return sum(sum(reasons.values()) for reasons in self.rejected.values())
