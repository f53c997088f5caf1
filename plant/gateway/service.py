"""The `plant` service for a real robot: the UDP <-> Zenoh gateway (``BIPED_PLANT=gateway``).

The robot speaks the protocol of docs/robot-protocol.md (plant/gateway/protocol.py): its SensorFrames
are published on ``biped/<robot>/plant/sensors``, the controllers' JointTargets, the Resets and the
Pushes go to the robot; plant/gateway/core.py guards the link (watchdogs, Hold, clamping, the pinned
address) and publishes a SafetyEvent on ``biped/<robot>/plant/safety`` whenever it holds the robot,
a FallEvent on an IMU tilt past 45 degrees. The robot's clock drives the ticks: the gateway is a
realtime plant and nothing waits.

Health (``biped status``): info holds the link's state (``GatewayCore.describe``: robot address,
link, time since the last datagram, watchdog trips, clamps, JointTargets not sent by reason: no_link,
holding, stale); malformed datagrams are decode errors
and foreign, out-of-order or misdirected ones rejections, both per source (``udp <host:port>``).

Parameters (environment): BIPED_GATEWAY_LISTEN (host:port to bind, default 127.0.0.1:7600; a robot on
another machine needs e.g. 0.0.0.0:7600), BIPED_GATEWAY_ROBOT (host:port of the robot; default: the
first valid sender, pinned), BIPED_GATEWAY_COMMAND_TIMEOUT_TICKS (3), BIPED_GATEWAY_LINK_TIMEOUT_S
(0.05), BIPED_GATEWAY_MAX_JOINT_STEP (0.3 rad per tick).
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import socket
import threading
import time

from interfaces import (FallEvent, GroundTruth, JointTargets, Message, Push, PushApplied, Reset, SafetyEvent,
                        SensorFrame, keys)
from plant.gateway.core import GatewayConfig, GatewayCore, GatewaySettingsError
from plant.gateway.protocol import MAX_DATAGRAM
from services.runtime import RuntimeConfig, Service

log = logging.getLogger("biped.gateway")
POLL_S = 0.002  # s between watchdog checks
DECODE_REASONS = frozenset({"no_header", "version", "type", "body", "too_long"})  # bytes that are no datagram


class _BusAndSocket:
    """The gateway core's Outbox: the robot's socket and the robot's plant keys."""

    def __init__(self, svc: Service, sock: socket.socket, core: GatewayCore | None = None) -> None:
        robot = svc.robot
        self.svc, self.sock, self.core = svc, sock, core
        self.publishers = {SensorFrame: svc.publisher(keys.sensors(robot)), FallEvent: svc.publisher(keys.fall(robot)),
                           SafetyEvent: svc.publisher(keys.safety(robot)),
                           PushApplied: svc.publisher(keys.push_applied(robot)),
                           GroundTruth: svc.publisher(keys.truth(robot))}

    def to_robot(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.core.robot)
        except OSError as exc:  # e.g. the robot's host unreachable: the watchdogs see the silence
            self.svc.rejected_out["udp"] += 1
            log.debug("send to %s failed: %s", self.core.robot, exc)
            return
        self.svc.count_out("udp")

    def to_bus(self, msg: Message) -> None:
        if isinstance(msg, SafetyEvent):
            log.warning("safety: %s (%s), the robot holds until a Reset", msg.kind, msg.detail)
        elif isinstance(msg, FallEvent):
            log.info("fall: %s", msg.detail)
        self.publishers[type(msg)].put(msg)


def serve(config: RuntimeConfig) -> None:
    settings = GatewayConfig.from_env()
    svc = Service("plant", config=dataclasses.replace(config, timing="realtime"))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(settings.listen)
    except OSError as exc:
        sock.close()
        svc.close()
        raise GatewaySettingsError(f"cannot listen on udp {settings.listen[0]}:{settings.listen[1]} "
                                   f"(BIPED_GATEWAY_LISTEN): {exc.strerror}") from None
    sock.settimeout(0.2)
    outbox = _BusAndSocket(svc, sock)
    core = outbox.core = GatewayCore(settings, outbox)
    log.info("gateway on udp %s:%d, robot %s", *settings.listen,
             "%s:%d" % settings.robot if settings.robot else "pinned at its first valid datagram")

    def from_robot(data: bytes, source: tuple[str, int], arrived: float) -> None:
        svc.msgs_in["udp"] += 1
        tick = core.frame.tick if core.frame else None
        core.datagram(data, source, arrived)
        if core.frame is not None and core.frame.tick != tick:
            svc.mark_tick(core.frame.tick, core.frame.t)

    def refresh() -> None:
        core.poll(time.monotonic(), heard["robot"])
        svc.info.update(core.describe(time.monotonic()))
        malformed: collections.Counter[str] = collections.Counter()
        for (source, reason), n in core.problems.items():
            if reason in DECODE_REASONS:
                malformed[f"udp {source}"] += n
            else:
                svc.rejected[f"udp {source}"][reason] = n
        for key, n in malformed.items():  # set, not added: the core's counters are totals
            svc.decode_errors[key] = n

    def tick_ahead(msg: JointTargets) -> str | None:
        return "tick_ahead" if core.frame is None or msg.tick > core.frame.tick else None

    def receive() -> None:
        while not stopped.is_set():
            try:
                data, source = sock.recvfrom(MAX_DATAGRAM + 1)
            except socket.timeout:
                continue
            except OSError:
                return
            arrived = time.monotonic()
            if source == core.robot:
                heard["robot"] = arrived
            svc.post(lambda data=data, source=source, arrived=arrived: from_robot(data, source, arrived))

    stopped = threading.Event()
    heard = {"robot": 0.0}  # when the robot's latest datagram reached the socket (the receiving thread's clock)
    svc.on(keys.joint_targets(svc.robot), JointTargets, core.targets, check=tick_ahead)
    svc.on(keys.reset(svc.robot), Reset, lambda m: core.reset(m, time.monotonic()))
    svc.on(keys.push(svc.robot), Push, core.push)
    svc.every(POLL_S, refresh)
    svc.info.update(core.describe(time.monotonic()))
    receiver = threading.Thread(target=receive, daemon=True)
    receiver.start()
    try:
        svc.run()
    finally:
        stopped.set()
        receiver.join(timeout=1)
        sock.close()
