"""The PreviewedTargets preview: the motion node's CPG run on with a tick's inputs held, and the realtime plant
playing it while the next targets are late (services/motion/service.py, plant/shell.py)."""

from __future__ import annotations

import numpy as np
import pytest

from interfaces import JointTargets, PreviewedTargets, SensorFrame, WalkCommand
from interfaces.robot import CONTROL_DT
from plant.shell import targets_at, targets_problem
from services.motion.service import PREVIEW_EVERY, PREVIEW_ROWS, MotionNode


def frame(k: int) -> SensorFrame:
    return SensorFrame(tick=k, t=k * CONTROL_DT, episode=0, joint_pos=[0.0] * 12, joint_vel=[0.0] * 12,
                       imu_quat=[1.0, 0.0, 0.0, 0.0], imu_gyro=[0.0] * 3, imu_acc=[0.0, 0.0, 9.81])


def walk(node: MotionNode, ticks: int) -> list[PreviewedTargets]:
    cmd = WalkCommand(tick=0, t=0.0, mode="open_loop", step_size=[0.03, 0.0, 0.0])
    return [node.tick(frame(k), cmd) for k in range(ticks)]


def test_the_preview_leaves_the_targets_as_they_were_and_predicts_the_cpg_with_its_inputs_held():
    plain = walk(MotionNode(), 900)
    previewed = walk(MotionNode(preview_rows=PREVIEW_ROWS, preview_every=PREVIEW_EVERY), 900)
    assert [m.positions for m in plain] == [m.positions for m in previewed]
    assert all(m.preview == [] for m in plain)
    assert all(len(m.preview) == PREVIEW_ROWS and m.preview_every == PREVIEW_EVERY for m in previewed)
    # open loop with a constant command: the inputs really are held, so each row is (nearly: the preview steps
    # the CPG in PREVIEW_EVERY ticks at once) what the node sends that many ticks later, through steps and exchanges
    error = max(np.abs(np.subtract(m.preview[i], previewed[k + PREVIEW_EVERY * (i + 1)].positions)).max()
                for k, m in enumerate(previewed[500:880], start=500) for i in range(PREVIEW_ROWS))
    assert error < 0.005, error  # rad


def test_the_plant_plays_the_preview_between_its_rows_and_holds_its_last_row():
    rows = [[0.1 * (i + 1)] * 12 for i in range(3)]
    msg = PreviewedTargets(tick=100, t=1.0, positions=[0.0] * 12, preview=rows, preview_every=4)
    assert targets_at(msg, 100)[0] == 0.0
    assert targets_at(msg, 101)[0] == pytest.approx(0.025)
    assert targets_at(msg, 104)[0] == pytest.approx(0.1)
    assert targets_at(msg, 110)[0] == pytest.approx(0.25)
    assert targets_at(msg, 112)[0] == pytest.approx(0.3) == targets_at(msg, 150)[0]
    held = PreviewedTargets(tick=100, t=1.0, positions=[0.2] * 12)  # no preview: the targets are held
    assert targets_at(held, 107)[0] == 0.2


def test_a_preview_beyond_a_joint_limit_is_refused_like_the_targets():
    from model.robot import joint_limits

    beyond = np.array(joint_limits()["upper"]) + 0.1
    ok = PreviewedTargets(tick=1, t=0.0, positions=[0.0] * 12, preview=[[0.0] * 12])
    bad = PreviewedTargets(tick=1, t=0.0, positions=[0.0] * 12, preview=[[0.0] * 12, np.minimum(beyond, 3.0).tolist()])
    assert targets_problem(ok) is None
    assert targets_problem(bad) == "joint_limit"


def test_walking_in_place_through_controller_stalls_falls_without_the_preview_and_not_with_it():
    """300 ms without fresh targets every ~2 s (bench/stall.py): holding the targets fells the robot, the preview
    carries it through. (Before the analytic runaway guard 200 ms did; with it the held robot survives 200 and
    250 ms stalls in this episode.)"""
    from bench.stall import check
    from orchestrator.params import StackParams

    r = check("analytic", [30], seeds=1, duration=20.0, every=2.0, params=StackParams())
    assert r["hold"]["30 ticks"]["falls"] == 1, r["hold"]
    assert r["preview"]["30 ticks"]["falls"] == 0, r["preview"]
    assert r["preview"]["30 ticks"]["stalled_ticks"] >= 6 * 30  # the stalls happened


def test_the_robot_protocol_and_other_receivers_see_plain_joint_targets():
    """A PreviewedTargets decodes as JointTargets (the gateway, a recorder) without its preview, and the targets the
    gateway sends the robot carry no preview fields: the UDP protocol's bytes are those of JointTargets."""
    import msgspec

    from interfaces import decode, encode

    previewed = PreviewedTargets(tick=3, t=0.03, positions=[0.1] * 12, phase=1.0, support="left",
                                 preview=[[0.2] * 12], preview_every=5)
    plain = decode(encode(previewed), JointTargets)
    assert type(plain) is JointTargets and msgspec.to_builtins(plain) == msgspec.to_builtins(
        JointTargets(tick=3, t=0.03, positions=[0.1] * 12, phase=1.0, support="left"))
    assert "preview" not in msgspec.to_builtins(plain)
