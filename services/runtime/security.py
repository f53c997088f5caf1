"""Authenticated, access-controlled Zenoh: the roles, their ACL, per-stack credentials.

Every process connects as the user of its role (Zenoh usrpwd auth; the user name is the
role name); the router admits only the users of the credentials file and lets each do
only what its role lists below (``default_permission: deny``). A role may put on its own
keys, subscribe to its inputs; a service role declares its own liveliness token
``biped/<robot>/alive/<role>``, answers its own health queryable and may query it (its
container's healthcheck, `biped health`); the orchestrator
(also the operator's CLI) sends commands, pushes and resets, watches liveliness and
queries health. Key expressions come from ``interfaces.keys`` with ``*`` for the robot.

Credentials file: the Zenoh usrpwd dictionary format (``user:password`` per line), so
the router reads the same file; mode 0600, one random password per role (``secrets``).
The only I/O here is reading and writing that file.
"""

from __future__ import annotations

import dataclasses
import json
import os
import secrets
import stat
import tempfile
from pathlib import Path
from typing import Callable

import zenoh

from interfaces import keys

PASSWORD_BYTES = 32  # random bytes per password (43 url-safe characters)
CREDENTIALS_FILE = "credentials.txt"  # a stack's credentials in its run dir
ANY_ROBOT = "*"
_PLACEHOLDER = "robot"  # a valid robot name, replaced by ANY_ROBOT in the ACL's keys


class CredentialsError(ValueError):
    """A missing, unreadable or malformed credentials file, or a role it has no user for (one line)."""


def any_robot(key_fn: Callable[..., str], *args: str) -> str:
    """``key_fn`` of interfaces.keys for every robot: ``keys.sensors`` -> ``biped/*/plant/sensors``."""
    parts = key_fn(_PLACEHOLDER, *args).split("/")
    assert parts[1] == _PLACEHOLDER, "interfaces.keys: the robot is the second chunk"
    parts[1] = ANY_ROBOT
    return "/".join(parts)


@dataclasses.dataclass(frozen=True)
class Role:
    """What one user may do on the bus (keys for any robot)."""

    name: str
    puts: tuple[str, ...]  # keys it may publish on
    subscribes: tuple[str, ...]  # keys it may subscribe to and receive
    service: bool = True  # declares its liveliness token and answers its health queryable
    admin: bool = False  # watches the services' liveliness and queries their health


def _role(name: str, puts: tuple, subscribes: tuple, **kw) -> Role:
    return Role(name, tuple(any_robot(k) for k in puts), tuple(any_robot(k) for k in subscribes), **kw)


ROLES: dict[str, Role] = {r.name: r for r in (
    _role("plant", (keys.sensors, keys.truth, keys.fall, keys.push_applied, keys.safety),
          (keys.joint_targets, keys.push, keys.reset)),
    _role("estimation", (keys.state, keys.step), (keys.sensors, keys.command)),
    _role("analytic", (keys.footstep,), (keys.command, keys.state)),
    _role("learning", (keys.offsets,), (keys.command, keys.step, keys.fall, keys.state)),
    _role("motion", (keys.joint_targets,), (keys.sensors, keys.footstep, keys.offsets, keys.state, keys.command)),
    _role("orchestrator", (keys.command, keys.push, keys.reset),
          (keys.truth, keys.fall, keys.step, keys.joint_targets, keys.push_applied, keys.safety,
           keys.sensors, keys.footstep, keys.offsets), service=False, admin=True),
    # `biped view`: watches a robot (what a recording shows) and can command nothing
    _role("viewer", (), (keys.sensors, keys.truth, keys.footstep, keys.step, keys.offsets, keys.push_applied,
                         keys.fall, keys.safety), service=False),
)}
#: the role of the orchestrator, `biped status` and any other operator's client session
OPERATOR = "orchestrator"
SERVICE_ROLES: tuple[str, ...] = tuple(n for n, r in ROLES.items() if r.service)


def role_rules(role: Role) -> list[dict]:
    """The ACL rules (all ``allow``) of one role; flows are seen from the router."""
    rules: list[dict] = []

    def allow(what: str, messages: list[str], flows: list[str], key_exprs) -> None:
        if key_exprs:
            rules.append({"id": f"{role.name}-{what}", "permission": "allow", "messages": messages,
                          "flows": flows, "key_exprs": list(key_exprs)})

    allow("put", ["put"], ["ingress"], role.puts)
    allow("put-matching", ["declare_subscriber"], ["egress"], role.puts)  # the router tells a publisher who listens
    allow("subscribe", ["declare_subscriber"], ["ingress"], role.subscribes)
    allow("receive", ["put"], ["egress"], role.subscribes)
    if role.service:
        health = [any_robot(keys.health, role.name)]
        allow("alive", ["liveliness_token"], ["ingress"], [any_robot(keys.alive, role.name)])
        allow("health", ["declare_queryable", "reply"], ["ingress"], health)
        allow("health-query", ["query"], ["egress"], health)
        # its own health check (`biped health`, a container's healthcheck) logs in as the service's role
        allow("health-check", ["query"], ["ingress"], health)
        allow("health-check-answer", ["reply", "declare_queryable"], ["egress"], health)
    if role.admin:
        health = [any_robot(keys.health, s) for s in SERVICE_ROLES]
        allow("watch", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"], [any_robot(keys.alive_all)])
        allow("watch-tokens", ["liveliness_token"], ["egress"], [any_robot(keys.alive, s) for s in SERVICE_ROLES])
        allow("ask-health", ["query"], ["ingress"], health)
        allow("health-answers", ["reply", "declare_queryable"], ["egress"], health)
    return rules


def access_control() -> dict:
    """The router's ``access_control`` config: one subject and one policy per role, default deny."""
    rules, subjects, policies = [], [], []
    for role in ROLES.values():
        own = role_rules(role)
        rules += own
        subjects.append({"id": role.name, "usernames": [role.name]})
        policies.append({"id": role.name, "rules": [r["id"] for r in own], "subjects": [role.name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


# --- credentials -----------------------------------------------------------------
def generate_credentials() -> dict[str, str]:
    """A fresh random password for every role: {user: password}."""
    return {role: secrets.token_urlsafe(PASSWORD_BYTES) for role in ROLES}


def write_private(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically with mode 0600 (never readable by others, even briefly)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")  # mkstemp creates it 0600
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o600)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_credentials(path: Path, creds: dict[str, str] | None = None) -> Path:
    """Write ``creds`` (default: freshly generated) as a usrpwd dictionary file, mode 0600."""
    creds = generate_credentials() if creds is None else creds
    return write_private(path, "".join(f"{user}:{password}\n" for user, password in creds.items()))


def read_credentials(path: Path) -> dict[str, str]:
    """{user: password} of a credentials file; CredentialsError if missing, readable by others or malformed."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text()
    except OSError as exc:
        raise CredentialsError(f"credentials file {path}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise CredentialsError(f"credentials file {path} is accessible by others (mode {stat.S_IMODE(mode):o}); "
                               f"chmod 600 it")
    creds = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise CredentialsError(f"credentials file {path}, line {n}: not 'user:password'")
        creds[user] = password
    return creds


def login(path: Path, role: str) -> tuple[str, str]:
    """(user, password) of ``role`` from a credentials file."""
    if role not in ROLES:
        raise CredentialsError(f"no bus role for {role!r}; roles: {', '.join(ROLES)}")
    password = read_credentials(path).get(role)
    if password is None:
        raise CredentialsError(f"credentials file {path} has no user {role!r}")
    return role, password


def stack_credentials(run_dir: Path) -> Path:
    """Where `biped up --secure` / `biped router --secure` keep a stack's credentials."""
    return Path(run_dir) / CREDENTIALS_FILE


def env_file(user: str, password: str) -> str:
    """A docker-compose env file logging a service in as ``user``."""
    return f"BIPED_ZENOH_USER={user}\nBIPED_ZENOH_PASSWORD={password}\n"


def one_line(exc: BaseException) -> str:
    """An error (a zenoh.ZError too) as one line, without Zenoh's source location."""
    text = str(exc).strip()
    return text.splitlines()[0].split("  at /")[0] if text else type(exc).__name__


# --- zenoh config ----------------------------------------------------------------
def apply_client_auth(conf: zenoh.Config, user: str, password: str) -> zenoh.Config:
    """Log a client (or peer) session in as ``user``."""
    conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return conf


def apply_router_security(conf: zenoh.Config, credentials: Path) -> zenoh.Config:
    """Admit only the users of ``credentials`` and enforce the roles' ACL on a router config."""
    read_credentials(credentials)  # a clear one-line error before Zenoh's
    conf.insert_json5("transport/auth/usrpwd", json.dumps({"dictionary_file": str(Path(credentials).resolve())}))
    conf.insert_json5("access_control", json.dumps(access_control()))
    return conf
