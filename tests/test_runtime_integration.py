"""The service runtime with a real router and real service processes on 127.0.0.1."""

from __future__ import annotations

import os
import queue
import random
import re
import signal
import threading
import time

import msgpack
import msgspec
import pytest
import zenoh

from interfaces import DecodeError, InvalidMessage, SensorFrame, StateEstimate, WalkCommand, decode, encode, keys
from orchestrator.link import RobotLink
from orchestrator.stack import BusClient
from services.runtime import Service

pytestmark = pytest.mark.integration

J = [0.0] * 12


def frame(k: int) -> SensorFrame:
    return SensorFrame(tick=k, t=k * 0.01, episode=0, joint_pos=J, joint_vel=J, imu_quat=[1.0, 0, 0, 0],
                       imu_gyro=[0.0] * 3, imu_acc=[0.0, 0.0, 9.81])


def start_relays(config, spawn, names_keys):
    procs = [spawn("-m", "bench.relay", "--name", n, "--in", a, "--out", b) for n, a, b in names_keys]
    admin = BusClient(config)
    assert not admin.wait_alive(config.robot, [n for n, _, _ in names_keys], timeout=30)
    return procs, admin


class Plant:
    """The test plays the plant: publish tick k, wait for tick k to come back."""

    def __init__(self, config, key_out, key_back):
        self.svc = Service("plant", config=config)
        self.pub = self.svc.publisher(key_out)
        self.back = threading.Event()
        self.ticks: list[int] = []
        self.svc.on_tick({"back": (key_back, SensorFrame)}, self._on_back, trigger="back")
        self.thread = threading.Thread(target=self.svc.run, kwargs={"install_signals": False}, daemon=True)
        self.thread.start()

    def _on_back(self, tick, msgs):
        self.ticks.append(tick)
        self.back.set()

    def exchange(self, first: int, n: int, timeout: float = 5.0) -> None:
        for k in range(first, first + n):
            self.back.clear()
            self.pub.put(frame(k))
            assert self.back.wait(timeout), f"tick {k} did not come back"
            assert self.ticks[-1] == k

    def close(self):
        self.svc.stop()
        self.thread.join(timeout=5)


def test_lockstep_survives_1100_malformed_messages(bus):
    config, env, spawn = bus
    k_in, k_mid, k_out = "biped/rt/plant/sensors", "biped/rt/estimation/state", "biped/rt/motion/joint_targets"
    procs, admin = start_relays(config, spawn, [("estimation", k_in, k_mid), ("motion", k_mid, k_out)])
    plant = Plant(config, k_in, k_out)
    try:
        plant.exchange(0, 50)
        rng = random.Random(1)
        for _ in range(1000):
            plant.svc.session.put(k_in, bytes(rng.randrange(256) for _ in range(rng.randint(0, 300))))
        wrong = encode(WalkCommand(tick=1, t=0.0, mode="analytic"))
        for _ in range(100):
            plant.svc.session.put(k_in, wrong)
        deadline = time.monotonic() + 10
        while True:
            health = admin.health(config.robot, "estimation")
            if health and health.decode_errors.get(k_in, 0) >= 1100 or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        assert health is not None and health.decode_errors == {k_in: 1100}
        assert all(p.poll() is None for p in procs), "a service crashed"
        plant.exchange(50, 50)
        health = admin.health(config.robot, "estimation")
        assert health.msgs_out[k_mid] == 100 and health.handler_calls == 100
        assert health.handler_p99_ms > 0
    finally:
        plant.close()
        admin.close()


MSGPACK_MAP_HEADERS = frozenset(range(0x80, 0x90)) | {0xDE, 0xDF}
MISSING = object()


def random_frame(rng: random.Random, tick: int) -> SensorFrame:
    """A valid SensorFrame with arbitrary values within its bounds, so a received frame identifies what was sent."""
    def v(n: int, bound: float) -> list[float]:
        return [rng.uniform(-bound, bound) for _ in range(n)]

    q = v(4, 1.0)
    norm = sum(x * x for x in q) ** 0.5
    return SensorFrame(tick=tick, t=tick * 0.01, episode=rng.randrange(1000), joint_pos=v(12, 3.0),
                       joint_vel=v(12, 200.0), imu_quat=[x / norm for x in q], imu_gyro=v(3, 100.0),
                       imu_acc=v(3, 1000.0))


def malformed_payloads(rng: random.Random, n: int) -> list[bytes]:
    """``n`` payloads that are not a SensorFrame, each malformed by construction (kinds in turn)."""
    def garbage() -> bytes:  # anything but a MessagePack map at the top level
        first = rng.choice([b for b in range(256) if b not in MSGPACK_MAP_HEADERS])
        return bytes([first, *(rng.randrange(256) for _ in range(rng.randint(0, 300)))])

    def truncated() -> bytes:  # a strict prefix of a valid frame (the map announces more entries)
        data = encode(random_frame(rng, 0))
        return data[:rng.randrange(len(data))]

    def trailing() -> bytes:  # a valid frame followed by more bytes
        return encode(random_frame(rng, 0)) + bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))

    def bad_field() -> bytes:  # well-formed MessagePack, one field invalid or missing
        d = msgspec.to_builtins(random_frame(rng, 0))
        name, value = rng.choice([("tick", -1), ("tick", "3"), ("tick", 1.5), ("episode", -2), ("t", "now"),
                                  ("joint_pos", [0.0] * 11), ("joint_vel", [0.0] * 13), ("imu_quat", "wxyz"),
                                  ("imu_gyro", [0.0, None, 0.0]), ("imu_acc", [True, False, True]),
                                  ("schema", 99), ("imu_acc", MISSING)])
        if value is MISSING:
            del d[name]
        else:
            d[name] = value
        return msgpack.packb(d)

    def renamed_key() -> bytes:  # a required field's name corrupted: the field is missing
        data = bytearray(encode(random_frame(rng, 0)))
        name = rng.choice([k for k in SensorFrame.__struct_fields__ if k != "schema"]).encode()
        i = data.index(bytes([0xA0 | len(name)]) + name) + 1
        data[i] = ord("X")  # no field name starts with 'X'
        return bytes(data)

    def other_type() -> bytes:  # a valid message of another type on this key
        return rng.choice([encode(WalkCommand(tick=1, t=0.01, mode="analytic")),
                           encode(StateEstimate(tick=1, t=0.01, pitch=0, roll=0, pitch_rate=0, roll_rate=0,
                                                support="left", com=[0, 0, 0.4], com_vel=[0, 0, 0],
                                                swing_foot=[0, 0.1, 0], time_in_step=0, step_index=0))])

    kinds = [garbage, truncated, trailing, bad_field, renamed_key, other_type, lambda: b""]
    return [kinds[i % len(kinds)]() for i in range(n)]


def health_when(admin: BusClient, robot: str, service: str, condition, timeout: float = 10.0):
    """The first health of ``service`` that meets ``condition``, else the last one answered (None if none)
    after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        health = admin.health(robot, service)
        if health is not None and condition(health) or time.monotonic() > deadline:
            return health
        time.sleep(0.02)


def test_service_drops_and_counts_malformed_payloads(bus):
    """A real service on the router: garbage interleaved with valid frames on its subscribed key.

    The handler sees exactly the valid frames, typed, equal and in order; the service's health
    counts every malformed payload as a decode error on that key; the service stays alive and
    keeps handling valid frames."""
    config = bus[0]
    key, n_bad, n_valid = keys.sensors(config.robot), 700, 70
    rng = random.Random(7)
    bad = malformed_payloads(rng, n_bad)
    bad_errors = []
    for payload in bad:  # precondition: each one is malformed (by construction; checked against the codec)
        with pytest.raises(DecodeError) as err:
            decode(payload, SensorFrame)
        bad_errors.append(err.value)
    valid = [random_frame(rng, k) for k in range(1, n_valid + 1)]
    sequence = [(None, p) for p in bad] + [(m, encode(m)) for m in valid[:-1]]
    rng.shuffle(sequence)
    assert sum(m is not None for m, _ in sequence[:n_bad // 2]) > n_valid // 4  # valid frames amid the garbage
    sequence.append((valid[-1], encode(valid[-1])))  # the last one: once handled, everything before was decoded

    received: list = []
    cond = threading.Condition()

    def handler(msg) -> None:
        with cond:
            received.append(msg)
            cond.notify_all()

    def wait_received(n: int, timeout: float = 10.0) -> None:
        with cond:
            assert cond.wait_for(lambda: len(received) >= n, timeout), f"{len(received)} of {n} frames handled"

    def health_after(calls: int):
        """Health once the dispatcher has finished ``calls`` handler calls (counted just after each returns)."""
        return health_when(admin, config.robot, "estimation", lambda h: h.handler_calls >= calls)

    svc = Service("estimation", config=config)
    svc.on(key, SensorFrame, handler)
    thread = threading.Thread(target=svc.run, kwargs={"install_signals": False}, daemon=True)
    thread.start()
    admin = BusClient(config)
    try:
        assert not admin.wait_alive(config.robot, ["estimation"], timeout=30)
        pub = admin.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        first = random_frame(rng, 0)
        pub.put(encode(first))  # the route is up before the garbage
        wait_received(1)

        for _, payload in sequence:
            pub.put(payload)
        wait_received(1 + n_valid)

        # (a) exactly the valid frames reached the handler: typed, equal, in order, nothing malformed
        assert all(type(m) is SensorFrame for m in received)
        assert received == [first, *[m for m, _ in sequence if m is not None]]
        # (b) the health queryable counts every bad payload, and nothing else: a malformed one as a decode
        # error, a well-formed one out of range (a negative tick or episode) as rejected, naming the field
        health = health_after(1 + n_valid)
        assert health is not None
        out_of_range = sum(isinstance(exc, InvalidMessage) for exc in bad_errors)
        assert 0 < out_of_range < n_bad
        assert health.decode_errors == {key: n_bad - out_of_range}
        assert sum(health.rejected[key].values()) == out_of_range
        assert set(health.rejected[key]) <= {"range:$.tick", "range:$.episode"}
        assert health.msgs_in == {key: 1 + n_bad + n_valid}
        assert health.handler_calls == 1 + n_valid and health.handler_errors == 0
        # (c) still alive and still handling valid frames after the garbage
        assert thread.is_alive() and "estimation" in admin.alive(config.robot)
        after = random_frame(rng, n_valid + 1)
        pub.put(encode(after))
        wait_received(2 + n_valid)
        assert received[-1] == after
        health = health_after(2 + n_valid)
        assert health.decode_errors == {key: n_bad - out_of_range} and health.handler_calls == 2 + n_valid
    finally:
        svc.stop()
        thread.join(timeout=5)
        admin.close()
    assert not thread.is_alive()


def overdue_gets(q, gets: int, timeout: float = 2e-6, overdue_s: float = 0.02, stop_at_first: bool = False) -> int:
    """Timed gets on the empty queue ``q`` (half of them right after a put and get have left SimpleQueue's lock
    free) that had not returned ``overdue_s`` s after they began; a helper thread's put then frees each one."""
    began: list[float | None] = [None]
    done, overdue = threading.Event(), [0]

    def rescuer() -> None:
        while not done.is_set():
            time.sleep(0.005)
            started = began[0]
            if started is not None and time.perf_counter() - started > overdue_s:
                overdue[0] += 1
                q.put("rescue")
                while began[0] is started:
                    time.sleep(0.001)

    def timed_get(seconds: float) -> None:
        began[0] = time.perf_counter()
        try:
            q.get(timeout=seconds)
        except queue.Empty:
            pass
        began[0] = None

    helper = threading.Thread(target=rescuer, daemon=True)
    helper.start()
    for _ in range(gets // 2):
        q.put(1)
        q.get()
        timed_get(1e-5)
        q.put(1)
        q.get()
        timed_get(timeout)
        while not q.empty():
            q.get_nowait()  # a rescue that came late
        if stop_at_first and overdue[0]:
            break
    done.set()
    helper.join()
    return overdue[0]


def test_the_dispatcher_and_the_orchestrator_wait_no_longer_than_their_timeout(bus):
    """The realtime plant stalled for good at tick 43 (CI): its dispatcher's queue.SimpleQueue.get(timeout) had
    not returned, as CPython's can block past its timeout until a later put, and a plant waiting for its own
    timer gets none. The dispatcher's queue and the orchestrator's event queue return within their timeouts
    every time; SimpleQueue, under the same gets, does not."""
    config = bus[0]
    svc, admin = Service("estimation", config=config), BusClient(config)
    link = RobotLink(admin.session, config.robot)
    try:
        assert overdue_gets(svc._queue, 40_000) == 0
        assert overdue_gets(link.events, 40_000) == 0
    finally:
        link.close()
        svc.close()
        admin.close()
    assert overdue_gets(queue.SimpleQueue(), 400_000, stop_at_first=True) >= 1  # what the two do not use


def test_a_stuck_dispatcher_is_reported_with_where_it_is_stuck(bus, monkeypatch, caplog):
    """A timer that blocks (here on an event, with the GIL free) past STUCK_AFTER_S: health names the line it
    is stuck at and the log holds its stack, once; when it returns, the report is withdrawn."""
    import services.runtime.service as service_module

    monkeypatch.setattr(service_module, "STUCK_AFTER_S", 1.0)
    config = bus[0]
    release, entered = threading.Event(), threading.Event()

    def blocking_timer() -> None:
        if not entered.is_set():
            entered.set()
            release.wait(30)

    svc = Service("estimation", config=config)
    svc.every(0.05, blocking_timer)
    thread = threading.Thread(target=svc.run, kwargs={"install_signals": False}, daemon=True)
    admin = BusClient(config)

    def info_after(condition) -> dict:
        health = health_when(admin, config.robot, "estimation", lambda h: condition(h.info))
        return {} if health is None else health.info

    caplog.set_level("WARNING", logger="biped.runtime")
    thread.start()
    try:
        assert not admin.wait_alive(config.robot, ["estimation"], timeout=30)
        assert entered.wait(10)
        info = info_after(lambda i: "stuck_in" in i)
        assert re.fullmatch(r".*threading\.py:\d+ wait", info.get("stuck_in", "")), info  # the innermost frame
        time.sleep(2.5)  # the watchdog looks every second: still one report of this stuck pass
        stuck = [r for r in caplog.records if "dispatcher stuck" in r.getMessage()]
        assert len(stuck) == 1 and "in blocking_timer" in stuck[0].getMessage()
        release.set()
        assert "stuck_in" not in info_after(lambda i: "stuck_in" not in i)
        assert any("dispatcher moved on" in r.getMessage() for r in caplog.records)
        assert thread.is_alive() and svc.handler_errors == 0
    finally:
        release.set()
        svc.stop()
        thread.join(timeout=5)
        admin.close()


def test_sigkilled_service_reported_gone_within_1s(bus):
    config, env, spawn = bus
    (relay,), admin = start_relays(config, spawn, [("estimation", "biped/rt/a", "biped/rt/b")])
    try:
        assert "estimation" in admin.alive(config.robot)
        t0 = time.monotonic()
        os.kill(relay.pid, signal.SIGKILL)
        while "estimation" in admin.alive(config.robot, timeout=0.5):
            assert time.monotonic() - t0 < 1.0, "still reported alive after 1 s"
            time.sleep(0.02)
        assert time.monotonic() - t0 < 1.0
    finally:
        admin.close()


def test_sigterm_shuts_down_cleanly_within_1s(bus):
    config, env, spawn = bus
    (relay,), admin = start_relays(config, spawn, [("estimation", "biped/rt/a", "biped/rt/b")])
    try:
        t0 = time.monotonic()
        relay.send_signal(signal.SIGTERM)
        relay.wait(timeout=5)
        assert time.monotonic() - t0 < 1.0 and relay.returncode == 0
        assert "estimation" not in admin.alive(config.robot)
    finally:
        admin.close()


def test_biped_up_status_down(tmp_path, private_config):
    import json
    import subprocess
    import sys

    config = private_config("cli")
    env = {**os.environ, "BIPED_ZENOH_CONNECT": config.endpoints[0], "BIPED_ROBOT": "cli",
           "BIPED_RUN_DIR": str(tmp_path)}

    def biped(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], env=env, capture_output=True,
                              text=True, timeout=90)

    try:
        up = biped("up", "--services", "motion")
        assert up.returncode == 0, up.stderr
        status = json.loads(biped("status", "--json").stdout)
        assert status["alive"] == ["motion"] and status["health"]["motion"]["service"] == "motion"
        assert "motion" in biped("status").stdout
        down = biped("down")
        assert down.returncode == 0 and "cli/motion" in down.stdout and "router" in down.stdout
        assert not (tmp_path / "cli" / "motion.pid").exists()
    finally:
        biped("down")
