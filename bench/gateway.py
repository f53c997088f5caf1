"""`biped bench gateway`: latency through the robot gateway and the reaction times of its watchdogs.

A private router and the analytic stack with the gateway as its plant (defaults: command watchdog
3 frames, link watchdog 50 ms), all leashed processes; the bench itself is the robot: it sends a
standing SensorFrame every 10 ms over UDP and times what comes back at its socket.

latency_ms       SensorFrame(k) sent -> JointTargets(k) received, at the robot's socket, over
                 ``--duration`` s of walking in place (p50, p99, max; ``unanswered`` frames)
link_watchdog    per trial: the robot goes silent; ms from its last SensorFrame to the Hold
                 ('link_lost') arriving (target: 60 ms); then a Reset and walking again
command_watchdog per trial: motion is SIGKILLed while the robot streams; ms from the last
                 JointTargets and from the kill to the Hold ('command_timeout') arriving (target:
                 40 ms from the last JointTargets); motion is restarted, a Reset, walking again
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from interfaces import Hold, JointTargets, Reset, RobotReset, SensorFrame, WalkCommand, encode, keys, mode_services
from orchestrator.arguments import positive_float, positive_int
from orchestrator.params import StackParams, service_env
from orchestrator.stack import BusClient, LocalStack, StackDied
from plant.gateway.protocol import pack, unpack
from plant.sim.biped_sim import standing_pose
from services.runtime.config import RuntimeConfig

MODE = "analytic"


class BenchRobot:
    """A standing robot on UDP that records when each JointTargets and Hold arrives (perf_counter, s)."""

    def __init__(self, gateway: tuple[str, int]) -> None:
        self.gateway = gateway
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.tick = self.episode = self.seq = 0
        self.sent: dict[int, float] = {}  # tick -> when its SensorFrame was sent
        self.targets: dict[int, float] = {}  # tick -> when its first JointTargets arrived
        self.holds: list[tuple[float, str]] = []

    def _receive(self) -> None:
        while True:
            try:
                data = self.sock.recv(2048)
            except BlockingIOError:
                return
            now = time.perf_counter()
            msg = unpack(data).msg
            if isinstance(msg, JointTargets):
                self.targets.setdefault(msg.tick, now)
            elif isinstance(msg, Hold):
                self.holds.append((now, msg.reason))
            elif isinstance(msg, RobotReset):
                self.episode = max(self.episode, msg.episode)

    def run(self, seconds: float, send: bool = True) -> None:
        """``seconds`` at 100 Hz, a SensorFrame each tick if ``send``, receiving all the while."""
        due = time.perf_counter()
        end = due + seconds
        while due < end:
            if send:
                self.tick += 1
                self.seq += 1
                frame = SensorFrame(tick=self.tick, t=self.tick * 0.01, episode=self.episode,
                                    joint_pos=standing_pose().tolist(), joint_vel=[0.0] * 12,
                                    imu_quat=[1.0, 0.0, 0.0, 0.0], imu_gyro=[0.0] * 3, imu_acc=[0.0, 0.0, 9.81])
                self.sock.sendto(pack(frame, self.seq), self.gateway)
                self.sent[self.tick] = time.perf_counter()
            due += 0.01
            while (left := due - time.perf_counter()) > 0:
                self._receive()
                time.sleep(min(left, 0.0005))
        self._receive()

    def first_hold(self, after: float, reason: str) -> float | None:
        return next((t for t, r in self.holds if t >= after and r == reason), None)


def _ms(x: float) -> float:
    return round(1000.0 * x, 2)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=positive_float, default=20.0,
                        help="s of walking for the latency (default %(default)s)")
    parser.add_argument("--trials", type=positive_int, default=5, help="trials of each watchdog (default %(default)s)")
    parser.add_argument("--port", type=int, default=7465, help="router port on 127.0.0.1 (default %(default)s)")


def run(args: argparse.Namespace) -> dict:
    config = RuntimeConfig.from_env(endpoints=(f"tcp/127.0.0.1:{args.port}",), robot=f"gwb{os.getpid()}",
                                    timing="realtime")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        udp = probe.getsockname()[1]
    env = {"BIPED_PLANT": "gateway", "BIPED_GATEWAY_LISTEN": f"127.0.0.1:{udp}", **service_env(StackParams())}
    load = os.getloadavg()
    stack = LocalStack(config, mode_services(MODE), Path(tempfile.mkdtemp(prefix="biped-bench-gateway-")), env,
                       leash=True)
    robot = BenchRobot(("127.0.0.1", udp))
    admin = None
    try:
        stack.start()
        admin = BusClient(config)

        def reset_and_walk() -> None:
            episode = robot.episode
            admin.session.put(keys.reset(config.robot), encode(Reset(tick=0, t=0.0, seed=0)))
            robot.run(1.5)
            if robot.episode != episode + 1:
                raise StackDied("the gateway sent no RobotReset for a Reset")

        admin.session.put(keys.command(config.robot), encode(WalkCommand(tick=0, t=0.0, mode=MODE,
                                                                         step_size=[0.0, 0.0, 0.0])))
        robot.run(2.0)  # the controllers' first ticks
        reset_and_walk()
        first = robot.tick + 1
        robot.run(args.duration)
        ticks = range(first, robot.tick + 1)
        latency = np.array([robot.targets[k] - robot.sent[k] for k in ticks if k in robot.targets])
        link = []
        for _ in range(args.trials):
            last_frame = robot.sent[robot.tick]
            robot.run(0.3, send=False)
            hold = robot.first_hold(last_frame, "link_lost")
            link.append(None if hold is None else _ms(hold - last_frame))
            reset_and_walk()
        command = []
        for _ in range(args.trials):
            killed = time.perf_counter()
            os.kill(stack.pids()["motion"], signal.SIGKILL)
            robot.run(0.3)
            hold = robot.first_hold(killed, "command_timeout")
            last_targets = max(robot.targets.values())
            command.append(None if hold is None else {"from_last_targets": _ms(hold - last_targets),
                                                      "from_kill": _ms(hold - killed)})
            stack.start_service("motion")
            if admin.wait_alive(config.robot, ["motion"], timeout=30):
                raise StackDied("motion did not come back")
            reset_and_walk()
        plant = admin.health(config.robot, "plant")
        worst_link = max((x for x in link if x is not None), default=None)
        worst_command = max((c["from_last_targets"] for c in command if c is not None), default=None)
        return {
            "latency_ms": {"p50": _ms(np.percentile(latency, 50)), "p99": _ms(np.percentile(latency, 99)),
                           "max": _ms(latency.max()), "n": int(len(latency)),
                           "unanswered": len(ticks) - int(len(latency))},
            "latency_measured_at": "the robot's UDP socket: JointTargets(k) arrival minus SensorFrame(k) send",
            "link_watchdog_ms": {"trials": link, "max": worst_link, "target": 60.0, "timeout": 50.0},
            "command_watchdog_ms": {"trials": command, "max_from_last_targets": worst_command, "target": 40.0,
                                    "timeout_frames": 3},
            "gateway": None if plant is None else {k: plant.info.get(k) for k in ("watchdog_trips", "clamped",
                                                                                  "rate_limited", "datagrams_lost")},
            "gateway_counts_over": "the whole bench, its own silences included (waiting for a restarted motion)",
            "load_avg_before": [round(x, 2) for x in load],
        }
    finally:
        if admin is not None:
            admin.close()
        robot.sock.close()
        stack.stop()
