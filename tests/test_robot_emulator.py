"""`biped robot-emulator`: its firmware logic on the DART biped, and one campaign through both plants."""

from __future__ import annotations

import dataclasses
import os
import socket
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from interfaces import Hold, JointTargets, Push, PushApplied, RobotReset, SensorFrame, mode_services
from orchestrator import campaign as campaign_file
from orchestrator.campaign_runner import CampaignFailed, survey_attached
from orchestrator.results import DB_NAME
from orchestrator.stack import LocalStack
from plant.emulator import Firmware, FirmwareConfig
from plant.gateway.protocol import RESYNC_AFTER, pack, unpack
from plant.sim.biped_sim import standing_pose
from plant.sim.config import SimConfig
from plant.sim.service import SimPlant

GATEWAY = ("127.0.0.1", 7600)


class Wire:
    """The gateway's side of a Firmware: numbered datagrams in, decoded messages out."""

    def __init__(self, **config) -> None:
        self.fw = Firmware(SimPlant(SimConfig(), 0), FirmwareConfig(**config), GATEWAY)
        self.seq, self.now = 0, 0.0

    def send(self, msg, source=GATEWAY) -> None:
        self.seq += 1
        self.fw.datagram(pack(msg, self.seq), source, self.now)

    def tick(self, n: int = 1) -> list:
        out = []
        for _ in range(n):
            self.now += 0.01
            out += [unpack(d).msg for d in self.fw.control_tick(self.now)]
        return out


def test_the_firmware_streams_frames_and_ground_truth_and_applies_targets():
    wire = Wire()
    out = wire.tick(3)
    assert [type(m).__name__ for m in out] == ["SensorFrame", "GroundTruth"] * 3
    assert [m.tick for m in out if isinstance(m, SensorFrame)] == [1, 2, 3]
    bent = standing_pose()
    bent[3] += 0.3  # the left knee
    for _ in range(30):
        wire.send(JointTargets(tick=wire.fw.plant.tick, t=0.0, positions=bent.tolist()))
        frame = wire.tick()[0]
    assert frame.joint_pos[3] > standing_pose()[3] + 0.2
    assert [type(m) for m in Wire(truth=False).tick(2)] == [SensorFrame, SensorFrame]


def test_hold_freezes_the_measured_pose_until_a_reset_of_a_new_episode():
    wire = Wire()
    wire.tick(5)
    wire.send(Hold(tick=5, t=0.05, reason="link_lost"))
    held = np.array(wire.fw.hold)
    far = standing_pose() + 0.2
    for _ in range(20):
        wire.send(JointTargets(tick=wire.fw.plant.tick, t=0.0, positions=far.tolist()))
        wire.tick()
    assert np.array_equal(wire.fw.hold, held) and wire.fw.counts["targets_ignored"] == 20
    wire.send(RobotReset(tick=25, t=0.25, seed=4, episode=1))
    wire.send(RobotReset(tick=25, t=0.25, seed=4, episode=1))  # the gateway repeats it
    frame = wire.tick()[0]
    assert frame.episode == 1 and wire.fw.hold is None and wire.fw.counts["reset_repeat"] == 1
    wire.send(RobotReset(tick=26, t=0.26, seed=4, episode=1))
    assert wire.tick()[0].episode == 1 and wire.fw.counts["reset_repeat"] == 2


def test_its_own_watchdog_holds_when_targets_stop():
    wire = Wire(watchdog=0.1)
    for _ in range(5):
        wire.send(JointTargets(tick=wire.fw.plant.tick, t=0.0, positions=standing_pose().tolist()))
        wire.tick()
    wire.tick(9)
    assert wire.fw.hold is None
    wire.tick(3)
    assert wire.fw.hold is not None and wire.fw.counts["holds"] == 1


def test_the_push_device_answers_and_firmware_without_one_ignores_pushes():
    push = Push(tick=10, t=0.1, push_id=5, impulse=1.0, direction=[1.0, 0.0], duration=0.1)
    wire = Wire()
    wire.send(push)
    applied = [m for m in wire.tick(12) if isinstance(m, PushApplied)]
    assert [(a.push_id, a.tick) for a in applied] == [(5, 10)]
    bare = Wire(pusher=False)
    bare.send(push)
    assert not [m for m in bare.tick(12) if isinstance(m, PushApplied)] and bare.fw.counts["push_ignored"] == 1


def test_it_obeys_only_the_gateway_and_in_order():
    wire = Wire()
    wire.send(Hold(tick=0, t=0.0, reason="fallen"), source=("127.0.0.1", 9999))
    wire.fw.datagram(b"junk", GATEWAY, 0.0)
    wire.fw.datagram(pack(Hold(tick=0, t=0.0, reason="fallen"), 7), GATEWAY, 0.0)  # the first: taken
    wire.fw.datagram(pack(Hold(tick=0, t=0.0, reason="fallen"), 7), GATEWAY, 0.0)  # a replay
    assert wire.fw.counts["foreign_source"] == 1 and wire.fw.counts["no_header"] == 1
    assert wire.fw.counts["out_of_order"] == 1 and wire.fw.hold is not None


def test_a_restarted_gateway_is_obeyed_after_its_first_datagrams_from_a_hold():
    wire = Wire()
    wire.seq = 5000  # the gateway that ran so far
    wire.send(JointTargets(tick=0, t=0.0, positions=standing_pose().tolist()))
    wire.tick(2)
    wire.seq = 0  # a new gateway: its numbers start again
    for _ in range(RESYNC_AFTER):
        wire.send(RobotReset(tick=2, t=0.02, seed=1, episode=1))
    assert wire.fw.counts["out_of_order"] == RESYNC_AFTER and wire.fw.reset_to is None
    wire.send(RobotReset(tick=2, t=0.02, seed=1, episode=1))
    assert wire.fw.hold is not None and wire.fw.reset_to.episode == 1
    assert wire.tick()[0].episode == 1 and wire.fw.hold is None


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.integration
def test_one_campaign_runs_on_the_simulator_and_through_gateway_and_emulator(tmp_path, private_config, tiny_campaign):
    """The two-plant campaign in short form: 2 pushes per mode on each plant, in real time. The gateway runs
    with 20-frame and 0.3 s watchdogs here (a loaded test machine); docs/results/two_plants.md has the full
    campaign with the defaults."""
    config = private_config("sim2")
    path = tiny_campaign("two.toml", name="two", modes=["open_loop", "analytic"], workers=1, push={"count": 2})
    udp, robot_port = free_udp_port(), free_udp_port()
    gateway_env = {"BIPED_PLANT": "gateway", "BIPED_GATEWAY_LISTEN": f"127.0.0.1:{udp}",
                   "BIPED_GATEWAY_COMMAND_TIMEOUT_TICKS": "20", "BIPED_GATEWAY_LINK_TIMEOUT_S": "0.3"}
    env = {**os.environ, "BIPED_ZENOH_CONNECT": config.endpoints[0]}
    backends = {}
    for robot, extra in (("sim2", {}), ("gw2", gateway_env)):
        robot_config = dataclasses.replace(config, robot=robot, timing="realtime")
        with LocalStack(robot_config, mode_services("analytic"), tmp_path / robot, extra):
            emulator = None
            if robot == "gw2":
                emulator_argv = [sys.executable, "-m", "orchestrator.cli", "robot-emulator", "--gateway",
                                 f"127.0.0.1:{udp}", "--listen", f"127.0.0.1:{robot_port}"]
                # a robot without motion capture cannot be measured: the campaign refuses it before it starts
                with subprocess.Popen([*emulator_argv, "--no-truth"], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL) as blind:
                    with pytest.raises(CampaignFailed, match="gw2: its plant publishes no ground truth"):
                        time.sleep(3)
                        survey_attached(campaign_file.load(path)[0], ["gw2"], ["analytic"], robot_config)
                    blind.terminate()
                # the robot restarts (its ticks and sequence numbers from the start): the gateway takes it back
                emulator = subprocess.Popen(emulator_argv, env=env, stdout=subprocess.DEVNULL,
                                            stderr=open(tmp_path / "emulator.log", "wb"))
            try:
                assert emulator is None or emulator.poll() is None, (tmp_path / "emulator.log").read_text()
                out = tmp_path / f"out-{robot}"
                run = subprocess.run([sys.executable, "-m", "orchestrator.cli", "campaign", "run", str(path),
                                      "--attach", robot, "--out", str(out)], env=env, capture_output=True, text=True,
                                     timeout=300)
                assert run.returncode == 0, run.stdout + run.stderr
            finally:
                if emulator is not None:
                    emulator.terminate()
                    emulator.wait(timeout=10)
            db = sqlite3.connect(out / DB_NAME)
            rows = db.execute("SELECT mode, push_index, valid, invalid_reason FROM pushes ORDER BY mode, push_index").fetchall()
            backends[robot] = db.execute("SELECT backend FROM campaign").fetchone()[0]
            db.close()
            assert [r[:3] for r in rows] == [("analytic", 0, 1), ("analytic", 1, 1), ("open_loop", 0, 1),
                                             ("open_loop", 1, 1)], rows
    assert backends == {"sim2": "attached sim2 (sim plant, realtime)", "gw2": "attached gw2 (gateway plant, realtime)"}
