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
BIPED_ZENOH_LINKS          router                         'router': every session is a client of the
                                                          router (two hops per message); 'peer': each
                                                          service's session is a peer that connects to
                                                          the router, learns the others from its gossip
                                                          and links to them directly (one hop); not with
                                                          credentials (peer links bypass the router's ACL)
BIPED_ZENOH_PEER_LISTEN    tcp/127.0.0.1:0                where a peer listens for the other peers'
                                                          links (comma-separated; port 0: any free one)
=========================  =============================  ==========================

A config built field by field takes the three security variables and the two link variables
(they decide whether the router's ACL applies) from the environment unless given, so every
session of a process (and the processes it starts) agrees. Only a service's session (one with
a ``role``) becomes a peer; the orchestrator's and the administration's sessions stay clients.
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
DEFAULT_PEER_LISTEN = "tcp/127.0.0.1:0"
Timing = Literal["lockstep", "realtime"]
Links = Literal["router", "peer"]
LINKS: tuple[str, ...] = ("router", "peer")


def _env_path(name: str) -> Path | None:
    value = os.environ.get(name, "").strip()
    return Path(value) if value else None


def _env_list(name: str, default: str) -> tuple[str, ...]:
    return tuple(e.strip() for e in (os.environ.get(name, "").strip() or default).split(",") if e.strip())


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
    links: Links = dataclasses.field(default_factory=lambda: os.environ.get("BIPED_ZENOH_LINKS", "").strip() or "router")
    peer_listen: tuple[str, ...] = dataclasses.field(
        default_factory=lambda: _env_list("BIPED_ZENOH_PEER_LISTEN", DEFAULT_PEER_LISTEN))

    def __post_init__(self) -> None:
        if self.links not in LINKS:
            raise ValueError(f"BIPED_ZENOH_LINKS must be 'router' or 'peer', not {self.links!r}")
        if self.links == "peer" and self.secure:
            raise security.CredentialsError(
                "BIPED_ZENOH_LINKS=peer with credentials: peer links bypass the router's ACL; use links 'router'")

    @property
    def secure(self) -> bool:
        """Whether sessions authenticate (and a router enforces the ACL)."""
        return self.credentials is not None or self.user is not None

    def security_env(self) -> dict[str, str]:
        """The environment that gives a child process this config's credentials file ('' = none) and links."""
        return {"BIPED_ZENOH_CREDENTIALS": str(self.credentials or ""), "BIPED_ZENOH_LINKS": self.links,
                "BIPED_ZENOH_PEER_LISTEN": ",".join(self.peer_listen)}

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

        With ``links == "peer"`` a session with a ``role`` (a service's: Service passes its name) is a
        peer instead of a client: it connects to ``endpoints``, listens on ``peer_listen``, learns the
        other peers from the router's gossip and links to each directly (``peer_to_peer`` routing; the
        router forwards between two peers until they are linked), and answers its admin space
        ``@/<zid>/peer`` (read only; ``metadata``: the role and robot) so their links can be checked.

        With credentials a router admits only their users and enforces the ACL; a client logs in as
        ``role`` (default the orchestrator's) from the file, else as BIPED_ZENOH_USER. Raises
        security.CredentialsError (one line) for a bad file or unknown role."""
        if mode == "client" and role in security.SERVICE_ROLES and self.links == "peer":
            mode = "peer"
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        key = "listen/endpoints" if mode == "router" else "connect/endpoints"
        conf.insert_json5(key, json.dumps(list(self.endpoints)))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/link/tx/lease", str(self.lease_ms))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
        if mode == "router":
            conf.insert_json5("timestamping/enabled", '{"router": false}')
            # the router tells each peer where the others listen (the zenoh defaults, spelled out)
            conf.insert_json5("scouting/gossip/enabled", "true")
            conf.insert_json5("scouting/gossip/target", '{"router": ["router", "peer"]}')
            conf.insert_json5("routing/router/peers_failover_brokering", "true")
            if self.credentials is not None:
                security.apply_router_security(conf, self.credentials)
        elif mode == "peer":
            if self.secure:  # __post_init__ refuses links=peer with credentials; an explicit peer too
                raise security.CredentialsError("a peer session with credentials: peer links bypass the router's ACL")
            conf.insert_json5("listen/endpoints", json.dumps(list(self.peer_listen)))
            conf.insert_json5("connect/timeout_ms", '{"peer": 0}')  # as a client: no router, no session
            conf.insert_json5("connect/exit_on_failure", '{"peer": true}')
            conf.insert_json5("scouting/gossip/enabled", "true")
            conf.insert_json5("scouting/gossip/multihop", "false")
            conf.insert_json5("scouting/gossip/autoconnect", '{"peer": ["router", "peer"]}')
            conf.insert_json5("scouting/gossip/autoconnect_strategy",
                              '{"peer": {"to_router": "always", "to_peer": "greater-zid"}}')
            conf.insert_json5("routing/peer", '{"mode": "peer_to_peer"}')
            conf.insert_json5("adminspace", '{"enabled": true, "permissions": {"read": true, "write": false}}')
            conf.insert_json5("metadata", json.dumps({"name": role or "", "robot": self.robot}))
        elif self.credentials is not None:
            security.apply_client_auth(conf, *security.login(self.credentials, role or security.OPERATOR))
        elif self.user is not None:
            security.apply_client_auth(conf, self.user, self.password or "")
        return conf
