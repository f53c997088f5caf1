"""Runtime configuration from the environment.

=========================  =============================  ==========================
variable                   default                        meaning
=========================  =============================  ==========================
BIPED_ZENOH_CONNECT        tcp/127.0.0.1:7447             router endpoint(s), comma-separated
BIPED_ROBOT                r0                             robot namespace
BIPED_TIMING               lockstep                       'lockstep' or 'realtime'
BIPED_LEASE_MS             1000                           Zenoh lease: a frozen peer is dropped after it
BIPED_RUN_DIR              ./runs/local                   logs and pid files of `biped up`
BIPED_ZENOH_CREDENTIALS    (none: no auth)                credentials file (security.py): a router admits
                                                          only its users, with the roles' ACL; a client
                                                          logs in as its role (a service: its name; else
                                                          the orchestrator)
BIPED_ZENOH_USER           (none)                         user to log in as when no credentials file is
BIPED_ZENOH_PASSWORD       (none)                         set (docker: one env file per service)
=========================  =============================  ==========================

A config built field by field takes the three security variables from the environment
unless given, so every session of a process (and the processes it starts) agrees.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Literal

import zenoh

from services.runtime import security

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
Timing = Literal["lockstep", "realtime"]


def _env_path(name: str) -> Path | None:
    value = os.environ.get(name, "").strip()
    return Path(value) if value else None


@dataclasses.dataclass(frozen=True)
class RuntimeConfig:
    """Where and how a service talks to the bus."""

    endpoints: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    robot: str = "r0"
    timing: Timing = "lockstep"
    lease_ms: int = 1000
    credentials: Path | None = dataclasses.field(default_factory=lambda: _env_path("BIPED_ZENOH_CREDENTIALS"))
    user: str | None = dataclasses.field(default_factory=lambda: os.environ.get("BIPED_ZENOH_USER") or None)
    password: str | None = dataclasses.field(default_factory=lambda: os.environ.get("BIPED_ZENOH_PASSWORD") or None,
                                             repr=False)

    @property
    def secure(self) -> bool:
        """Whether sessions authenticate (and a router enforces the ACL)."""
        return self.credentials is not None or self.user is not None

    def security_env(self) -> dict[str, str]:
        """The environment that gives a child process this config's credentials file ('' = none)."""
        return {"BIPED_ZENOH_CREDENTIALS": str(self.credentials or "")}

    @classmethod
    def from_env(cls, **overrides) -> "RuntimeConfig":
        env = os.environ
        values = dict(
            endpoints=tuple(e.strip() for e in env.get("BIPED_ZENOH_CONNECT", DEFAULT_ENDPOINT).split(",") if e.strip()),
            robot=env.get("BIPED_ROBOT", "r0"),
            timing=env.get("BIPED_TIMING", "lockstep"),
            lease_ms=int(env.get("BIPED_LEASE_MS", "1000")),
        )
        values.update({k: v for k, v in overrides.items() if v is not None})
        if values["timing"] not in ("lockstep", "realtime"):
            raise ValueError(f"BIPED_TIMING must be 'lockstep' or 'realtime', not {values['timing']!r}")
        return cls(**values)

    def zenoh_config(self, mode: Literal["client", "router", "peer"] = "client",
                     role: str | None = None) -> zenoh.Config:
        """A Zenoh config: clients connect to ``endpoints``, a router listens on them; no multicast scouting.

        With credentials a router admits only their users and enforces the ACL; a client logs in as
        ``role`` (default the orchestrator's) from the file, else as BIPED_ZENOH_USER. Raises
        security.CredentialsError (one line) for a bad file or unknown role."""
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        key = "listen/endpoints" if mode == "router" else "connect/endpoints"
        conf.insert_json5(key, json.dumps(list(self.endpoints)))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/link/tx/lease", str(self.lease_ms))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
        if mode == "router":
            conf.insert_json5("timestamping/enabled", '{"router": false}')
            if self.credentials is not None:
                security.apply_router_security(conf, self.credentials)
        elif self.credentials is not None:
            security.apply_client_auth(conf, *security.login(self.credentials, role or security.OPERATOR))
        elif self.user is not None:
            security.apply_client_auth(conf, self.user, self.password or "")
        return conf
