"""The docker-compose stack for real: an image built from local parts, five healthy services, stack control
from the host, a plant crash, a network cut, two stacks under one campaign, the robot profile.

Needs a Docker Engine and docker-compose (v1 or v2); where none runs, every test here skips saying so. The
image comes from `make docker-image` (a debootstrap base + the wheels of this venv: no registry needed); the
router is the project image running `biped router` (docker/compose.local-router.yml), as eclipse/zenoh cannot
be pulled here; conftest starts building it when the session begins and runs these tests last. The tests share
one compose project (robot r0) and run in file order; each leaves it walking.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import IMAGE_BUILD, SERVICE_IMAGE, wait_until
from interfaces import JointTargets, SensorFrame
from orchestrator.commands.secrets import write_secrets
from orchestrator.results import DB_NAME
from plant.gateway.protocol import pack, unpack

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[1]
IMAGE = SERVICE_IMAGE
SERVICES = ("plant", "estimation", "analytic", "learning", "motion")
HEALTHY_WITHIN_S = 180.0


def _compose_command() -> list[str] | None:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return None


def _docker_problem() -> str | None:
    if shutil.which("docker") is None:
        return "no docker client on this machine"
    if subprocess.run(["docker", "info"], capture_output=True, timeout=30).returncode != 0:
        return "no Docker Engine answers (docker info failed)"
    if _compose_command() is None:
        return "neither docker-compose nor `docker compose` is installed"
    return None


_problem = _docker_problem()
if _problem:
    pytestmark = [pytestmark, pytest.mark.skip(reason=_problem)]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(argv: list[str], timeout: float = 120, env: dict | None = None, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(argv)} exit {out.returncode}:\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    return out


class Compose:
    """One compose project of a copy of docker/ (its own secrets, ports and name)."""

    def __init__(self, folder: Path, project: str, env: dict[str, str], files: list[str]) -> None:
        self.folder, self.project, self.env = folder, project, env
        self.files = files

    def __call__(self, *args: str, files: list[str] | None = None, timeout: float = 180, check: bool = True):
        argv = [*_compose_command(), "-p", self.project]
        for f in files or self.files:
            argv += ["-f", str(self.folder / f)]
        return run([*argv, *args], timeout=timeout, env=self.env, check=check)

    def container(self, service: str) -> str:
        return self("ps", "-q", service).stdout.strip()

    def health(self, service: str) -> str:
        cid = self.container(service)
        if not cid:
            return "missing"
        out = run(["docker", "inspect", "-f", "{{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}}", cid],
                  check=False)
        return out.stdout.strip() or "missing"

    def wait_healthy(self, services, within: float) -> float:
        """Seconds until every service is healthy; fails after ``within`` s naming the unhealthy ones."""
        started = time.monotonic()
        while True:
            states = {s: self.health(s) for s in services}
            if all(v == "healthy" for v in states.values()):
                return time.monotonic() - started
            if time.monotonic() - started > within:
                logs = self("logs", "--tail", "20", check=False).stdout[-3000:]
                checks = {s: run(["docker", "inspect", "-f", "{{json .State.Health.Log}}", self.container(s)],
                                 check=False).stdout[-600:] for s, v in states.items() if v != "healthy"}
                raise AssertionError(f"not healthy within {within:.0f} s: {states}\nlast healthchecks: {checks}\n{logs}")
            time.sleep(1.0)


@pytest.fixture(scope="module")
def image(request) -> str:
    """The service image from local parts (`make docker-image`, started by conftest when the session
    began); its cold build time is printed."""
    took = request.config.stash[IMAGE_BUILD].wait(timeout=1200)
    size = int(run(["docker", "image", "inspect", "-f", "{{.Size}}", IMAGE]).stdout.strip())
    print(f"\nimage {IMAGE}: {size / 1e6:.0f} MB, built in {took:.0f} s (in the background, at nice 19)")
    return IMAGE


@pytest.fixture(scope="module")
def stack(image, tmp_path_factory):
    """Robot r0's compose project, up and healthy; torn down (volumes too) at the end."""
    folder = tmp_path_factory.mktemp("compose")
    for name in ("docker-compose.yml", "compose.local-router.yml", "compose.robot.yml", "router.json5"):
        shutil.copy(ROOT / "docker" / name, folder / name)
    write_secrets(folder / "secrets")
    port = free_port()
    env = {**os.environ, "BIPED_IMAGE": image, "BIPED_ZENOH_PORT": str(port), "BIPED_ROBOT": "r0",
           "BIPED_MODE": "analytic", "BIPED_GATEWAY_PORT": str(free_port(socket.SOCK_DGRAM))}
    env.pop("BIPED_PARAMS", None)
    compose = Compose(folder, f"bipedtest{os.getpid()}", env, ["docker-compose.yml", "compose.local-router.yml"])
    host = {**os.environ, "BIPED_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}",
            "BIPED_ZENOH_CREDENTIALS": str(folder / "secrets" / "credentials.txt"), "BIPED_ROBOT": "r0"}
    compose.host_env = host
    try:
        compose("up", "-d", "--no-build")
        took = compose.wait_healthy(SERVICES, HEALTHY_WITHIN_S)
        print(f"\nfive services healthy {took:.0f} s after `up`")
        yield compose
    finally:
        compose("down", "-v", "--remove-orphans", "--timeout", "5", check=False, timeout=120)


def biped(env: dict, *args: str, timeout: float = 60, check: bool = True) -> subprocess.CompletedProcess:
    return run([sys.executable, "-m", "orchestrator.cli", *args], timeout=timeout, env=env, check=check)


def status(compose: Compose, robot: str = "r0") -> dict:
    return json.loads(biped(compose.host_env, "status", "--robot", robot, "--json").stdout)


def plant_of(st: dict) -> dict:
    return st["health"]["plant"]


def assert_stepping(compose: Compose, seconds: float) -> bool:
    """r0 steps in real time for ``seconds`` with every service alive and handling ticks; whether it stayed
    upright (a fall is reported by the plant: its state, never a silent stop)."""
    first = status(compose)
    time.sleep(seconds)
    last = status(compose)
    p0, p1 = plant_of(first), plant_of(last)
    rate = (p1["tick"] - p0["tick"]) / (p1["uptime"] - p0["uptime"])  # the plant's wall clock between the answers
    if not 80 <= rate <= 105:
        logs = compose("logs", "--no-color", "--tail", "30", "plant", check=False).stdout
        pytest.fail(f"{rate:.0f} ticks/s: not real time (100); plant health then: {p1}\nplant log:\n{logs}")
    assert not last["stalled"] and set(SERVICES) <= set(last["alive"]), last
    assert p1["info"]["state"] in ("upright", "fallen"), p1["info"]
    upright = p0["info"]["state"] == p1["info"]["state"] == "upright" and p1["info"]["episode"] == p0["info"]["episode"]
    if not upright:
        print(f"\nr0 fell within {seconds:.0f} s of real-time walking in place (analytic): see docs/results/deployment.md")
    return upright


#: 5-s windows of walking in place, one of which r0 must stay upright in: the realtime compose stack falls
#: walking in place now and then (once in ~6.5 min here, docs/results/deployment.md: ~1 % of the windows);
#: a fall in three windows in a row is a stack that does not walk again, not chance
WALK_AGAIN_TRIES = 3


def assert_walking_again(compose: Compose) -> None:
    """r0 upright and stepping in real time for 5 s, after a reset whenever it is down; a window with a fall
    is tried again (``WALK_AGAIN_TRIES`` in all), and each fall is printed."""
    for attempt in range(1, WALK_AGAIN_TRIES + 1):
        if plant_of(status(compose))["info"]["state"] == "fallen":
            biped(compose.host_env, "reset")
        if assert_stepping(compose, 5.0) and plant_of(status(compose))["info"]["state"] == "upright":
            return
    pytest.fail(f"r0 fell in each of {WALK_AGAIN_TRIES} 5-s windows of walking in place after a reset")


def test_compose_stack_walks_in_real_time_and_obeys_the_host(stack):
    st = status(stack)
    plant = plant_of(st)
    assert plant["info"]["plant"] == "sim" and plant["info"]["timing"] == "realtime"
    assert {h["info"]["params"] for h in st["health"].values()} and all(h["info"].get("params") for h in st["health"].values())
    text = biped(stack.host_env, "status").stdout
    assert re.search(r"plant: sim, (upright|fallen), episode \d+, \d+ ticks/s \([\d.]+x real time\)", text), text
    assert_stepping(stack, 30.0)
    assert_walking_again(stack)
    # the operator's commands from the host, through the router's ACL as the orchestrator's user
    out = json.loads(biped(stack.host_env, "push", "1.0", "--json").stdout)
    assert out["applied_tick"] == out["planned_tick"]
    before = int(plant_of(status(stack))["info"]["episode"])
    out = json.loads(biped(stack.host_env, "reset", "--seed", "4", "--json").stdout)
    assert out["episode"] == before + 1
    biped(stack.host_env, "walk", "--mode", "analytic", "--step-size", "0.0")
    assert_walking_again(stack)


def test_a_crashed_plant_is_restarted_and_the_controllers_resume(stack):
    before = plant_of(status(stack))
    cid = stack.container("plant")
    # the service process dies (kill -9 from the host, as a crash would); `docker kill` would be a manual stop,
    # which Docker's restart policies ignore by design
    top = run(["docker", "top", cid, "-eo", "pid,args"]).stdout.splitlines()[1:]
    pid = next(int(line.split()[0]) for line in top if "service plant" in line and "docker-init" not in line)
    os.kill(pid, 9)
    restarted = wait_until(lambda: run(["docker", "inspect", "-f", "{{.RestartCount}}", cid]).stdout.strip() != "0", 30, every=0.5)
    assert restarted, "the restart policy did not bring the plant back"
    stack.wait_healthy(["plant"], 60)
    now = wait_until(lambda: (p := plant_of(status(stack)))["uptime"] < before["uptime"] and p["tick"] > 200 and p, 30, every=0.5)
    assert now, "the restarted plant does not step"
    assert now["pid"] != before["pid"] or now["uptime"] < before["uptime"]
    assert_walking_again(stack)  # the controllers follow the new plant: its ticks start again, a new episode


def test_a_controller_cut_off_the_network_is_seen_and_the_stack_recovers(stack):
    from orchestrator.link import Liveliness
    import zenoh
    from services.runtime.config import RuntimeConfig

    config = RuntimeConfig(endpoints=(stack.host_env["BIPED_ZENOH_CONNECT"],),
                           credentials=Path(stack.host_env["BIPED_ZENOH_CREDENTIALS"]), robot="r0")
    session = zenoh.open(config.zenoh_config("client"))
    live = Liveliness(session, "r0")
    try:
        assert wait_until(lambda: set(SERVICES) <= live.alive, 5, every=0.5)
        network = f"{stack.project}_default"
        cid = stack.container("analytic")
        run(["docker", "network", "disconnect", network, cid])
        try:
            seen = wait_until(lambda: "analytic" in live.vanished, 5.0, every=0.1)
            assert seen, "the cut-off analytic service was not seen gone"
            time.sleep(max(0.0, 3.0 - 1.0))
        finally:
            run(["docker", "network", "connect", network, cid])
        back = wait_until(lambda: "analytic" in live.alive, 60.0, every=0.5)
        assert back, "analytic did not come back after the network returned"
    finally:
        live.close()
        session.close()
    # walking again, or a fall that the plant reports: never silently stuck
    st = wait_until(lambda: (s := status(stack)) and not s["stalled"] and s, 30, every=0.5)
    assert st, "a service stays stalled after the network came back"
    assert_walking_again(stack)


def test_a_campaign_attached_to_two_running_stacks(stack, tmp_path):
    # robot r1: a second compose project on r0's network, using r0's router (no router of its own)
    (stack.folder / "compose.r1.yml").write_text(
        f'version: "3.8"\nnetworks:\n  default:\n    external: true\n    name: {stack.project}_default\n')
    r1 = Compose(stack.folder, f"{stack.project}r1", {**stack.env, "BIPED_ROBOT": "r1"},
                 ["docker-compose.yml", "compose.r1.yml"])
    try:
        r1("up", "-d", "--no-build", "--no-deps", "plant", "estimation", "analytic", "motion")
        r1.wait_healthy(["plant", "estimation", "analytic", "motion"], HEALTHY_WITHIN_S)
        (tmp_path / "tiny.toml").write_text(
            'name = "attached"\nmodes = ["open_loop", "analytic"]\nseed = 5\nworkers = 1\n'
            '[walk]\nstep_size = 0.0\nstartup = 2.0\n'
            '[push]\ncount = 4\nimpulse = { uniform = [0.5, 3.0] }\ndirection = [1.0, 0.0]\nduration = 0.1\n'
            'window = 2.0\nsettle = 2.0\njitter = 0.3\n')
        out = tmp_path / "out"
        done = biped(stack.host_env, "campaign", "run", str(tmp_path / "tiny.toml"), "--attach", "r0,r1",
                     "--out", str(out), timeout=300)
        assert "figure:" in done.stdout, done.stdout + done.stderr
        import sqlite3

        db = sqlite3.connect(out / DB_NAME)
        rows = db.execute("SELECT mode, push_index, valid FROM pushes").fetchall()
        robots = {r for (r,) in db.execute("SELECT DISTINCT robot FROM trials")}
        backend = db.execute("SELECT backend FROM campaign").fetchone()[0]
        db.close()
        keys = [(m, i) for m, i, _ in rows]
        assert sorted(keys) == sorted({(m, i) for m in ("open_loop", "analytic") for i in range(4)}), rows
        assert len(keys) == len(set(keys)), "a push stored twice"
        print(f"\nattached campaign over r0, r1: {sum(v for *_, v in rows)} of {len(rows)} pushes valid")
        assert robots == {"r0", "r1"}, f"the blocks did not spread over both stacks: {robots}"
        assert backend.startswith("attached r0 (sim plant, realtime), r1 (sim plant, realtime)"), backend
    finally:
        r1("down", "--timeout", "5", check=False, timeout=120)


def test_the_robot_profile_answers_a_datagram_from_the_host(stack):
    files = ["docker-compose.yml", "compose.local-router.yml", "compose.robot.yml"]
    stack("up", "-d", "--no-build", "plant", files=files)
    try:
        stack.wait_healthy(["plant"], 120)
        assert plant_of(status(stack))["info"]["plant"] == "gateway"
        port = int(stack.env["BIPED_GATEWAY_PORT"])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            answer = None
            start = time.monotonic()
            deadline = start + 60  # the controllers re-join a plant that restarts its ticks
            k = 0
            while answer is None and time.monotonic() < deadline:
                k += 1  # the header's sequence number and the tick (docs/robot-protocol.md)
                sock.sendto(pack(SensorFrame(tick=k, t=k * 0.01, episode=0, joint_pos=[0.0] * 12,
                                             joint_vel=[0.0] * 12, imu_quat=[1.0, 0.0, 0.0, 0.0],
                                             imu_gyro=[0.0] * 3, imu_acc=[0.0, 0.0, 9.81]), k), ("127.0.0.1", port))
                # a robot's control loop: one frame per 10 ms tick (faster ticks are from the future: rejected)
                while answer is None and (wait := start + k * 0.01 - time.monotonic()) > 0:
                    sock.settimeout(wait)
                    try:
                        msg = unpack(sock.recvfrom(2048)[0]).msg
                        answer = msg if isinstance(msg, JointTargets) else None
                    except socket.timeout:
                        pass
        if answer is None:  # what the bus and the logs say, for the one who reads the failure
            bus = status(stack)
            health = {s: h and {k: h.get(k) for k in ("tick", "info", "msgs_in", "deadline_misses", "rejected")}
                      for s, h in bus["health"].items()}
            logs = stack("logs", "--no-color", "--tail", "15", "plant", "motion", "estimation", files=files,
                         check=False).stdout[-4000:]
            pytest.fail(f"no JointTargets came back through the gateway's UDP port in 60 s ({k} frames sent); "
                        f"alive {bus['alive']}, stalled {bus['stalled']}; health {health}\n{logs}")
        assert len(answer.positions) == 12 and answer.tick <= k
    finally:
        stack("up", "-d", "--no-build", "plant")  # back to the simulator
