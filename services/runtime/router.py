"""An embedded Zenoh router: a Python session in router mode (no zenohd binary needed)."""

from __future__ import annotations

import json
import signal
import threading

import zenoh

from services.runtime.config import RuntimeConfig


def open_router(config: RuntimeConfig | None = None, join: tuple[str, ...] = ()) -> zenoh.Session:
    """A router-mode session listening on the configured endpoints, linked to the routers at ``join``
    (other hosts' routers: their stacks and this one's then share one bus)."""
    config = config or RuntimeConfig.from_env()
    conf = config.zenoh_config("router")
    if join:
        conf.insert_json5("connect/endpoints", json.dumps(list(join)))
    return zenoh.open(conf)


def run_router(config: RuntimeConfig | None = None, join: tuple[str, ...] = ()) -> None:
    """Run a router until SIGINT/SIGTERM."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_router(config, join)
    try:
        stop.wait()
    finally:
        session.close()
