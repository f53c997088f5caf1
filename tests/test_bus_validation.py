"""A running stack (real router, real service processes on 127.0.0.1) fed messages that decode but make no
sense: each is counted per key and reason in the consumer's health, never reaches a core, and the robot
walks on. Also: a forged tick cannot stall the lockstep, a stall is reported, a push is acknowledged."""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import signal
import subprocess
import sys
import time

import msgpack
import msgspec
import pytest
import zenoh

from interfaces import (DecodeError, GroundTruth, JointTargets, Push, PushApplied, SensorFrame, WalkCommand, decode, encode,
                        keys, mode_services)
from model.robot import joint_limits
from orchestrator.stack import BusClient, LocalStack

pytestmark = pytest.mark.integration


class Probe:
    """A client on the stack's bus: puts raw payloads, keeps the latest ground truth, targets and acks."""

    def __init__(self, config) -> None:
        self.robot = config.robot
        self.session = zenoh.open(config.zenoh_config("client"))
        self.admin = BusClient(config)
        self.truth: GroundTruth | None = None
        self.frame: SensorFrame | None = None
        self.targets: list[JointTargets] = []
        self.acks: queue.Queue[PushApplied] = queue.Queue()
        self.own_rejected = 0  # the probe hears its own nonsense too: counted, not kept
        self._subs = [self._listen(keys.truth, GroundTruth, lambda m: setattr(self, "truth", m)),
                      self._listen(keys.sensors, SensorFrame, lambda m: setattr(self, "frame", m)),
                      self._listen(keys.joint_targets, JointTargets, self.targets.append),
                      self._listen(keys.push_applied, PushApplied, self.acks.put)]

    def _listen(self, key, msg_type, keep):
        def on_sample(sample) -> None:
            try:
                keep(decode(sample.payload.to_bytes(), msg_type))
            except DecodeError:
                self.own_rejected += 1

        return self.session.declare_subscriber(key(self.robot), on_sample)

    def put(self, key: str, payload: bytes | dict) -> None:
        self.session.put(key, payload if isinstance(payload, bytes) else msgpack.packb(payload))

    def tick(self) -> int:
        return self.truth.tick if self.truth is not None else -1

    def ticks_advance(self, n: int, timeout: float = 20.0) -> bool:
        start, deadline = self.tick(), time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.tick() >= start + n:
                return True
            time.sleep(0.05)
        return False

    def rejected(self, service: str, key: str, reason: str, expected: int = 1, timeout: float = 10.0) -> int:
        """The count of ``reason`` on ``key`` in ``service``'s health once it has reached ``expected`` (the
        messages may be handled after the first health answer), or the last count at the timeout."""
        deadline, count = time.monotonic() + timeout, 0
        while time.monotonic() < deadline:
            h = self.admin.health(self.robot, service)
            count = h.rejected.get(key, {}).get(reason, 0) if h is not None else count
            if count >= expected:
                return count
            time.sleep(0.1)
        return count

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.admin.close()
        self.session.close()


@contextlib.contextmanager
def walking_analytic_stack(config, run_dir):
    """(stack, probe): an analytic stack that steps, and a probe on its bus; stopped at the end."""
    stack = LocalStack(config, mode_services("analytic"), run_dir)
    stack.start()
    probe = Probe(config)
    probe.put(keys.command(config.robot), encode(WalkCommand(tick=0, t=0.0, mode="analytic")))
    try:
        assert probe.ticks_advance(50), "the stack does not step"
        yield stack, probe
    finally:
        probe.close()
        stack.stop()


@pytest.fixture(scope="module")
def shared_stack(tmp_path_factory, private_config):
    """One walking stack for the tests below (the tests of this module that run without it come first: a
    lockstep stack steps at full speed till the module ends). What each test feeds it is counted under keys
    and reasons of its own, so each test's counts are its own; the last one freezes and thaws a service."""
    with walking_analytic_stack(private_config("val"), tmp_path_factory.mktemp("val")) as stack_probe:
        yield stack_probe


@pytest.fixture
def analytic_stack(shared_stack):
    stack, probe = shared_stack
    assert all(proc.poll() is None for proc in stack.processes.values()), "a service of the shared stack died"
    assert probe.ticks_advance(10), "the shared stack does not step"
    return shared_stack


def test_an_invalid_output_is_not_published(bus):
    """A core that computes NaN: its service does not publish it, and counts it."""
    from interfaces import LearnedOffsets
    from services.runtime import Service

    config = bus[0]
    key = keys.offsets(config.robot)
    got: queue.Queue[bytes] = queue.Queue()
    svc = Service("learning", config=config)
    listener = zenoh.open(config.zenoh_config("client"))
    sub = listener.declare_subscriber(key, lambda s: got.put(s.payload.to_bytes()))
    try:
        pub = svc.publisher(key)
        time.sleep(0.5)  # the route is up
        assert not pub.put(LearnedOffsets(tick=1, t=0.01, d_step=[math.nan, 0.0]))
        assert not pub.put(LearnedOffsets(tick=1, t=0.01, d_step=[0.0, 0.0], d_time=5.0))  # beyond +-2 s
        assert pub.put(LearnedOffsets(tick=2, t=0.02, d_step=[0.01, 0.0]))
        assert decode(got.get(timeout=5), LearnedOffsets).tick == 2
        assert got.empty()
        health = svc.health()
        assert health.rejected_out == {key: 2} and health.msgs_out == {key: 1}
    finally:
        sub.undeclare()
        listener.close()
        svc.close()


def nan_everywhere(msg) -> dict:
    """The message as a map with every float replaced by NaN."""
    def nanify(v):
        if isinstance(v, float):
            return math.nan
        return [nanify(x) for x in v] if isinstance(v, list) else v

    return {k: nanify(v) for k, v in msgspec.to_builtins(msg).items()}


def test_nonsense_is_rejected_per_key_and_reason_and_the_robot_walks_on(analytic_stack):
    stack, p = analytic_stack
    r = p.robot
    n_targets = len(p.targets)
    # NaN in every float the controllers consume, and a step size far beyond the legs' reach
    p.put(keys.command(r), {"tick": 0, "t": 0.0, "mode": "analytic", "step_size": [math.nan, 0.0, 0.0]})
    p.put(keys.command(r), {"tick": 0, "t": 0.0, "mode": "analytic", "step_size": [1e9, 0.0, 0.0]})
    state = {"tick": p.tick(), "t": 0.0, "pitch": math.nan, "roll": 0.0, "pitch_rate": 0.0, "roll_rate": 0.0,
             "support": "left", "com": [0.0, 0.0, 0.4], "com_vel": [0.0, 0.0, 0.0], "swing_foot": [0.0, 0.1, 0.0],
             "time_in_step": 0.1, "step_index": 1}
    p.put(keys.state(r), state)
    p.put(keys.sensors(r), nan_everywhere(p.frame))
    # targets: NaN and 1e6 (out of the message's range), and within +-pi but past a URDF limit
    lim = joint_limits()
    beyond = [float(lim["upper"][0]) + 0.2] + [0.0] * 11
    p.put(keys.joint_targets(r), {"tick": p.tick(), "t": 0.0, "positions": [math.nan] * 12})
    p.put(keys.joint_targets(r), {"tick": p.tick(), "t": 0.0, "positions": [1e6] * 12})
    p.put(keys.joint_targets(r), encode(JointTargets(tick=p.tick() + 1, t=0.0, positions=beyond)))

    for service in ("estimation", "analytic", "motion"):
        assert p.rejected(service, keys.command(r), "range:$.step_size[0]", expected=2) == 2, service
    assert p.rejected("analytic", keys.state(r), "range:$.pitch") == 1
    assert p.rejected("estimation", keys.sensors(r), "range:$.t") == 1  # the first field that is NaN
    assert p.rejected("motion", keys.sensors(r), "range:$.t") == 1
    assert p.rejected("plant", keys.joint_targets(r), "range:$.positions[0]", expected=2) == 2
    assert p.rejected("plant", keys.joint_targets(r), "joint_limit") == 1
    # nothing of it reached a core: every target since is finite, and the robot still walks upright
    assert p.ticks_advance(200)
    assert len(p.targets) > n_targets + 100
    assert all(math.isfinite(q) for t in p.targets for q in t.positions)
    assert math.hypot(*p.truth.trunk_rpy[:2]) < 0.3
    assert all(proc.poll() is None for proc in stack.processes.values())


def test_one_forged_future_tick_cannot_stall_the_lockstep(analytic_stack):
    """The attack: one valid-looking SensorFrame 50 ticks ahead. It used to become every join's latest tick
    (0 ticks in 9 s afterwards); now each consumer refuses it and the stack steps on."""
    _, p = analytic_stack
    forged = msgspec.structs.replace(p.frame, tick=p.frame.tick + 50, t=p.frame.t + 0.5)
    forged_targets = JointTargets(tick=p.tick() + 50, t=0.0, positions=[0.0] * 12)
    p.put(keys.sensors(p.robot), encode(forged))
    p.put(keys.joint_targets(p.robot), encode(forged_targets))
    assert p.ticks_advance(300), "the lockstep stalled"
    assert p.rejected("estimation", keys.sensors(p.robot), "tick_ahead") == 1
    assert p.rejected("motion", keys.sensors(p.robot), "tick_ahead") == 1
    assert p.rejected("plant", keys.joint_targets(p.robot), "tick_ahead") == 1


def test_a_push_is_acknowledged_and_a_push_above_the_limit_refused(analytic_stack):
    _, p = analytic_stack
    r = p.robot
    at = p.tick() + 100
    p.put(keys.push(r), encode(Push(tick=at, t=0.0, push_id=7, impulse=30.0)))  # SimConfig.max_push_impulse 20
    p.put(keys.push(r), encode(Push(tick=at, t=0.0, push_id=8, impulse=0.5, direction=[0.0, 2.0])))
    p.put(keys.push(r), {"tick": at, "t": 0.0, "impulse": 1.0, "direction": [math.inf, 0.0]})
    ack = p.acks.get(timeout=20)
    assert (ack.push_id, ack.tick, ack.impulse, ack.direction, ack.duration) == (8, at, 0.5, [0.0, 1.0], 0.1)
    assert p.rejected("plant", keys.push(r), "push_limit") == 1
    assert p.rejected("plant", keys.push(r), "range:$.direction[0]") == 1
    assert p.ticks_advance(100) and p.acks.empty()  # the refused ones never applied
    # a push scheduled absurdly far ahead is refused, not queued for ever
    p.put(keys.push(r), encode(Push(tick=p.tick() + 10**9, t=0.0, push_id=9, impulse=1.0)))
    assert p.rejected("plant", keys.push(r), "tick_ahead") == 1


def test_a_stalled_stack_is_reported_within_seconds(analytic_stack):
    stack, p = analytic_stack
    os.kill(stack.processes["motion"].pid, signal.SIGSTOP)  # frozen, not dead: liveliness may not tell
    try:
        env = {**os.environ, "BIPED_ZENOH_CONNECT": stack.config.endpoints[0], "BIPED_ROBOT": p.robot}
        t0 = time.monotonic()
        while True:
            out = subprocess.run([sys.executable, "-m", "orchestrator.cli", "status", "--json"], env=env,
                                 capture_output=True, text=True, timeout=30)
            status = json.loads(out.stdout)
            if "plant" in status["stalled"]:
                break
            assert time.monotonic() - t0 < 10.0, f"no stall reported: {status['stalled']}"
        assert status["health"]["plant"]["since_last_tick_s"] > 2.0
        text = subprocess.run([sys.executable, "-m", "orchestrator.cli", "status"], env=env, capture_output=True,
                              text=True, timeout=30).stdout
        assert "stalled" in text and "no tick handled for" in text
    finally:
        os.kill(stack.processes["motion"].pid, signal.SIGCONT)
