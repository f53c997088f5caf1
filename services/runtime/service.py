"""The one shell every service runs in: a Zenoh session, typed I/O, health, tick joins.

A service is a pure core plus a few lines that wire it to the bus::

    svc = Service("estimation", robot="r0")
    out = svc.publisher(keys.state(svc.robot))
    svc.on_tick({"sensors": (keys.sensors(svc.robot), SensorFrame)}, handle, trigger="sensors")
    svc.run()   # until SIGINT / SIGTERM

Threading: Zenoh delivers samples on its own threads; they only enqueue the
raw bytes. One dispatcher thread (the one calling ``run``) decodes, joins and
calls the handlers, so service code is single-threaded and needs no locks.

Nothing that makes no sense reaches a handler: a malformed message (``decode_errors``)
and one that decodes but breaks its physical bounds (``rejected``, reason ``range:<field>``),
a joined input whose tick is far ahead of the service's clock (``tick_ahead``,
tickjoin.TickJoin.accepts) or one its consumer's ``check`` refuses (the check's reason)
are counted per key and reason, logged at most once per 5 s per key, and dropped. An
output that breaks the same rules is not published (``rejected_out``). The liveliness token ``biped/<robot>/alive/<service>`` exists
while the service runs; ``biped/<robot>/<service>/health`` answers ServiceHealth.
"""

from __future__ import annotations

import collections
import logging
import os
import queue
import signal
import sys
import threading
import time
import traceback
from typing import Any, Callable

import zenoh

from interfaces import DecodeError, InvalidMessage, Message, ServiceHealth, decode, encode, keys
from services.runtime.config import RuntimeConfig
from services.runtime.stats import LatencyWindow
from services.runtime.tickjoin import Ready, TickJoin

log = logging.getLogger("biped.runtime")

Handler = Callable[[Any], None]
TickHandler = Callable[[int, dict[str, Any]], None]
#: a consumer's check of a decoded message: the reason to reject it, or None to accept
Check = Callable[[Any], "str | None"]
LOG_EVERY_S = 5.0
RATE_WINDOW_S = 2.0  # wall s over which health's tick_rate counts handled ticks
STUCK_AFTER_S = 5.0  # wall s one pass of the dispatcher (a wait of at most 0.2 s, a handler, a timer) may take


class Publisher:
    """Typed publisher on one key; counts what it sends and remembers it for replays."""

    def __init__(self, service: "Service", key: str) -> None:
        self.key = key
        self._service = service
        self._zpub = service.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)

    def put(self, msg: Message) -> bool:
        """Publish ``msg`` unless it breaks its message's rules (then count it and return False)."""
        payload = encode(msg)
        try:
            decode(payload, type(msg))
        except DecodeError as exc:
            self._service.reject_output(self.key, exc)
            return False
        self._zpub.put(payload)
        self._service.count_out(self.key)
        self._service.record_output(self, msg)
        return True


class _Join:
    def __init__(self, join: TickJoin, handler: TickHandler) -> None:
        self.join = join
        self.handler = handler
        self.last_outputs: list[tuple[Publisher, Message]] = []


class Service:
    """A named service of one robot on the Zenoh bus."""

    def __init__(self, name: str, robot: str | None = None, config: RuntimeConfig | None = None) -> None:
        self.config = config or RuntimeConfig.from_env(robot=robot)
        self.name = name
        self.robot = self.config.robot
        self.timing = self.config.timing
        self.session = zenoh.open(self.config.zenoh_config("client", role=name))
        # queue.Queue, not SimpleQueue: CPython's SimpleQueue.get(timeout) can block past its timeout until the
        # next put (having taken its free lock it recomputes the time left, and a negative one waits forever),
        # and a realtime plant waiting for its own timer gets no next put (tests/test_runtime_integration.py)
        self._queue: queue.Queue[tuple[Callable[[bytes], None], bytes] | None] = queue.Queue()
        self._stop = threading.Event()
        self._started = time.monotonic()
        self._subscribers: list[zenoh.Subscriber] = []
        self._joins: list[_Join] = []
        self._recording: list[tuple[Publisher, Message]] | None = None
        self._timers: list[list[Any]] = []  # [next_due, period, callback]
        self.msgs_in: collections.Counter[str] = collections.Counter()
        self.msgs_out: collections.Counter[str] = collections.Counter()
        self.decode_errors: collections.Counter[str] = collections.Counter()
        self.rejected: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
        self.rejected_out: collections.Counter[str] = collections.Counter()
        self._last_error_log: dict[str, float] = {}
        self.latency = LatencyWindow()
        self.handler_errors = 0
        self.deadline_misses = 0  # a shell's own misses (e.g. a realtime plant without fresh targets)
        self.last_tick = 0
        self.last_t = 0.0
        self._last_tick_wall: float | None = None  # monotonic time of the last handled tick
        self._tick_walls: collections.deque[float] = collections.deque(maxlen=20_000)  # for tick_rate
        self.info: dict[str, str] = {}  # what the shell says of itself in health (e.g. the plant's kind)
        self._pass_began: float | None = None  # monotonic time the dispatcher's current pass began
        self._token: zenoh.LivelinessToken | None = None  # declared by run(): alive = subscribed and dispatching
        self._health = self.session.declare_queryable(keys.health(self.robot, name), self._answer_health)

    # --- wiring -----------------------------------------------------------------
    def publisher(self, key: str) -> Publisher:
        return Publisher(self, key)

    def on(self, key: str, msg_type: type[Message], handler: Handler, check: Check | None = None) -> None:
        """Call ``handler(msg)`` for every valid message on ``key`` that ``check`` (if given) accepts."""

        def deliver(payload: bytes) -> None:
            msg = self._decode(key, payload, msg_type, check)
            if msg is not None:
                self._timed(handler, msg)

        self._subscribe(key, deliver)

    def on_command(self, handler: Handler) -> None:
        """``on`` for the robot's WalkCommand, logging each change of mode, step size or learning switch (and
        the episode learning starts from); health ``info["command"]`` says which one the service holds."""
        from interfaces import WalkCommand
        from services.runtime.command import describe, startup_command

        self.info["command"] = describe(startup_command())  # what every controller holds until the first one

        def latch(cmd: WalkCommand) -> None:
            now = describe(cmd)
            if now != self.info["command"]:
                log.info("%s: command %s", self.name, now)
                self.info["command"] = now
            handler(cmd)

        self.on(keys.command(self.robot), WalkCommand, latch)

    def on_tick(
        self,
        inputs: dict[str, tuple[str, type[Message]]],
        handler: TickHandler,
        *,
        trigger: str,
        required: list[str] | None = None,
        checks: dict[str, Check] | None = None,
    ) -> TickJoin:
        """Call ``handler(tick, {name: msg})`` once per tick, joined as in tickjoin.TickJoin; ``checks`` maps
        an input name to its consumer's check."""
        join = _Join(TickJoin(tuple(inputs), trigger, self.timing, required=frozenset(required or inputs)), handler)
        self._joins.append(join)
        for name, (key, msg_type) in inputs.items():
            self._subscribe(key, self._join_deliverer(join, name, key, msg_type, (checks or {}).get(name)))
        return join.join

    def post(self, callback: Callable[[], None]) -> None:
        """Run ``callback()`` on the dispatcher thread (thread-safe; for inputs that are not Zenoh samples)."""
        self._queue.put((lambda _payload: self._timed(callback), b""))

    def every(self, period: float, callback: Callable[[], None]) -> None:
        """Call ``callback()`` on the dispatcher thread every ``period`` s of wall time."""
        self._timers.append([time.monotonic() + period, period, callback])

    def _join_deliverer(self, join: _Join, name: str, key: str, msg_type: type[Message],
                        check: Check | None) -> Callable[[bytes], None]:
        def deliver(payload: bytes) -> None:
            msg = self._decode(key, payload, msg_type, check)
            if msg is None:
                return
            now = time.monotonic()
            if not join.join.accepts(msg.tick, now):
                self.reject(key, "tick_ahead", f"tick {msg.tick}, {join.join.last_tick} handled last")
                return
            for ready in join.join.offer(name, msg.tick, msg, now):
                self._run_ready(join, ready)

        return deliver

    def _run_ready(self, join: _Join, ready: Ready) -> None:
        if ready.replay:
            for pub, msg in join.last_outputs:
                pub.put(msg)
            return
        self._recording = []
        self.mark_tick(ready.tick, ready.inputs[join.join.trigger].t)
        try:
            self._timed(join.handler, ready.tick, ready.inputs)
        finally:
            join.last_outputs, self._recording = self._recording, None

    def mark_tick(self, tick: int, t: float) -> None:
        """The service handled ``tick`` (plant time ``t``, s): its clock for health and stall detection."""
        self.last_tick, self.last_t = tick, t
        self._last_tick_wall = time.monotonic()
        self._tick_walls.append(self._last_tick_wall)

    def tick_rate(self, window_s: float = RATE_WINDOW_S) -> float:
        """Ticks handled per wall second over the last ``window_s`` s."""
        now, walls = time.monotonic(), self._tick_walls
        while walls and walls[0] < now - window_s:
            walls.popleft()
        return len(walls) / window_s

    def _subscribe(self, key: str, deliver: Callable[[bytes], None]) -> None:
        q = self._queue

        def on_sample(sample: zenoh.Sample) -> None:
            q.put((deliver, sample.payload.to_bytes()))

        self._subscribers.append(self.session.declare_subscriber(key, on_sample))

    def _decode(self, key: str, payload: bytes, msg_type: type[Message], check: Check | None = None) -> Message | None:
        self.msgs_in[key] += 1
        try:
            msg = decode(payload, msg_type)
        except InvalidMessage as exc:
            self.reject(key, exc.reason, str(exc))
            return None
        except DecodeError as exc:
            self.decode_errors[key] += 1
            self._log_rate_limited(key, "dropped malformed message on %s (%d so far): %s", key,
                                   self.decode_errors[key], exc)
            return None
        reason = check(msg) if check is not None else None
        if reason is not None:
            self.reject(key, reason, "")
            return None
        return msg

    def reject(self, key: str, reason: str, detail: str) -> None:
        """Count and drop a message on ``key`` that decoded but makes no sense."""
        self.rejected[key][reason] += 1
        self._log_rate_limited(key, "rejected a message on %s (%s; %d so far): %s", key, reason,
                               sum(self.rejected[key].values()), detail)

    def reject_output(self, key: str, exc: DecodeError) -> None:
        self.rejected_out[key] += 1
        self._log_rate_limited("out:" + key, "did not publish an invalid output on %s (%d so far): %s", key,
                               self.rejected_out[key], exc)

    def _log_rate_limited(self, what: str, fmt: str, *args: Any) -> None:
        now = time.monotonic()
        if now - self._last_error_log.get(what, -LOG_EVERY_S) >= LOG_EVERY_S:
            self._last_error_log[what] = now
            log.warning("%s: " + fmt, self.name, *args)

    def _timed(self, fn: Callable[..., None], *args: Any) -> None:
        start = time.perf_counter()
        try:
            fn(*args)
        except Exception:
            self.handler_errors += 1
            now = time.monotonic()
            if now - self._last_error_log.get("handler", -LOG_EVERY_S) >= LOG_EVERY_S:
                self._last_error_log["handler"] = now
                log.exception("%s: handler failed (%d so far)", self.name, self.handler_errors)
        finally:
            self.latency.add(time.perf_counter() - start)

    # --- bookkeeping used by Publisher -------------------------------------------
    def count_out(self, key: str) -> None:
        self.msgs_out[key] += 1

    def record_output(self, pub: Publisher, msg: Message) -> None:
        if self._recording is not None:
            self._recording.append((pub, msg))

    # --- health -----------------------------------------------------------------
    def health(self) -> ServiceHealth:
        p50, p99, pmax = self.latency.percentiles_ms()
        joins = [j.join for j in self._joins]
        misses = self.deadline_misses + sum(j.late + j.dropped for j in joins)
        return ServiceHealth(
            tick=self.last_tick, t=self.last_t, service=self.name, robot=self.robot, pid=os.getpid(),
            uptime=time.monotonic() - self._started, mode=self.timing,
            msgs_in=dict(self.msgs_in), msgs_out=dict(self.msgs_out), decode_errors=dict(self.decode_errors),
            rejected={key: dict(reasons) for key, reasons in self.rejected.items()},
            rejected_out=dict(self.rejected_out),
            since_last_tick_s=0.0 if self._last_tick_wall is None else time.monotonic() - self._last_tick_wall,
            tick_rate=self.tick_rate(), info=dict(self.info),
            handler_p50_ms=p50, handler_p99_ms=p99, handler_max_ms=pmax, handler_calls=self.latency.calls,
            deadline_misses=misses, handler_errors=self.handler_errors,
        )

    def _answer_health(self, query: zenoh.Query) -> None:
        query.reply(keys.health(self.robot, self.name), encode(self.health()))

    # --- running ----------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()
        self._queue.put(None)

    def run(self, install_signals: bool = True) -> None:
        """Dispatch until stop() or SIGINT/SIGTERM, then close the session.

        The liveliness token is declared here, after every subscription: a service
        reported alive receives everything sent to it from then on."""
        if install_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self.stop())
        self._token = self.session.liveliness().declare_token(keys.alive(self.robot, self.name))
        log.info("%s: serving robot %s via %s, %s timing%s", self.name, self.robot, ", ".join(self.config.endpoints),
                 self.timing, "".join(f", {k} {self.info[k]}" for k in ("plant", "params") if k in self.info))
        watchdog = threading.Thread(target=self._watch_dispatcher, args=(threading.get_ident(),),
                                    name=f"{self.name}-watchdog", daemon=True)
        watchdog.start()
        try:
            while not self._stop.is_set():
                self._pass_began = time.monotonic()
                try:
                    item = self._queue.get(timeout=self._next_timeout())
                except queue.Empty:
                    item = None
                self._fire_timers()
                if item is not None:
                    deliver, payload = item
                    deliver(payload)
        finally:
            log.info("%s: stopping at tick %d; %d handler errors, %d decode errors, %d rejected", self.name,
                     self.last_tick, self.handler_errors, sum(self.decode_errors.values()),
                     sum(sum(c.values()) for c in self.rejected.values()))
            self.close()

    def _watch_dispatcher(self, dispatcher: int) -> None:
        """Report a dispatcher pass that takes longer than STUCK_AFTER_S: log its Python stack once and
        name where it is in health ``info["stuck_in"]`` until it moves on. (A native call that holds the GIL
        stops this thread too; then the health queryable does not answer either.)"""
        reported: float | None = None
        while not self._stop.wait(1.0):
            began = self._pass_began
            stuck_for = 0.0 if began is None else time.monotonic() - began
            if stuck_for < STUCK_AFTER_S:
                if reported is not None:
                    log.warning("%s: dispatcher moved on", self.name)
                    self.info.pop("stuck_in", None)
                    reported = None
                continue
            if reported == began:
                continue
            frame = sys._current_frames().get(dispatcher)
            stack = traceback.extract_stack(frame) if frame is not None else []
            self.info["stuck_in"] = (f"{stack[-1].filename}:{stack[-1].lineno} {stack[-1].name}" if stack
                                     else "unknown")
            log.error("%s: dispatcher stuck for %.0f s at tick %d in\n%s", self.name, stuck_for, self.last_tick,
                      "".join(traceback.format_list(stack)).rstrip())
            reported = began

    def _next_timeout(self) -> float:
        if not self._timers:
            return 0.2
        return max(0.0, min(0.2, min(t[0] for t in self._timers) - time.monotonic()))

    def _fire_timers(self) -> None:
        now = time.monotonic()
        for timer in self._timers:
            if now >= timer[0]:
                timer[0] = max(timer[0] + timer[1], now)  # keep the period; never a burst to catch up
                self._timed(timer[2])

    def close(self) -> None:
        """Withdraw the liveliness token and close the session."""
        if self.session.is_closed():
            return
        for sub in self._subscribers:
            sub.undeclare()
        self._health.undeclare()
        if self._token is not None:
            self._token.undeclare()
        self.session.close()
