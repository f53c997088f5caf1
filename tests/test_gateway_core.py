"""The gateway's safety logic (plant/gateway/core.py) on a simulated clock: watchdogs, Hold, Reset, clamping,
the pinned address; and the wire protocol's header (plant/gateway/protocol.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from interfaces import (FallEvent, Hold, JointTargets, Push, Reset, RobotReset, SafetyEvent, SensorFrame, decode,
                        encode)
from model.robot import joint_limits
from plant.gateway.core import GatewayConfig, GatewayCore, GatewaySettingsError
from plant.gateway.protocol import HEADER, MAGIC, RESYNC_AFTER, VERSION, Datagram, ProtocolError, newer, pack, unpack
from plant.sim.biped_sim import standing_pose

ROBOT = ("127.0.0.1", 5001)
STAND = standing_pose().tolist()


class Outbox:
    def __init__(self) -> None:
        self.robot: list = []
        self.bus: list = []

    def to_robot(self, data: bytes) -> None:
        self.robot.append(unpack(data).msg)

    def to_bus(self, msg) -> None:
        self.bus.append(msg)

    def sent(self, kind):
        return [m for m in self.robot if isinstance(m, kind)]

    def events(self, kind=SafetyEvent):
        return [m for m in self.bus if isinstance(m, kind)]


def frame(k: int, episode: int = 0, quat=(1.0, 0.0, 0.0, 0.0), pos=STAND) -> SensorFrame:
    return SensorFrame(tick=k, t=k * 0.01, episode=episode, joint_pos=list(pos), joint_vel=[0.0] * 12,
                       imu_quat=list(quat), imu_gyro=[0.0] * 3, imu_acc=[0.0, 0.0, 9.81])


def targets(k: int, pos=STAND) -> JointTargets:
    return JointTargets(tick=k, t=k * 0.01, positions=list(pos), phase=1.0, support="left")


class Link:
    """A gateway core and a robot that sends datagram ``seq`` numbers in order; ``now`` in s."""

    def __init__(self, **config) -> None:
        self.out = Outbox()
        self.core = GatewayCore(GatewayConfig(**config), self.out)
        self.seq = 0

    def send(self, msg, now: float, source=ROBOT) -> None:
        self.seq += 1
        self.core.datagram(pack(msg, self.seq), source, now)

    def walk(self, ticks: range, episode: int = 0) -> float:
        """Frames every 10 ms, each answered by targets 3 ms later; returns the time of the last frame."""
        for k in ticks:
            now = k * 0.01
            self.send(frame(k, episode), now)
            self.core.poll(now + 0.001)
            self.core.targets(targets(k))
            self.core.poll(now + 0.005)
        return now


def test_header_is_eight_bytes_and_round_trips():
    data = pack(Hold(tick=3, t=0.03, reason="link_lost"), 2**32 + 5)
    assert data[:2] == MAGIC and data[2] == VERSION and data[3] == Datagram.HOLD and HEADER.size == 8
    assert unpack(data) == (Datagram.HOLD, 5, Hold(tick=3, t=0.03, reason="link_lost"))
    for bad, reason in ((b"XX" + data[2:], "no_header"), (data[:2] + bytes([9]) + data[3:], "version"),
                        (data[:3] + bytes([99]) + data[4:], "type"), (data[:8] + b"\x93\x01", "body"),
                        (data[:5], "no_header"), (data + b"\x00" * 1400, "too_long")):
        with pytest.raises(ProtocolError) as err:
            unpack(bad)
        assert err.value.reason == reason


def test_sequence_numbers_wrap():
    assert newer(1, 0) and newer(0, 2**32 - 1) and not newer(5, 5) and not newer(4, 5)


def test_frames_reach_the_bus_and_targets_the_robot():
    link = Link()
    link.walk(range(10))
    assert [m.tick for m in link.out.events(SensorFrame)] == list(range(10))
    assert [m.tick for m in link.out.sent(JointTargets)] == list(range(10))
    assert link.core.describe(0.1)["link"] == "up" and link.core.describe(0.1)["robot"] == "127.0.0.1:5001"
    assert not link.out.events()


def test_command_watchdog_holds_at_the_fourth_unanswered_frame_and_only_a_reset_ends_it():
    link = Link()
    last = link.walk(range(20))
    for k in (20, 21, 22):  # frames go on, the controllers are silent from now
        link.send(frame(k), last + 0.01 * (k - 19))
        link.core.poll(last + 0.01 * (k - 19) + 0.009)
    assert not link.out.sent(Hold)
    link.send(frame(23), last + 0.04)  # 37 ms after the last targets (3 ms after frame 19)
    assert link.out.sent(Hold)[0].reason == "command_timeout"
    assert [e.kind for e in link.out.events()] == ["command_timeout"]
    sent = len(link.out.sent(JointTargets))
    link.walk(range(24, 40))  # the controllers come back: nothing reaches the robot, the Hold is repeated
    assert len(link.out.sent(JointTargets)) == sent
    assert len(link.out.sent(Hold)) == 1 + 16 and link.core.dropped["holding"] == 16
    link.core.reset(Reset(tick=0, t=0.0, seed=7), 0.4)
    assert link.out.sent(RobotReset)[-1] == RobotReset(tick=39, t=0.39, seed=7, episode=1)
    link.walk(range(40, 45), episode=0)  # the robot has not executed it yet
    assert len(link.out.sent(JointTargets)) == sent
    link.send(frame(45, episode=1), 0.45)
    link.core.targets(targets(44))  # answers a frame of the last episode: never applied to the new one
    assert len(link.out.sent(JointTargets)) == sent and link.core.dropped["stale"] == 1
    link.walk(range(46, 50), episode=1)
    assert len(link.out.sent(JointTargets)) == sent + 4
    assert link.core.describe(0.5)["state"] == "upright" and link.core.trips == {"command_timeout": 1}
    assert link.core.describe(0.5)["targets_dropped"] == "holding 21, stale 1"  # 16 held, 5 awaiting the Reset


def test_link_watchdog_holds_within_its_timeout_and_frames_coming_back_do_not_end_it():
    link = Link()
    last = link.walk(range(20))
    link.core.poll(last + 0.049)
    assert not link.out.sent(Hold)
    link.core.poll(last + 0.051)
    assert link.out.sent(Hold)[0].reason == "link_lost" and link.core.link == "lost"
    assert [e.kind for e in link.out.events()] == ["link_lost"]  # not a command timeout: no frame came
    backlog = Link()
    last = backlog.walk(range(5))
    backlog.core.poll(last + 0.2, heard=last + 0.19)  # frames reached the socket, not handled yet: no silence
    assert backlog.core.link == "up" and not backlog.out.sent(Hold)
    link.walk(range(220, 230))  # 2 s later the robot is back, mid-step
    assert link.core.link == "up" and link.core.describe(2.3)["state"] == "holding: link_lost"
    assert max(m.tick for m in link.out.sent(JointTargets)) == 19


def test_unanswered_reset_is_repeated_then_reported():
    link = Link()
    last = link.walk(range(5))
    link.core.reset(Reset(tick=0, t=0.0, seed=1), last)
    for ms in range(1, 441):
        if ms % 10 == 0:
            link.send(frame(5 + ms // 10), last + ms / 1000)  # frames keep coming, still of episode 0
        link.core.poll(last + ms / 1000)
    assert len(link.out.sent(RobotReset)) == 1 + 8  # once, then every 50 ms
    assert all(r.episode == 1 for r in link.out.sent(RobotReset))
    for i in range(45, 215):
        link.core.poll(last + 0.01 * i)
    assert [e.kind for e in link.out.events()][-1] == "reset_unanswered"


def test_targets_are_clamped_rate_limited_and_never_non_finite():
    lim = joint_limits()
    link = Link(max_joint_step=0.1)
    link.send(frame(0), 0.0)
    far = np.array(STAND)
    far[3] = lim["upper"][3] + 1.0  # a knee past its limit
    link.core.targets(targets(0, far))
    sent = np.array(link.out.sent(JointTargets)[-1].positions)
    assert sent[3] == pytest.approx(STAND[3] + 0.1) and np.delete(sent, 3).tolist() == np.delete(STAND, 3).tolist()
    for k in range(1, 40):
        link.send(frame(k), k * 0.01)
        link.core.targets(targets(k, far))
    sent = np.array([m.positions for m in link.out.sent(JointTargets)])
    assert np.all(sent >= lim["lower"]) and np.all(sent <= lim["upper"]) and sent[-1][3] == lim["upper"][3]
    assert np.abs(np.diff(sent, axis=0)).max() <= 0.1 + 1e-12
    assert link.core.clamped == 40 and link.core.rate_limited > 0
    nan = targets(40, [math.nan] * 12)  # constructed, never decoded: the bus codec would refuse it
    link.send(frame(40), 0.4)
    link.core.targets(nan)
    assert link.out.sent(Hold)[-1].reason == "unsafe_targets"
    assert all(np.isfinite(m.positions).all() for m in link.out.sent(JointTargets))


def test_the_first_sender_is_pinned_and_others_are_counted_and_dropped():
    link = Link()
    link.walk(range(3))
    link.send(frame(3), 0.03, source=("127.0.0.1", 6666))
    link.core.datagram(b"garbage", ("10.0.0.9", 1), 0.03)
    link.core.datagram(b"garbage", ROBOT, 0.03)
    link.core.targets(targets(2))
    assert link.out.events(SensorFrame)[-1].tick == 2 and link.core.robot == ROBOT
    assert link.core.problems == {("127.0.0.1:6666", "foreign_source"): 1, ("10.0.0.9:1", "foreign_source"): 1,
                                  ("127.0.0.1:5001", "no_header"): 1}
    configured = Link(robot=("127.0.0.1", 7000))
    configured.send(frame(0), 0.0)
    assert configured.core.frame is None and configured.core.problems[("127.0.0.1:5001", "foreign_source")] == 1


def test_a_robot_restart_or_a_fall_holds_it():
    link = Link()
    link.walk(range(50))
    link.send(frame(0), 0.5)  # the robot rebooted: its tick starts again
    assert [e.kind for e in link.out.events()] == ["robot_restarted"]
    half = math.radians(50) / 2
    fallen = Link()
    fallen.walk(range(5))
    fallen.send(frame(5, quat=(math.cos(half), 0.0, math.sin(half), 0.0)), 0.05)
    fallen.send(frame(6, quat=(math.cos(half), 0.0, math.sin(half), 0.0)), 0.06)
    assert [f.tick for f in fallen.out.events(FallEvent)] == [5]
    assert [e.kind for e in fallen.out.events()] == ["fallen"] and fallen.core.describe(0.06)["state"] == "holding: fallen"


def test_out_of_order_datagrams_are_dropped_and_gaps_counted():
    link = Link()
    link.core.datagram(pack(frame(0), 10), ROBOT, 0.0)
    link.core.datagram(pack(frame(1), 9), ROBOT, 0.01)
    link.core.datagram(pack(frame(2), 13), ROBOT, 0.02)
    assert [m.tick for m in link.out.events(SensorFrame)] == [0, 2]
    assert link.core.problems[("127.0.0.1:5001", "out_of_order")] == 1 and link.core.sequence.lost == 2


def test_a_robot_that_counts_from_the_start_again_is_taken_back_and_held():
    link = Link()
    link.walk(range(30))  # sequence numbers 1..30
    link.seq = 0  # the robot restarts: its datagrams number from 1 again, its ticks too
    for k in range(RESYNC_AFTER):
        link.send(frame(k), 0.3 + 0.01 * k)
    assert link.core.frame.tick == 29 and link.core.problems[("127.0.0.1:5001", "out_of_order")] == RESYNC_AFTER
    link.send(frame(RESYNC_AFTER), 0.5)
    assert link.core.frame.tick == RESYNC_AFTER and link.out.sent(Hold)[-1].reason == "robot_restarted"


def test_pushes_go_to_the_robot():
    link = Link()
    link.walk(range(2))
    link.core.push(Push(tick=50, t=0.5, push_id=3, impulse=2.0, direction=[1.0, 0.0], duration=0.1))
    assert link.out.sent(Push)[0].push_id == 3 and link.core.pushes_forwarded == 1


def test_settings_from_the_environment():
    assert GatewayConfig.from_env({}).listen == ("127.0.0.1", 7600)
    env = {"BIPED_GATEWAY_LISTEN": "0.0.0.0:9000", "BIPED_GATEWAY_ROBOT": "10.0.0.2:7601",
           "BIPED_GATEWAY_COMMAND_TIMEOUT_TICKS": "5"}
    c = GatewayConfig.from_env(env)
    assert c.listen == ("0.0.0.0", 9000) and c.robot == ("10.0.0.2", 7601) and c.command_timeout_ticks == 5
    for var, value in (("LISTEN", "7600"), ("ROBOT", "host:x"), ("LINK_TIMEOUT_S", "-1"), ("MAX_JOINT_STEP", "nan"),
                       ("COMMAND_TIMEOUT_TICKS", "0.5"), ("COMMAND_TIMEOUT_TICKS", "0")):
        with pytest.raises(GatewaySettingsError, match=f"BIPED_GATEWAY_{var}"):
            GatewayConfig.from_env({f"BIPED_GATEWAY_{var}": value})


def test_messages_of_the_protocol_decode_as_bus_messages():
    assert decode(encode(RobotReset(tick=1, t=0.01, seed=2, episode=3)), RobotReset).episode == 3
