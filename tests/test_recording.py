"""Recordings (orchestrator.recording): a real trial's .rrd read back with Rerun's own reader, its replay
rendered to GIF and MP4, a live view of a running stack, a campaign's recorded push, and the one-line errors."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from orchestrator.provenance import environment_label
from orchestrator.recording.reader import read_recording, robot_frames
from orchestrator.recording.render import render
from orchestrator.trial import PushSpec, run_trial

from conftest import free_port

REPO = Path(__file__).resolve().parents[1]
SERVE_CLOSE_S = 2.0  # s `biped view` may take to close the bus and the stream after its --duration (measured: 0.01)
SERVE_EXIT_S = 10.0  # s `biped view --serve` may take to exit after its --duration (measured: 1 s idle, 3.8 s loaded)
pytestmark = pytest.mark.integration

#: the entities every recording of a stack with estimation, analytic and learning holds
ENTITIES = {"world/robot", "world/com", "world/capture_point", "world/support_polygon", "world/footsteps/actual",
            "world/footsteps/planned", "world/push", "plots/trunk/pitch_deg", "plots/trunk/roll_deg",
            "plots/step_error/sagittal_cm", "plots/learned/d_step_x_cm", "plots/timing/time_remaining_s", "events"}


def biped(*argv: str, env: dict | None = None, timeout: float = 120.0, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *argv], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=cwd)


@pytest.fixture(scope="module")
def trial_recording(tmp_path_factory, private_config):
    """A 3 s learned-mode trial with a push at 2.2 s, recorded; and the same trial's result unrecorded."""
    folder = tmp_path_factory.mktemp("rec")
    path = folder / "trial.rrd"
    push = [PushSpec(1.5, 2.2)]
    recorded = run_trial("learned", duration=3.0, seed=2, pushes=push, config=private_config("rec1"),
                         run_dir=folder / "a", record=path)
    plain = run_trial("learned", duration=3.0, seed=2, pushes=push, config=private_config("rec2"), run_dir=folder / "b")
    return path, recorded, plain


def test_a_trial_recording_holds_the_robot_its_footsteps_the_push_and_the_time_series(trial_recording):
    path, recorded, plain = trial_recording
    assert recorded["recording"] == str(path)
    assert recorded["trajectory_hash"] == plain["trajectory_hash"], "recording changed what the stack did"
    entities = read_recording(path)
    assert ENTITIES <= set(entities), sorted(ENTITIES - set(entities))
    ticks, times, centres, quats = robot_frames(entities)
    span = times[-1] - times[0]
    assert 2.9 <= span <= 3.05, span  # the whole trial, ticks of 10 ms
    assert len(ticks) >= 295 and np.all(np.diff(ticks) >= 1) and recorded["recording_frames"] == len(ticks)
    assert centres.shape[1:] == (16, 3) and np.isfinite(centres).all()
    np.testing.assert_allclose(np.linalg.norm(quats, axis=2), 1.0, atol=1e-5)
    # the robot stands on the floor: its lowest box corner is within a few mm of z = 0 at the start
    assert -0.01 < centres[0, :, 2].min() < 0.1
    push = entities["world/push"]
    shown = [(t, r) for t, r in zip(push.ticks, push.rows) if r]
    assert len(shown) == 1 and shown[0][0] - ticks[0] in range(218, 223), shown
    assert shown[0][1]["Arrows3D:vectors"][0][0] == pytest.approx(0.15, abs=1e-6)  # 1.5 N s along +x, 0.1 m per N s
    events = [s for r in entities["events"].rows if r for s in r["TextLog:text"]]
    assert any(e.startswith("push 0: 1.50 N·s") for e in events), events
    steps = entities["plots/step_error/sagittal_cm"]
    assert len(steps.ticks) == recorded["estimated_steps"] >= 1
    info = entities["info"].static["TextDocument:text"][0]
    assert f"**code_version**: {recorded['code_version']}" in info and "**mode**: learned" in info
    assert f"**environment**: {environment_label(recorded['environment'])}" in info


def test_a_recorder_draws_every_tick_however_far_one_type_trails_the_other(tmp_path):
    """A loaded machine can run one subscription's callbacks seconds behind another's: here every GroundTruth
    of 600 ticks comes before the first SensorFrame. Every tick is drawn; the one whose SensorFrame never
    came is dropped and counted."""
    from interfaces import GroundTruth, SensorFrame
    from orchestrator.recording import close_stream, file_stream
    from orchestrator.recording.writer import Recorder

    def truth(k: int) -> GroundTruth:
        return GroundTruth(tick=k, t=0.01 * k, com=[0.0, 0.0, 0.3], com_vel=[0.0, 0.0, 0.0], trunk_pos=[0.0, 0.0, 0.35],
                           trunk_rpy=[0.0, 0.0, 0.0], left_foot=[0.0, 0.055, 0.04], right_foot=[0.0, -0.055, 0.04],
                           episode=1)

    def sensors(k: int) -> SensorFrame:
        return SensorFrame(tick=k, t=0.01 * k, episode=1, joint_pos=[0.0] * 12, joint_vel=[0.0] * 12,
                           imu_quat=[1.0, 0.0, 0.0, 0.0], imu_gyro=[0.0, 0.0, 0.0], imu_acc=[0.0, 0.0, 9.81])

    path, n, lost = tmp_path / "trailing.rrd", 600, 300
    stream = file_stream(path, recording_id="trailing")
    recorder = Recorder(stream)
    for k in range(n):
        recorder.add(truth(k))
    for k in range(n):
        if k != lost:
            recorder.add(sensors(k))
    close_stream(stream)
    assert (recorder.ticks, recorder.unpaired) == (n - 1, 1)
    ticks, *_ = robot_frames(read_recording(path))
    assert ticks.tolist() == [k for k in range(n) if k != lost]


def test_a_replay_has_the_expected_frames_and_size_and_the_robot_moves(trial_recording, tmp_path):
    path, *_ = trial_recording
    gif = render([path, path], tmp_path / "r.gif", fps=10, width=240)
    expected = len(np.arange(0.0, gif["plant_s"][1] + 1e-9, 0.1))
    assert gif["frames"] == expected and 29 <= expected <= 31
    with Image.open(gif["out"]) as im:
        assert im.size == (gif["width"], gif["height"]) == (480, 224) and im.n_frames == expected
        frames = []
        for k in (0, expected - 1):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=int))
    moved = np.abs(frames[0] - frames[1]).sum(axis=2) > 60
    assert moved[:, :240].mean() > 0.002, "the robot's pixels did not move"
    mp4 = render([path], tmp_path / "r.mp4", fps=10, width=240, start=1.0, end=2.0)
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(mp4["out"])
    meta = next(reader)
    assert tuple(meta["size"]) == (mp4["width"], mp4["height"]) == (240, 224)
    assert sum(1 for _ in reader) == mp4["frames"] == 11


def test_replay_errors_are_one_line(tmp_path, trial_recording):
    garbage = tmp_path / "g.rrd"
    garbage.write_bytes(b"not a recording")
    for argv, needle in ((["replay", str(tmp_path / "none.rrd"), "--out", str(tmp_path / "x.gif")], "no such file"),
                         (["replay", str(garbage), "--out", str(tmp_path / "x.gif")], "not a readable Rerun recording"),
                         (["replay", str(trial_recording[0]), "--out", str(tmp_path / "x.avi")], ".gif or .mp4")):
        r = biped(*argv)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr


def test_view_follows_a_running_stack_and_saves_it(bus, tmp_path):
    config, env, spawn = bus
    env = {**env, "BIPED_MODE": "analytic", "BIPED_TIMING": "realtime"}
    r = biped("up", "--robot", config.robot, "--timing", "realtime", env=env)
    assert r.returncode == 0, r.stderr
    try:
        out = tmp_path / "live.rrd"
        r = biped("view", "--robot", config.robot, "--save", str(out), "--duration", "3", env=env)
        assert r.returncode == 0, r.stderr + (tmp_path / config.robot / "plant.log").read_text()[-2000:]
        _serves_while_running_and_exits_after_its_duration(config.robot, env, duration=2.0)
        assert biped("walk", "--robot", config.robot, "--mode", "open_loop", env=env).returncode == 0
        assert biped("push", "--robot", config.robot, "6.0", env=env).returncode == 0
        time.sleep(1.5)  # the push fells the robot
    finally:
        biped("down", env=env)
    ticks, times, centres, _ = robot_frames(read_recording(out))
    assert len(ticks) >= 150 and 1.5 <= times[-1] - times[0] <= 3.1 and np.isfinite(centres).all()
    # the service logs say what each service did: start, the mode change, the push, the fall, the stop
    logs = {name: (tmp_path / config.robot / f"{name}.log").read_text() for name in ("plant", "motion", "analytic")}
    for name, text in logs.items():
        assert f"{name}: serving robot {config.robot} via {config.endpoints[0]}, realtime timing" in text, text
        assert f"{name}: stopping at tick" in text, text
    assert "motion: command open_loop 0,0,0 learning on" in logs["motion"]
    assert re.search(r"push \d+ applied at tick \d+: 6.00 N s", logs["plant"]), logs["plant"]
    assert "fall at tick" in logs["plant"], logs["plant"]


def test_view_of_a_robot_that_sends_nothing_says_so_in_one_line(bus, tmp_path):
    config, env, _ = bus
    r = biped("view", "--robot", "nobody", "--save", str(tmp_path / "x.rrd"), "--wait", "1", env=env)
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert (f"robot nobody sent nothing in 1 s (is its plant running on {config.endpoints[0]}? "
            "alive there: none of its services)") in r.stderr, r.stderr


def _serves_while_running_and_exits_after_its_duration(robot: str, env: dict, duration: float) -> None:
    """`biped view --serve PORT --duration S` accepts TCP connections on PORT while it runs, records for S s (by its
    own clock, closing included: at most SERVE_CLOSE_S more), and exits with code 0 at most SERVE_EXIT_S after S s
    from when it first accepted one (a server that kept the process alive would not)."""
    port = free_port()
    served = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "view", "--robot", robot, "--serve", str(port),
                               "--duration", str(duration)], env=env, cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while served.poll() is None and time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.05)
        listening = time.monotonic()
        assert served.poll() is None, f"view --serve ended before it listened on {port}: {served.stderr.read()}"
        assert time.monotonic() < deadline, f"view --serve did not listen on {port} in 30 s"
        stdout, stderr = served.communicate(timeout=duration + 30.0)
    finally:
        served.kill()
    exit_s = time.monotonic() - listening
    assert served.returncode == 0, stderr
    assert f"rerun --connect rerun+http://127.0.0.1:{port}/proxy" in stderr, stderr
    summary = json.loads(stdout)
    assert summary["frames"] > 0 and duration <= summary["wall_s"] <= duration + SERVE_CLOSE_S, stdout
    assert exit_s <= duration + SERVE_EXIT_S, f"exited {exit_s:.1f} s after it listened, for --duration {duration}"


def test_view_errors_are_one_line(tmp_path):
    env = {**os.environ, "BIPED_ZENOH_CONNECT": "tcp/127.0.0.1:1"}
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    for argv, needle in ((["view", "--save", str(tmp_path / "v.rrd")], "no router on tcp/127.0.0.1:1"),
                         (["view"], "no display"),
                         (["view", "--save", str(tmp_path / "v.rrd"), "--duration", "0"], "--duration")):
        r = biped(*argv, env=env)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, (argv, r.stderr)


def test_a_campaign_records_the_chosen_pushes(tiny_campaign, tmp_path):
    file = tiny_campaign(modes=["analytic"], push={"count": 2})
    out = tmp_path / "out"
    started = time.monotonic()
    r = biped("campaign", "run", str(file), "--out", str(out), "--record", "1", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"recordings: {out / 'recordings' / 'analytic-r0-p1.rrd'}" in r.stdout, r.stdout
    assert sorted(p.name for p in (out / "recordings").iterdir()) == ["analytic-r0-p1.rrd"]
    entities = read_recording(out / "recordings" / "analytic-r0-p1.rrd")
    pushes = [(t, row) for t, row in zip(entities["world/push"].ticks, entities["world/push"].rows) if row]
    assert len(pushes) == 1 and pushes[0][1]["Arrows3D:labels"] == ["5.00 N·s"]  # push 1 of values [0.5, 5.0]
    ticks, *_ = robot_frames(entities)
    push_tick = pushes[0][0]
    assert ticks[0] <= push_tick - 150 and ticks[-1] <= push_tick + 250, (ticks[0], push_tick, ticks[-1])
    info = entities["info"].static["TextDocument:text"][0]
    assert "**push**: 1" in info and "**campaign**: t" in info
    print(f"\ncampaign with a recorded push: {time.monotonic() - started:.1f} s")
    bad = biped("campaign", "run", str(file), "--out", str(tmp_path / "o2"), "--record", "2")
    assert bad.returncode == 2 and "beyond the file's 2 pushes" in bad.stderr
    bad = biped("campaign", "run", str(file), "--out", str(tmp_path / "o3"), "--record", "0", "--in-process")
    assert bad.returncode == 2 and "not with --in-process" in bad.stderr
