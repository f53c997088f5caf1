"""The real-robot gateway as a real process between a UDP robot and real services on 127.0.0.1.

``FakeRobot`` is firmware written from docs/robot-protocol.md alone: ``struct`` for the header,
plain ``msgpack`` for the bodies, no project code. The reaction times asked of the watchdogs (Hold
within 60 ms of a silent link, 40 ms of a dead controller) are measured by `biped bench gateway` with
the default timeouts, and tests/test_gateway_core.py checks them on a simulated clock; here the
gateway runs with 50-frame and 0.3 s timeouts, so that a loaded test machine (a controller descheduled for
a fifth of a second) does not trip them, and the tests check what happens."""

from __future__ import annotations

import math
import os
import signal
import socket
import struct
import threading
import time

import msgpack
import pytest

from conftest import wait_until
from interfaces import SafetyEvent, decode, encode, keys
from interfaces.experiment import Reset
from model.robot import joint_limits
from orchestrator.stack import BusClient

pytestmark = pytest.mark.integration
HEADER = struct.Struct(">2sBBI")  # magic, version, type, sequence number (docs/robot-protocol.md)
SENSOR_FRAME, JOINT_TARGETS, HOLD, ROBOT_RESET = 1, 16, 17, 18
STAND = [0.0, 0.0, -0.3, 0.6, -0.3, 0.0] * 2


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeRobot:
    """A robot that streams SensorFrames and records what the gateway sends it."""

    def __init__(self, gateway: tuple[str, int]) -> None:
        self.gateway = gateway
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.seq = self.tick = self.episode = 0
        self.got: list[tuple[float, int, dict]] = []  # (arrival, type, body)
        self.sending, self.closed = False, False
        self.joint_pos = list(STAND)  # what the encoders read
        self.runner: threading.Thread | None = None

    def start(self) -> None:
        """Power on: the robot runs in a thread from now (the controllers should be up: the first JointTargets
        arm the gateway's command watchdog)."""
        self.runner = threading.Thread(target=self.run, daemon=True)
        self.runner.start()

    @property
    def address(self) -> str:
        return "%s:%d" % self.sock.getsockname()

    def datagram(self, kind: int, body: dict) -> bytes:
        self.seq += 1
        return HEADER.pack(b"BP", 1, kind, self.seq) + msgpack.packb(body)

    def frame(self, quat=(1.0, 0.0, 0.0, 0.0)) -> bytes:
        self.tick += 1
        return self.datagram(SENSOR_FRAME, {
            "tick": self.tick, "t": self.tick * 0.01, "schema": 1, "episode": self.episode,
            "joint_pos": self.joint_pos, "joint_vel": [0.0] * 12, "imu_quat": list(quat), "imu_gyro": [0.0] * 3,
            "imu_acc": [0.0, 0.0, 9.81]})

    def receive(self) -> None:
        while True:
            try:
                data = self.sock.recv(2048)
            except BlockingIOError:
                return
            magic, version, kind, _ = HEADER.unpack_from(data)
            assert (magic, version) == (b"BP", 1)
            self.got.append((time.monotonic(), kind, msgpack.unpackb(data[8:])))
            if kind == ROBOT_RESET:  # the firmware executes a Reset: the new episode from the next frame
                self.episode = max(self.episode, self.got[-1][2]["episode"])

    def run(self) -> None:
        """At 100 Hz until closed: a frame each tick while ``sending`` (off: a silent link), replies recorded."""
        due = time.monotonic()
        while not self.closed:
            if self.sending:
                self.sock.sendto(self.frame(), self.gateway)
            due += 0.01
            while time.monotonic() < due:
                self.receive()
                time.sleep(0.001)

    def stream(self, seconds: float, send: bool = True) -> None:
        """Let the robot run ``seconds`` more, sending frames or not."""
        self.sending = send
        time.sleep(seconds)
        self.sending = True

    def since(self, t0: float, kind: int) -> list[tuple[float, int, dict]]:
        return [g for g in self.got if g[0] >= t0 and g[1] == kind]


@pytest.fixture
def gateway(bus):
    """A gateway plant on a free UDP port and a bus client; yields (spawn, admin, robot, safety events, env)."""
    config, env, spawn = bus
    port = free_udp_port()
    env.update(BIPED_PLANT="gateway", BIPED_GATEWAY_LISTEN=f"127.0.0.1:{port}", BIPED_TIMING="realtime",
               BIPED_GATEWAY_COMMAND_TIMEOUT_TICKS="50", BIPED_GATEWAY_LINK_TIMEOUT_S="0.3")
    spawn("-m", "orchestrator.cli", "service", "plant")
    admin = BusClient(config)
    events: list[SafetyEvent] = []
    sub = admin.session.declare_subscriber(keys.safety(config.robot),
                                           lambda s: events.append(decode(s.payload.to_bytes(), SafetyEvent)))
    robot = FakeRobot(("127.0.0.1", port))
    try:
        assert not admin.wait_alive(config.robot, ["plant"], timeout=30)
        yield spawn, admin, robot, events, config
    finally:
        robot.closed = True
        if robot.runner is not None:
            robot.runner.join(timeout=2)
        sub.undeclare()
        admin.close()
        robot.sock.close()


def start_controllers(spawn, admin, config) -> dict:
    """The analytic mode's controllers as processes, alive."""
    procs = {name: spawn("-m", "orchestrator.cli", "service", name) for name in ("estimation", "analytic", "motion")}
    assert not admin.wait_alive(config.robot, list(procs), timeout=30)
    return procs


def test_a_fake_robot_drives_a_stack_and_nobody_else_can(gateway):
    spawn, admin, robot, events, config = gateway
    start_controllers(spawn, admin, config)
    robot.start()
    robot.stream(2.0)
    targets = [body for _, kind, body in robot.got if kind == JOINT_TARGETS]
    assert len(targets) >= 150, f"{len(targets)} JointTargets for 200 frames; {events}"
    lim = joint_limits()
    assert all(len(b["positions"]) == 12 and all(lo <= q <= hi for q, lo, hi in zip(b["positions"], lim["lower"],
                                                                                    lim["upper"])) for b in targets)
    assert not events, events
    info = admin.health(config.robot, "plant").info
    assert info["robot"] == robot.address and info["link"] == "up" and float(info["since_datagram_s"]) < 1.0

    # a second sender: its frames are not published, nothing is sent to it, the robot keeps its targets
    intruder = FakeRobot(robot.gateway)
    intruder.tick = robot.tick + 100
    for _ in range(20):
        intruder.sock.sendto(intruder.frame(), robot.gateway)
    before = len(robot.got)
    robot.stream(0.5)
    assert len(robot.since(0.0, JOINT_TARGETS)) > len(targets) and len(robot.got) > before
    intruder.receive()
    assert intruder.got == []
    # a flood of 50,000 datagrams: the gateway stays alive and counts what the kernel delivered
    junk = intruder.frame()
    for _ in range(50_000):
        try:
            intruder.sock.sendto(junk, robot.gateway)
        except BlockingIOError:
            pass
    key = f"udp {intruder.address}"
    assert wait_until(lambda: admin.health(config.robot, "plant").rejected.get(key, {}).get("foreign_source", 0)
                      >= 20 + 1000, timeout=20)
    robot.stream(0.5)
    health = admin.health(config.robot, "plant")
    assert 1000 < health.rejected[key]["foreign_source"] <= 50_020 and health.info["robot"] == robot.address
    garbage = b"\x93\x01garbage"
    for _ in range(10):
        robot.sock.sendto(garbage, robot.gateway)
    assert wait_until(lambda: admin.health(config.robot, "plant").decode_errors.get(f"udp {robot.address}") == 10, 10.0), \
        admin.health(config.robot, "plant").decode_errors
    intruder.sock.close()


def test_watchdogs_hold_the_robot_and_only_a_reset_lets_it_walk_again(gateway):
    spawn, admin, robot, events, config = gateway
    motion = start_controllers(spawn, admin, config)["motion"]
    robot.start()
    robot.stream(1.0)
    assert len(robot.since(0.0, JOINT_TARGETS)) >= 70, events

    silent = time.monotonic()  # the link goes quiet for 2 s
    robot.stream(2.0, send=False)
    holds = robot.since(silent, HOLD)
    assert holds and holds[0][2]["reason"] == "link_lost" and holds[0][0] - silent < 0.5
    assert wait_until(lambda: [e.kind for e in events] == ["link_lost"], 10.0)
    assert admin.health(config.robot, "plant").info["state"] == "holding: link_lost"

    back = time.monotonic()  # the link is back, mid-step: Holds, no targets
    robot.stream(1.0)
    assert robot.since(back, JOINT_TARGETS) == [] and len(robot.since(back, HOLD)) >= 70

    reset = time.monotonic()
    admin.session.put(keys.reset(config.robot), encode(Reset(tick=0, t=0.0, seed=3)))
    walking = wait_until(lambda: len(robot.since(reset, JOINT_TARGETS)) >= 50, 10.0)
    health = admin.health(config.robot, "plant")
    assert walking, (len(robot.since(reset, JOINT_TARGETS)), events, health.info, health.rejected)
    resets = robot.since(reset, ROBOT_RESET)
    assert resets and resets[0][2]["episode"] == 1 and robot.episode == 1
    assert health.info["state"] == "upright", health.info

    motion.send_signal(signal.SIGKILL)  # the controllers die; the robot's frames go on
    killed = time.monotonic()
    robot.stream(1.5)
    holds = robot.since(killed, HOLD)
    assert holds and holds[0][2]["reason"] == "command_timeout" and holds[0][0] - killed < 1.0
    assert wait_until(lambda: [e.kind for e in events] == ["link_lost", "command_timeout"], 10.0)
    trips = admin.health(config.robot, "plant").info["watchdog_trips"]
    assert trips == "command_timeout 1, link_lost 1"


def test_out_of_limit_targets_are_clamped_and_non_finite_ones_never_reach_the_robot(gateway):
    _, admin, robot, events, config = gateway
    lim = joint_limits()
    hip_roll = 1
    robot.joint_pos[hip_roll] = float(lim["upper"][hip_roll]) - 0.05  # the leg is near its limit
    robot.start()
    robot.stream(0.3)
    past = list(robot.joint_pos)
    past[hip_roll] = float(lim["upper"][hip_roll]) + 0.02  # within the bus bounds (pi), past the URDF limit
    nan = list(STAND)
    nan[0] = math.nan
    for positions in (nan, [math.inf] * 12, past):
        body = {"tick": robot.tick, "t": robot.tick * 0.01, "schema": 1, "positions": positions, "phase": 0.0,
                "support": "double"}
        admin.session.put(keys.joint_targets(config.robot), msgpack.packb(body))
        robot.stream(0.05)
    sent = [body["positions"] for _, kind, body in robot.got if kind == JOINT_TARGETS]
    assert len(sent) == 1 and sent[0][hip_roll] == float(lim["upper"][hip_roll])
    assert all(math.isfinite(q) for q in sent[0])
    health = admin.health(config.robot, "plant")
    assert health.rejected[keys.joint_targets(config.robot)] == {"range:$.positions[0]": 2}
    assert health.info["clamped"] == "1" and health.info["rate_limited"] == "0"
    # one target, then silence while the frames go on: a dead controller
    assert wait_until(lambda: [e.kind for e in events] == ["command_timeout"], 10.0)


def test_the_gateway_refuses_bad_settings_with_one_line(tmp_path):
    import subprocess
    import sys
    env = {**os.environ, "BIPED_PLANT": "gateway", "BIPED_GATEWAY_LINK_TIMEOUT_S": "soon",
           "BIPED_ZENOH_CONNECT": "tcp/127.0.0.1:1"}
    run = subprocess.run([sys.executable, "-m", "orchestrator.cli", "service", "plant"], env=env, capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 2 and run.stderr.strip() == (
        "biped service plant: BIPED_GATEWAY_LINK_TIMEOUT_S='soon': expected a number")
