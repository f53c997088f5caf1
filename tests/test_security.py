"""The authenticated, access-controlled bus (services/runtime/security.py) on a real router.

The unit part builds the ACL and credentials; the bus part runs a secure router session in
this process on a free 127.0.0.1 port and clients logged in as the roles; the end-to-end
part starts a secure stack with `biped up --secure` and watches it walk."""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from conftest import free_port, wait_until
from interfaces import GroundTruth, PushApplied, Reset, decode, encode, keys, mode_services
from orchestrator.link import RobotLink
from orchestrator.stack import BusClient
from services.runtime import security
from services.runtime.config import RuntimeConfig

ROBOT = "r0"
REPO = Path(__file__).resolve().parents[1]
NO_SECURITY = {"BIPED_ZENOH_CREDENTIALS": "", "BIPED_ZENOH_USER": "", "BIPED_ZENOH_PASSWORD": ""}


# --- config building (no bus) --------------------------------------------------------
def test_acl_keys_come_from_the_key_catalog_with_any_robot():
    assert security.any_robot(keys.sensors) == "biped/*/plant/sensors"
    assert security.any_robot(keys.health, "motion") == "biped/*/motion/health"
    acl = security.access_control()
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in acl["rules"])
    puts = {r["id"].removesuffix("-put"): set(r["key_exprs"]) for r in acl["rules"] if r["id"].endswith("-put")}
    assert puts["plant"] == {security.any_robot(k) for k in (keys.sensors, keys.truth, keys.fall, keys.push_applied,
                                                             keys.safety)}
    assert puts["orchestrator"] == {security.any_robot(k) for k in (keys.command, keys.push, keys.reset)}
    owners: dict[str, list[str]] = {}
    for role, ks in puts.items():
        for k in ks:
            owners.setdefault(k, []).append(role)
    assert all(len(o) == 1 for o in owners.values()), owners  # every key has one producer
    tokens = {r["id"]: r["key_exprs"] for r in acl["rules"] if "liveliness_token" in r["messages"]
              and r["flows"] == ["ingress"]}
    assert tokens == {f"{s}-alive": [f"biped/*/alive/{s}"] for s in security.SERVICE_ROLES}
    assert {s["id"]: s["usernames"] for s in acl["subjects"]} == {r: [r] for r in security.ROLES}


def test_credential_files_are_0600_with_distinct_random_passwords(tmp_path):
    a = security.write_credentials(security.stack_credentials(tmp_path / "a"))
    b = security.write_credentials(security.stack_credentials(tmp_path / "b"))
    for path in (a, b):
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    ca, cb = security.read_credentials(a), security.read_credentials(b)
    assert set(ca) == set(cb) == set(security.ROLES)
    passwords = [*ca.values(), *cb.values()]
    assert len(set(passwords)) == len(passwords) == 2 * len(security.ROLES)
    assert min(len(p) for p in passwords) >= 40
    os.chmod(a, 0o644)
    with pytest.raises(security.CredentialsError, match="chmod 600"):
        security.read_credentials(a)
    with pytest.raises(security.CredentialsError, match="No such file"):
        security.read_credentials(tmp_path / "missing.txt")


def test_biped_secrets_writes_the_docker_files(tmp_path):
    out = tmp_path / "secrets"
    r = subprocess.run([sys.executable, "-m", "orchestrator.cli", "secrets", "--out", str(out)], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    creds = security.read_credentials(out / "credentials.txt")
    for role, password in creds.items():
        env = out / f"{role}.env"
        assert stat.S_IMODE(env.stat().st_mode) == 0o600
        assert env.read_text() == f"BIPED_ZENOH_USER={role}\nBIPED_ZENOH_PASSWORD={password}\n"


def test_docker_router_config_holds_the_generated_acl():
    docker = zenoh.Config.from_json5((REPO / "docker" / "router.json5").read_text())
    ours = zenoh.Config()
    ours.insert_json5("access_control", json.dumps(security.access_control()))
    assert json.loads(docker.get_json("access_control")) == json.loads(ours.get_json("access_control"))
    assert json.loads(docker.get_json("transport/auth/usrpwd/dictionary_file")).endswith("/credentials.txt")
    compose = (REPO / "docker" / "docker-compose.yml").read_text()
    for role in security.SERVICE_ROLES:
        assert f"secrets/{role}.env" in compose
    assert "docker/secrets/" in (REPO / ".gitignore").read_text().split()


# --- a secure router in this process ---------------------------------------------------
@pytest.fixture(scope="module")
def secure_router(tmp_path_factory):
    """The config with credentials of a secure router session, shared by the bus tests (each closes its own
    client sessions)."""
    config = RuntimeConfig(endpoints=(f"tcp/127.0.0.1:{free_port()}",), robot=ROBOT,
                           credentials=security.write_credentials(tmp_path_factory.mktemp("bus") / "credentials.txt"))
    router = zenoh.open(config.zenoh_config("router"))
    yield config
    router.close()


@pytest.fixture
def secure_bus(secure_router):
    """(config with credentials, open(role) -> session) on the secure router; the sessions are closed after
    the test."""
    config = secure_router
    sessions: list[zenoh.Session] = []

    def open_as(role: str) -> zenoh.Session:
        sessions.append(zenoh.open(config.zenoh_config("client", role=role)))
        return sessions[-1]

    yield config, open_as
    for s in sessions:
        s.close()


class Inbox:
    """Every payload a subscriber received, in order."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.seen: list[bytes] = []
        self.sub = session.declare_subscriber(key, lambda s: self.seen.append(s.payload.to_bytes()))


def arrives(sender: zenoh.Session, key: str, inbox: Inbox, payload: bytes, timeout: float = 5.0) -> bool:
    """Put ``payload`` until it arrives in ``inbox`` (a subscription takes a moment to reach the router)."""
    return wait_until(lambda: sender.put(key, payload) or payload in inbox.seen, timeout, every=0.1)


def forbidden_put_is_dropped(open_as, sender: str, key: str, receiver: str, allowed: str) -> None:
    """``sender``'s put on ``key`` never reaches ``receiver``; ``allowed``'s does, before and after it."""
    inbox = Inbox(open_as(receiver), key)
    good, bad = open_as(allowed), open_as(sender)
    assert arrives(good, key, inbox, b"allowed-1"), f"{allowed}'s put on {key} did not arrive"
    for _ in range(20):
        bad.put(key, b"forbidden")
        time.sleep(0.02)
    assert arrives(good, key, inbox, b"allowed-2")
    time.sleep(0.3)
    assert b"forbidden" not in inbox.seen, f"{sender} could put on {key}"


def test_anonymous_and_unknown_clients_cannot_open_a_session(secure_bus):
    config, open_as = secure_bus
    inbox = Inbox(open_as("plant"), keys.push(ROBOT))
    assert arrives(open_as("orchestrator"), keys.push(ROBOT), inbox, b"from-orchestrator")
    anonymous = dataclasses.replace(config, credentials=None, user=None, password=None)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):  # the router refuses the handshake
        zenoh.open(anonymous.zenoh_config("client"))
    stranger = dataclasses.replace(anonymous, user="intruder", password="guess")
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(stranger.zenoh_config("client"))
    time.sleep(0.3)
    assert set(inbox.seen) == {b"from-orchestrator"}


def test_a_wrong_password_cannot_open_a_session(secure_bus):
    config, open_as = secure_bus
    open_as("orchestrator").close()  # the right password does
    right = security.read_credentials(config.credentials)["orchestrator"]
    wrong = dataclasses.replace(config, credentials=None, user="orchestrator", password=right[:-1] + "x")
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(wrong.zenoh_config("client"))
    assert time.monotonic() - t0 < 10.0
    with pytest.raises(security.CredentialsError, match="no bus role"):
        config.zenoh_config("client", role="root")


@pytest.mark.parametrize("sender, key, receiver, allowed", [
    ("motion", keys.push(ROBOT), "plant", "orchestrator"),
    ("orchestrator", keys.sensors(ROBOT), "estimation", "plant"),
    ("orchestrator", keys.joint_targets(ROBOT), "plant", "motion"),
    ("learning", keys.state(ROBOT), "motion", "estimation"),
    ("plant", keys.command(ROBOT), "motion", "orchestrator"),
    ("viewer", keys.command(ROBOT), "motion", "orchestrator"),  # `biped view` watches, it cannot drive
    ("viewer", keys.push(ROBOT), "plant", "orchestrator"),
    ("viewer", keys.reset(ROBOT), "plant", "orchestrator"),
])
def test_a_role_cannot_publish_outside_its_role(secure_bus, sender, key, receiver, allowed):
    forbidden_put_is_dropped(secure_bus[1], sender, key, receiver, allowed)


def test_the_viewer_receives_what_a_recording_shows(secure_bus):
    _, open_as = secure_bus
    from orchestrator.recording.bus import SOURCES

    viewer = open_as("viewer")
    for key_of, _ in SOURCES:
        key = key_of(ROBOT)
        producer = next(name for name, role in security.ROLES.items() if any(
            zenoh.KeyExpr(k).intersects(zenoh.KeyExpr(key)) for k in role.puts) and role.service)
        assert arrives(open_as(producer), key, Inbox(viewer, key), f"{producer}->{key}".encode()), key


def test_only_the_plant_role_declares_the_plants_liveliness_and_health(secure_bus):
    config, open_as = secure_bus
    admin = BusClient.__new__(BusClient)  # BusClient's queries on a session of the orchestrator's role
    admin.config, admin.session = config, open_as("orchestrator")
    impostor = open_as("motion")
    fake_token = impostor.liveliness().declare_token(keys.alive(ROBOT, "plant"))
    fake_health = impostor.declare_queryable(keys.health(ROBOT, "plant"), lambda q: q.reply(q.key_expr, b"fake"))
    own_token = impostor.liveliness().declare_token(keys.alive(ROBOT, "motion"))
    assert wait_until(lambda: "motion" in admin.alive(ROBOT), 5.0), "motion's own token is not seen"
    assert "plant" not in admin.alive(ROBOT)
    assert [r.ok for r in admin.session.get(keys.health(ROBOT, "plant"), timeout=1.0) if r.ok] == []
    plant = open_as("plant")
    token = plant.liveliness().declare_token(keys.alive(ROBOT, "plant"))
    health = plant.declare_queryable(keys.health(ROBOT, "plant"), lambda q: q.reply(q.key_expr, b"real"))
    assert wait_until(lambda: "plant" in admin.alive(ROBOT), 5.0)

    def answers() -> list[bytes]:
        return [r.ok.payload.to_bytes() for r in admin.session.get(keys.health(ROBOT, "plant"), timeout=2.0) if r.ok]
    assert wait_until(lambda: answers() == [b"real"], 10.0, every=0.2), answers()
    for handle in (fake_token, fake_health, own_token, token, health):
        handle.undeclare()


def test_the_plant_sees_resets_only_from_the_orchestrator(secure_bus):
    config, open_as = secure_bus
    received: queue.Queue[Reset] = queue.Queue()
    plant = open_as("plant")
    sub = plant.declare_subscriber(keys.reset(ROBOT), lambda s: received.put(decode(s.payload.to_bytes(), Reset)))
    orchestrator = open_as("orchestrator")
    others = {role: open_as(role) for role in security.ROLES if role != "orchestrator"}

    def reset(session: zenoh.Session, seed: int) -> None:
        session.put(keys.reset(ROBOT), encode(Reset(tick=0, t=0.0, seed=seed)))

    assert wait_until(lambda: reset(orchestrator, 1) or not received.empty(), 5.0, every=0.1)
    for i, session in enumerate(others.values()):
        reset(session, 100 + i)
    reset(orchestrator, 2)
    time.sleep(0.5)
    seeds = []
    while not received.empty():
        seeds.append(received.get().seed)
    assert 2 in seeds and set(seeds) <= {1, 2}, seeds
    sub.undeclare()


# --- end to end: `biped up --secure` --------------------------------------------------------
@pytest.mark.integration
def test_a_secure_stack_walks(tmp_path):
    port = free_port()
    env = {**os.environ, **NO_SECURITY, "BIPED_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}", "BIPED_ROBOT": "sec",
           "BIPED_RUN_DIR": str(tmp_path)}
    biped = [sys.executable, "-m", "orchestrator.cli"]
    services = mode_services("learned")
    t0 = time.monotonic()
    try:
        up = subprocess.run([*biped, "up", "--secure", "--services", *services], env=env, cwd=REPO,
                            capture_output=True, text=True, timeout=90)
        assert up.returncode == 0, up.stdout + up.stderr
        creds = security.stack_credentials(tmp_path)
        assert stat.S_IMODE(creds.stat().st_mode) == 0o600 and set(security.read_credentials(creds)) == set(security.ROLES)
        assert f"BIPED_ZENOH_CREDENTIALS={creds}" in up.stdout
        config = RuntimeConfig(endpoints=(f"tcp/127.0.0.1:{port}",), robot="sec", credentials=creds)
        admin = BusClient(config)  # the orchestrator's role
        session = zenoh.open(config.zenoh_config("client"))
        link = RobotLink(session, "sec")
        try:
            assert admin.alive("sec") == set(services)
            link.command("learned", (0.0, 0.0, 0.0))
            link.reset(seed=4)
            first = link.wait_episode_start(1, timeout=20.0)
            link.push(first.tick + 100, 2.0, (1.0, 0.0), 0.1, push_id=7)
            truth, acks = [first], []
            while truth[-1].tick < first.tick + 200:
                ev = link.next_event(10.0)
                assert ev is not None, "no events for 10 s"
                if isinstance(ev, GroundTruth):
                    truth.append(ev)
                elif isinstance(ev, PushApplied):
                    acks.append(ev)
            assert [a.push_id for a in acks] == [7]
            health = admin.health("sec", "estimation")
            assert health is not None and health.msgs_in.get(keys.sensors("sec"), 0) >= 200  # SensorFrames flow
            assert admin.health("sec", "motion").msgs_out.get(keys.joint_targets("sec"), 0) >= 200
            anonymous = dataclasses.replace(config, credentials=None)
            with pytest.raises(zenoh.ZError):
                zenoh.open(anonymous.zenoh_config("client"))
        finally:
            link.close()
            session.close()
            admin.close()
        status = subprocess.run([*biped, "status", "--json"], env={**env, "BIPED_ZENOH_CREDENTIALS": str(creds)},
                                cwd=REPO, capture_output=True, text=True, timeout=30)
        assert status.returncode == 0 and set(json.loads(status.stdout)["alive"]) == set(services), status.stdout
        denied = subprocess.run([*biped, "status"], env=env, cwd=REPO, capture_output=True, text=True, timeout=30)
        assert denied.returncode == 1 and "cannot log in" in denied.stdout and "Traceback" not in denied.stderr
    finally:
        subprocess.run([*biped, "down"], env=env, cwd=REPO, capture_output=True, timeout=30)
    assert not security.stack_credentials(tmp_path).exists()
    assert time.monotonic() - t0 < 60.0
