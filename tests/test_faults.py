"""Faults of real processes on 127.0.0.1: each is seen within 2 s and named, and nothing is left running.

Every test starts its own router on a free port (conftest.private_config), bounds every wait, and kills
what it started (by pid) whatever happens. Detection times are printed (``pytest -s`` shows them).
"""

from __future__ import annotations

import json
import re
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from conftest import seconds_until, wait_until
from interfaces import GroundTruth, decode, keys, mode_services
from orchestrator.link import Liveliness
from orchestrator.stack import LocalStack, endpoint_reachable, proc_state, process_exited, stop_pid_file
from services.runtime.config import RuntimeConfig

pytestmark = pytest.mark.integration
DETECT_S = 2.0  # the bound on every detection, s


# ------------------------------------------------------------------ helpers
def children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (/proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def running(pid: int) -> bool:
    return not process_exited(pid)


def on_endpoint(endpoint: str) -> list[int]:
    """Live processes whose environment names ``endpoint`` (the stacks of one test: its router's port)."""
    me, out = os.getpid(), []
    needle = f"BIPED_ZENOH_CONNECT={endpoint}".encode()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != me:
            try:
                if needle in (entry / "environ").read_bytes().split(b"\0") and running(int(entry.name)):
                    out.append(int(entry.name))
            except OSError:
                pass
    return out


def kill_all(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


class Endpoint(str):
    """A free 127.0.0.1 endpoint for a test's own router (the ``endpoint`` fixture); ``watch(proc)`` registers a
    process the test starts."""

    procs: list[subprocess.Popen]

    def watch(self, proc: subprocess.Popen) -> subprocess.Popen:
        self.procs.append(proc)
        return proc

    def reap(self) -> None:
        """Kill what the test left running: its watched processes, then anything else on its endpoint."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=10)
        kill_all(on_endpoint(self))


@pytest.fixture
def endpoint(private_config):
    """An Endpoint; whatever of the test still runs is killed at the end, whatever happened."""
    e = Endpoint(private_config("unused").endpoints[0])
    e.procs = []
    yield e
    e.reap()


@pytest.fixture
def stack_of(tmp_path, private_config):
    """Factory: a started, leashed LocalStack of a mode on its own router; stopped (and anything left of it
    killed) at the end."""
    stacks: list[LocalStack] = []

    def make(mode: str, robot: str = "f0") -> LocalStack:
        config = private_config(robot)
        stack = LocalStack(config, mode_services(mode), tmp_path, {"BIPED_LEARNING_DIR": str(tmp_path / "models")},
                           leash=True)
        stacks.append(stack)
        stack.start()
        return stack

    yield make
    for stack in stacks:
        endpoint = stack.config.endpoints[0]
        for proc in stack.processes.values():
            if proc_state(proc.pid) in ("T", "t"):
                os.kill(proc.pid, signal.SIGCONT)
        stack.stop()
        kill_all(on_endpoint(endpoint))


# ------------------------------------------------------------------ 1: the learning worker
def test_kill9_of_the_learning_worker_withdraws_the_learning_service_within_2s(stack_of):
    """The learning service notices its update worker's death, names it in its log, withdraws its liveliness
    token and exits non-zero: the orchestrator sees `learning` die (instead of a learner frozen silently)."""
    stack = stack_of("learned")
    learning = stack.processes["learning"]
    workers = [c for c in children(learning.pid) if "spawn_main" in cmdline(c)]
    assert len(workers) == 1, [cmdline(c) for c in children(learning.pid)]
    session = zenoh.open(stack.config.zenoh_config("client"))
    live = Liveliness(session, stack.config.robot)
    try:
        assert wait_until(lambda: "learning" in live.alive, 5.0)
        t0 = time.monotonic()
        os.kill(workers[0], signal.SIGKILL)
        gone = seconds_until(lambda: live.lost == "learning", 5.0)
        print(f"\nlearning worker kill -9 -> learning liveliness gone after {gone} s")
        assert gone is not None and gone <= DETECT_S, gone
        assert wait_until(lambda: learning.poll() is not None, 3.0)
        assert learning.returncode == 1
        failure = stack.failure(live.lost)
        print(f"stack.failure: {failure}  ({time.monotonic() - t0:.2f} s after the kill)")
        assert f"update worker (pid {workers[0]}) died (exit -9)" in failure and "service learning" in failure
        log = (stack.run_dir / stack.config.robot / "learning.log").read_text()
        assert f"learning update worker (pid {workers[0]}) died (exit -9)" in log
        assert live.alive == set(stack.services) - {"learning"}  # the others are unaffected
    finally:
        live.close()
        session.close()


# ------------------------------------------------------------------ 2: any dead or frozen process
@pytest.mark.parametrize("sig, expect", [(signal.SIGKILL, "died (pid {pid}, exit -9)"),
                                         (signal.SIGSTOP, "stopped responding (pid {pid}")])
def test_a_dead_or_stopped_service_is_named_within_2s(stack_of, sig, expect):
    """LocalStack.failure (what ServiceBackend and `biped trial` check every 0.1 s of silence) names a
    service killed (its exit code via poll) or frozen (SIGSTOP: /proc state T; the 1 s lease drops its
    liveliness too) within 2 s."""
    stack = stack_of("analytic")
    session = zenoh.open(stack.config.zenoh_config("client"))
    live = Liveliness(session, stack.config.robot)
    try:
        assert wait_until(lambda: live.alive == set(stack.services), 5.0)
        assert stack.failure(live.lost) is None
        pid = stack.processes["motion"].pid
        os.kill(pid, sig)
        seen = seconds_until(lambda: stack.failure(live.lost) is not None, 5.0)
        message = stack.failure(live.lost)
        print(f"\n{sig.name} of motion -> seen after {seen} s: {message}")
        assert seen is not None and seen <= DETECT_S
        assert message.startswith(f"service motion of {stack.config.robot} ") and expect.format(pid=pid) in message
        if sig == signal.SIGSTOP:  # the lease alone also drops a frozen process within 2 s
            lease = seconds_until(lambda: live.lost == "motion", 5.0)
            print(f"SIGSTOP of motion -> liveliness lost after {seen + (lease or 0):.2f} s (lease 1 s)")
            assert lease is not None and seen + lease <= DETECT_S + 0.5
    finally:
        live.close()
        session.close()


def trial_argv(*extra: str) -> list[str]:
    return [sys.executable, "-m", "orchestrator.cli", "trial", "--mode", "open_loop", *extra]


def trial_env(endpoint: str) -> dict:
    return {**os.environ, "BIPED_ZENOH_CONNECT": endpoint}


def wait_trial_stack(proc: subprocess.Popen, endpoint: str, names=("motion", "plant"), timeout: float = 60.0
                     ) -> dict[str, int]:
    """The service pids of a running `biped trial` once it records: its router and services are its children,
    and the plant steps the episode of the trial's Reset (ground truth of episode 1 of robot trial<pid>)."""
    found: dict[str, int] = {}

    def up() -> bool:
        for c in children(proc.pid):
            line = cmdline(c)
            for name in (*names, "router"):
                if line.rstrip().endswith(f" service {name}") or (name == "router" and line.rstrip().endswith(" router")):
                    found[name] = c
        return set(found) == {*names, "router"}

    assert wait_until(up, timeout, 0.1) and proc.poll() is None, found
    assert wait_until(lambda: endpoint_reachable(endpoint), timeout, 0.1), f"no router on {endpoint}"
    config = RuntimeConfig(endpoints=(endpoint,), robot=f"trial{proc.pid}")
    episodes: list[int] = []
    session = zenoh.open(config.zenoh_config("client"))
    try:
        sub = session.declare_subscriber(keys.truth(config.robot), lambda s: episodes.append(
            decode(s.payload.to_bytes(), GroundTruth).episode))
        recording = wait_until(lambda: any(e >= 1 for e in episodes) or proc.poll() is not None, timeout, 0.05)
        sub.undeclare()
    finally:
        session.close()
    assert recording and proc.poll() is None, f"the trial does not record (episodes seen {set(episodes)})"
    return found


def test_biped_trial_with_a_killed_service_exits_with_one_line_naming_it(endpoint):
    proc = endpoint.watch(subprocess.Popen(trial_argv("--duration", "600"), env=trial_env(endpoint),
                                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    pids = wait_trial_stack(proc, endpoint)
    t0 = time.monotonic()
    os.kill(pids["motion"], signal.SIGKILL)
    out, err = proc.communicate(timeout=30)
    took = time.monotonic() - t0
    print(f"\nbiped trial exited {took:.2f} s after kill -9 of motion (incl. tear-down): {err.strip()}")
    assert proc.returncode == 1
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert f"service motion of trial{proc.pid} died (pid {pids['motion']}, exit -9)" in err
    assert took < DETECT_S + 4.0  # detection + stopping the rest (SIGTERM, at most 3 s)
    assert wait_until(lambda: not on_endpoint(endpoint), 5.0)


# ------------------------------------------------------------------ 3: stacks die with the orchestrator
STARTER = """
import json, sys, time
from pathlib import Path
from interfaces import mode_services
from orchestrator.stack import LocalStack
from services.runtime.config import RuntimeConfig
stack = LocalStack(RuntimeConfig(endpoints=(sys.argv[1],), robot="orphan"), mode_services("learned"), Path(sys.argv[2]),
                   {"BIPED_LEARNING_DIR": sys.argv[2]}, leash=True)
import threading
t = threading.Thread(target=stack.start)  # from a thread that ends: the leash is per process, not per thread
t.start(); t.join()
print(json.dumps(stack.pids()), flush=True)
time.sleep(600)
"""


def test_kill9_of_the_orchestrator_kills_its_stack(tmp_path, endpoint):
    """A process that started a leashed stack (from a thread that has ended since) is killed -9: its router,
    services and the learning worker exit within a few seconds."""
    proc = endpoint.watch(subprocess.Popen([sys.executable, "-c", STARTER, endpoint, str(tmp_path)],
                                           stdout=subprocess.PIPE, text=True))
    pids = json.loads(proc.stdout.readline())
    assert set(pids) == {*mode_services("learned"), "router"}
    pids["learning worker"] = next(c for c in children(pids["learning"]) if "spawn_main" in cmdline(c))
    time.sleep(1.0)
    assert all(running(p) for p in pids.values())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=5)
    gone = seconds_until(lambda: not any(running(p) for p in pids.values()), 10.0, 0.05)
    print(f"\norchestrator kill -9 -> its {len(pids)} processes gone after {gone} s")
    assert gone is not None, {n: proc_state(p) for n, p in pids.items()}
    assert wait_until(lambda: not on_endpoint(endpoint), 3.0), [cmdline(p) for p in on_endpoint(endpoint)]


def test_kill9_of_biped_trial_kills_its_stack(endpoint):
    proc = endpoint.watch(subprocess.Popen(trial_argv("--duration", "600"), env=trial_env(endpoint),
                                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    pids = wait_trial_stack(proc, endpoint)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=5)
    gone = seconds_until(lambda: not any(running(p) for p in pids.values()), 10.0, 0.05)
    print(f"\nbiped trial kill -9 -> router and services gone after {gone} s")
    assert gone is not None and wait_until(lambda: not on_endpoint(endpoint), 3.0)


def test_biped_up_stack_outlives_the_command(tmp_path, endpoint):
    env = {**trial_env(endpoint), "BIPED_RUN_DIR": str(tmp_path)}
    up = subprocess.run([sys.executable, "-m", "orchestrator.cli", "up", "--services", "motion"], env=env,
                        capture_output=True, text=True, timeout=60)
    assert up.returncode == 0, up.stdout + up.stderr
    pids = [int((tmp_path / "router.pid").read_text()), int((tmp_path / "r0" / "motion.pid").read_text())]
    time.sleep(3.0)  # longer than a leashed child's grace
    assert all(running(p) for p in pids)
    down = subprocess.run([sys.executable, "-m", "orchestrator.cli", "down"], env=env, capture_output=True,
                          text=True, timeout=30)
    assert down.returncode == 0 and wait_until(lambda: not any(running(p) for p in pids), 5.0)


LEADER_GONE_PORT_HELD = """
import ctypes, socket, threading, time
s = socket.socket()
s.bind(("127.0.0.1", 0))
s.listen()
print(s.getsockname()[1], flush=True)
threading.Thread(target=time.sleep, args=(60,)).start()
ctypes.CDLL(None).pthread_exit(None)  # the main (leader) thread ends; the process and its port live on
"""


def test_a_process_is_stopped_only_when_its_last_thread_has_released_its_port(tmp_path):
    """A killed orchestrator's router can show its leader thread as a zombie while its other threads still
    listen; stopping it waits for those, or the next router finds the port taken by a dying one."""
    proc = subprocess.Popen([sys.executable, "-c", LEADER_GONE_PORT_HELD], stdout=subprocess.PIPE, text=True)
    try:
        endpoint = f"tcp/127.0.0.1:{int(proc.stdout.readline())}"
        deadline = time.monotonic() + 10
        while proc_state(proc.pid) != "Z" and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc_state(proc.pid) == "Z" and endpoint_reachable(endpoint)
        assert not process_exited(proc.pid)
        pid_file = tmp_path / "held.pid"
        pid_file.write_text(str(proc.pid))
        assert stop_pid_file(pid_file)
        assert process_exited(proc.pid) and not endpoint_reachable(endpoint)
    finally:
        proc.kill()
        proc.wait(timeout=10)


# ------------------------------------------------------------------ 4, 5: faults under a campaign


def start_campaign(tiny_campaign, name: str, count: int, endpoint: Endpoint) -> tuple[subprocess.Popen, Path]:
    """A campaign of ``count`` small pushes (0.5, 0.6 N s) on 2 workers (robots <name>-w0, -w1), on ``endpoint``;
    the first push of a trial 2 s after its start, in the CPG's ramp (what a push does is not measured here)."""
    path = tiny_campaign(f"{name}.toml", name=name, workers=2, walk={"startup": 2.0},
                         push={"count": count, "impulse": {"values": [0.5, 0.6]}})
    out = path.parent / "out"
    env = {**os.environ, "BIPED_ZENOH_CONNECT": endpoint, "BIPED_RUN_DIR": str(path.parent / "run")}
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "campaign", "run", str(path), "--out", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return endpoint.watch(proc), out


def push_rows(out: Path) -> list[tuple]:
    """(push_index, valid, reason) of every stored push; the reason is the row's invalid_reason, else the
    failure noted on its trial."""
    db = out / "results.sqlite"
    if not db.exists():
        return []
    con = sqlite3.connect(db, timeout=5)
    try:
        cols = {r[1] for r in con.execute("PRAGMA table_info(pushes)")}
        reason = "coalesce(p.invalid_reason, t.failure)" if "invalid_reason" in cols else "t.failure"
        return con.execute(f"SELECT p.push_index, p.valid, CASE WHEN p.valid THEN NULL ELSE {reason} END FROM pushes p "
                           "LEFT JOIN trials t ON t.id = p.trial_id ORDER BY p.push_index").fetchall()
    except sqlite3.OperationalError:
        return []
    finally:
        con.close()


def wait_pushes(out: Path, n: int, proc: subprocess.Popen, timeout: float) -> None:
    ok = wait_until(lambda: len(push_rows(out)) >= n or proc.poll() is not None, timeout, 0.2)
    assert ok and proc.poll() is None, "campaign made no progress"


def test_router_killed_under_a_2_worker_campaign_recovers(tiny_campaign, endpoint):
    """kill -9 of the campaign's router: the runner restarts it, the pushes in flight are stored invalid
    naming the router, the rest measured; it ends in bounded time, every push stored once, nothing left."""
    proc, out = start_campaign(tiny_campaign, "tk", 6, endpoint)
    wait_pushes(out, 1, proc, timeout=120)
    router = int((out / "logs" / "router.pid").read_text())
    t0 = time.monotonic()
    os.kill(router, signal.SIGKILL)
    text, _ = proc.communicate(timeout=150)
    print(f"\ncampaign ended {time.monotonic() - t0:.1f} s after kill -9 of the router (exit {proc.returncode})")
    got = push_rows(out)
    assert "Traceback" not in text, text[-3000:]
    assert proc.returncode == 0, text[-3000:]
    assert [r[0] for r in got] == list(range(6)), got  # each planned push exactly once
    invalid = [r for r in got if not r[1]]
    assert 1 <= len(invalid) <= 2 and all(f"router {endpoint} died (pid {router}, exit -9)" in r[2]
                                          for r in invalid), got
    assert re.search(r"router \S+ died \(pid \d+, exit -9\); restarting it", text), text[-3000:]
    assert wait_until(lambda: not on_endpoint(endpoint), 5.0), [cmdline(p) for p in on_endpoint(endpoint)]


def test_kill9_of_a_service_in_a_campaign_is_named_within_2s_and_the_rest_measured(tiny_campaign, endpoint):
    proc, out = start_campaign(tiny_campaign, "tm", 6, endpoint)
    wait_pushes(out, 1, proc, timeout=120)
    pid = int((out / "logs" / "tm-w0" / "motion.pid").read_text())
    os.kill(pid, signal.SIGKILL)
    text, _ = proc.communicate(timeout=150)
    assert proc.returncode == 0 and "Traceback" not in text, text[-3000:]
    got = push_rows(out)
    assert [r[0] for r in got] == list(range(6)), got
    invalid = [r for r in got if not r[1]]
    assert len(invalid) == 1 and f"service motion of tm-w0 died (pid {pid}, exit -9)" in invalid[0][2], got
    detected = [float(m) for m in re.findall(r"service motion of tm-w0 died \(pid \d+, exit -9\): detected "
                                             r"([0-9.]+) s after the last event", text)]
    print(f"\nkill -9 of motion in a campaign: detected {detected} s after the last event")
    assert len(detected) == 1 and detected[0] <= DETECT_S, text[-3000:]
    assert wait_until(lambda: not on_endpoint(endpoint), 5.0)


# ------------------------------------------------------------------ the chaos bench, smallest setting (~20 s)
def test_chaos_bench_smallest_setting(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "bench", "chaos", "--mode", "open_loop",
                           "--faults", "kill", "--targets", "motion", "--pushes", "4", "--timeout", "120", "--json"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"\nchaos (kill motion, 4 pushes): {r['faults']}, {r['wall_s']} s")
    assert r["error"] is None and r["duplicates"] == 0 and r["lost"] == 0 and r["skipped"] == []
    assert r["stored_valid"] + r["stored_invalid"] == r["planned"] == 4 and r["stored_invalid"] == 1
    assert r["longest_detection_s"] is not None and r["longest_detection_s"] <= DETECT_S
    (reason,) = r["invalid_reasons"]
    assert "service motion of chaos-wN died (pid N, exit -N)" in reason
