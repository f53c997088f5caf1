"""The `plant` service for a real robot: a UDP <-> Zenoh gateway.

The robot's firmware speaks MessagePack over UDP with the same message maps as
the bus (interfaces/: a C MessagePack library writes them):

=================  ==============  =================================================
direction          message         notes
=================  ==============  =================================================
robot -> gateway   SensorFrame     one datagram per control tick; republished on
                                   biped/<robot>/plant/sensors
gateway -> robot   JointTargets    every valid JointTargets from the bus (none out of range,
                                   NaN or past a URDF limit), to the address the last
                                   valid SensorFrame came from (or BIPED_GATEWAY_ROBOT)
gateway -> robot   Reset           forwarded: the firmware goes to its standing pose
=================  ==============  =================================================

The gateway is a realtime plant: the robot's clock drives the ticks, nothing
waits. It also publishes FallEvent (reason "tilt") once per episode when the
IMU tilt exceeds 45 degrees. A Push cannot be applied by software on a real
robot: it is counted and ignored. Malformed datagrams are counted per source as
decode errors in ``health`` (key ``udp``) and dropped.

Parameters (environment): BIPED_GATEWAY_LISTEN (host:port to bind, default
0.0.0.0:7600), BIPED_GATEWAY_ROBOT (host:port of the robot; default: learnt from
the datagrams it sends).
"""

from __future__ import annotations

import logging
import math
import os
import socket
import threading

from interfaces import DecodeError, FallEvent, JointTargets, Push, Reset, SensorFrame, decode, encode, keys
from plant.shell import targets_problem
from services.runtime import RuntimeConfig, Service

log = logging.getLogger("biped.gateway")
FALL_TILT = math.radians(45.0)
UDP_KEY = "udp"


def tilt_of(quat: list[float]) -> float:
    """Angle between the trunk's z axis and the vertical, rad, from a (w, x, y, z) quaternion."""
    w, x, y, z = quat
    zz = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2] of a unit quaternion
    return math.acos(max(-1.0, min(1.0, zz / max(w * w + x * x + y * y + z * z, 1e-12))))


def _address(text: str) -> tuple[str, int]:
    host, port = text.rsplit(":", 1)
    return host, int(port)


def serve(config: RuntimeConfig) -> None:
    svc = Service("plant", config=RuntimeConfig(config.endpoints, config.robot, "realtime", config.lease_ms))
    robot = svc.robot
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(_address(os.environ.get("BIPED_GATEWAY_LISTEN", "0.0.0.0:7600")))
    sock.settimeout(0.2)
    fixed = os.environ.get("BIPED_GATEWAY_ROBOT", "").strip() or None
    peer = {"addr": _address(fixed) if fixed else None, "fallen_episode": -1, "pushes_ignored": 0}
    pub_sensors, pub_fall = svc.publisher(keys.sensors(robot)), svc.publisher(keys.fall(robot))
    svc.info.update(plant="gateway", state="no robot yet", episode="", timing="realtime")

    def from_robot(data: bytes, addr: tuple[str, int]) -> None:
        svc.msgs_in[UDP_KEY] += 1
        try:
            frame = decode(data, SensorFrame)
        except DecodeError as exc:
            svc.decode_errors[UDP_KEY] += 1
            log.debug("dropped datagram from %s: %s", addr, exc)
            return
        if not fixed:
            peer["addr"] = addr
        svc.mark_tick(frame.tick, frame.t)
        if svc.info["episode"] != str(frame.episode):
            svc.info.update(state="upright", episode=str(frame.episode))
        pub_sensors.put(frame)
        tilt = tilt_of(frame.imu_quat)
        if tilt > FALL_TILT and peer["fallen_episode"] != frame.episode:
            peer["fallen_episode"] = frame.episode
            svc.info["state"] = "fallen"
            pub_fall.put(FallEvent(tick=frame.tick, t=frame.t, reason="tilt", tilt=tilt, episode=frame.episode,
                                   detail=f"IMU tilt {math.degrees(tilt):.1f} deg"))

    def to_robot(msg: JointTargets | Reset) -> None:
        if peer["addr"] is not None:
            sock.sendto(encode(msg), peer["addr"])
            svc.count_out(UDP_KEY)

    def on_push(push: Push) -> None:
        peer["pushes_ignored"] += 1
        log.warning("push %d ignored: a real robot is pushed by hand or a push device", push.push_id)

    def receive() -> None:
        while not stopped.is_set():
            try:
                data, addr = sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            svc.post(lambda data=data, addr=addr: from_robot(data, addr))

    stopped = threading.Event()
    svc.on(keys.joint_targets(robot), JointTargets, to_robot, check=targets_problem)
    svc.on(keys.reset(robot), Reset, to_robot)
    svc.on(keys.push(robot), Push, on_push)
    receiver = threading.Thread(target=receive, daemon=True)
    receiver.start()
    try:
        svc.run()
    finally:
        stopped.set()
        receiver.join(timeout=1)
        sock.close()
