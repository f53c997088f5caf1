"""Shared fixtures: a private router on a free 127.0.0.1 port, real service processes; the Docker tests'
service image, built in the background while the other tests run."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from orchestrator.stack import endpoint_reachable
from services.runtime import RuntimeConfig


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


ROOT = Path(__file__).resolve().parents[1]
DOCKER_TESTS = "test_docker.py"  # they need the service image, and run last
SERVICE_IMAGE = "biped:test"


class ImageBuild:
    """``make docker-image`` (the service image from local parts, minutes on a fresh machine) started in the
    background when the session collects the Docker tests, so that it runs while the others do: at nice 19,
    its build containers at the lowest CPU weight, so that the tests that run meanwhile keep the CPU."""

    def __init__(self, image: str) -> None:
        self.log = Path(tempfile.mkstemp(prefix="biped-image-", suffix=".log")[1])
        self.started, self.took = time.monotonic(), None
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen(["nice", "-n", "19", "make", "-s", "-C", str(ROOT), "docker-image",
                                          f"IMAGE={image}", "DOCKER_BUILD_FLAGS=--cpu-shares=2"],
                                         stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self._timer = threading.Thread(target=self._time, name="image-build", daemon=True)
        self._timer.start()

    def _time(self) -> None:
        """Notes when the build ended (``wait`` may be called long after)."""
        self.proc.wait()
        self.took = time.monotonic() - self.started

    def wait(self, timeout: float) -> float:
        """Seconds the build took; AssertionError with the end of its log if it failed or outlasted ``timeout``."""
        self._timer.join(max(0.0, self.started + timeout - time.monotonic()))
        if self._timer.is_alive():
            self.stop()
            raise AssertionError(f"make docker-image did not finish within {timeout:.0f} s: "
                                 f"{self.log.read_text()[-2000:]}")
        assert self.proc.returncode == 0, f"make docker-image failed: {self.log.read_text()[-3000:]}"
        return self.took

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


IMAGE_BUILD = pytest.StashKey[ImageBuild]()


def pytest_collection_modifyitems(config, items) -> None:
    """The Docker tests go last, in file order, and their image starts building now."""
    docker = [i for i in items if i.path.name == DOCKER_TESTS]
    if not docker:
        return
    items[:] = [i for i in items if i.path.name != DOCKER_TESTS] + docker
    if not config.option.collectonly and any(i.get_closest_marker("skip") is None for i in docker):
        config.stash[IMAGE_BUILD] = ImageBuild(SERVICE_IMAGE)


def pytest_unconfigure(config) -> None:
    if (build := config.stash.get(IMAGE_BUILD, None)) is not None:
        build.stop()


def wait_until(condition, timeout: float, every: float = 0.05):
    """``condition()``'s first truthy value within ``timeout`` s, polled every ``every`` s; else its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if value := condition():
            return value
        time.sleep(every)
    return condition()


def seconds_until(condition, timeout: float, every: float = 0.01) -> float | None:
    """Seconds until ``condition()`` held (a detection time), or None if it did not within ``timeout`` s."""
    t0 = time.monotonic()
    return time.monotonic() - t0 if wait_until(condition, timeout, every) else None


@pytest.fixture
def bus(tmp_path: Path):
    """A real router process on a free port; yields its RuntimeConfig (robot 'rt')."""
    config = RuntimeConfig(endpoints=(f"tcp/127.0.0.1:{free_port()}",), robot="rt")
    env = {**os.environ, "BIPED_ZENOH_CONNECT": config.endpoints[0], "BIPED_ROBOT": config.robot,
           "BIPED_RUN_DIR": str(tmp_path)}
    router = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "router"], env=env,
                              stdout=open(tmp_path / "router.log", "wb"), stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 15
    while not endpoint_reachable(config.endpoints[0]):
        assert router.poll() is None and time.monotonic() < deadline, "router did not start"
        time.sleep(0.05)
    procs: list[subprocess.Popen] = []

    def spawn(*argv: str) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, *argv], env=env, stdout=open(tmp_path / f"p{len(procs)}.log", "wb"),
                             stderr=subprocess.STDOUT)
        procs.append(p)
        return p

    config_env = (config, env, spawn)
    yield config_env
    for p in [*procs, router]:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=5)


@pytest.fixture(scope="session")
def private_config():
    """Factory: a RuntimeConfig on a free 127.0.0.1 port (the stack starts its own router there)."""
    return lambda robot: RuntimeConfig(endpoints=(f"tcp/127.0.0.1:{free_port()}",), robot=robot)


# ------------------------------------------------------------------ tiny campaign files
#: the smallest campaign the end-to-end tests run: one open-loop worker, a push every ~2.2 s of plant time
#: after a 5.5 s start-up (the CPG's stand + ramp), 0.5 N s survived and 5 N s not
TINY_CAMPAIGN = {
    "name": "t", "modes": ["open_loop"], "seed": 3,
    "walk": {"startup": 5.5},
    "push": {"count": 4, "impulse": {"values": [0.5, 5.0]}, "window": 1.5, "settle": 2.0, "jitter": 0.4},
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {v!r}")


def _merged(base: dict, fields: dict) -> dict:
    """``base`` with ``fields`` merged in, tables (dicts) key by key; a value None removes the key."""
    out = dict(base)
    for k, v in fields.items():
        if v is None:
            out.pop(k, None)
        elif isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merged(out[k], v)
        else:
            out[k] = v
    return out


def campaign_toml(**fields) -> str:
    """The TOML text of TINY_CAMPAIGN with ``fields`` merged in (``push={"count": 6}`` changes one key of
    [push]; ``walk=None`` drops [walk]). Top-level tables are [sections], the tables of [params] are
    [params.<name>] sections, any other table is inline (``impulse = { values = [0.5, 5.0] }``)."""
    c = _merged(TINY_CAMPAIGN, fields)
    lines = [f"{k} = {_toml_value(v)}" for k, v in c.items() if not isinstance(v, dict)]

    def section(name: str, table: dict, subsections: bool) -> None:
        own = [f"{k} = {_toml_value(v)}" for k, v in table.items() if not (subsections and isinstance(v, dict))]
        if own or not table:
            lines.extend([f"[{name}]", *own])
        for k, v in table.items():
            if subsections and isinstance(v, dict):
                section(f"{name}.{k}", v, True)

    for k, v in c.items():
        if isinstance(v, dict):
            section(k, v, subsections=k == "params")
    return "\n".join(lines) + "\n"


@pytest.fixture
def tiny_campaign(tmp_path: Path):
    """Factory: ``tiny_campaign(**fields)`` writes campaign_toml(**fields) to ``tmp_path/c.toml`` (or
    ``tiny_campaign(file_name, **fields)``) and returns its path; ``tiny_campaign.text(**fields)`` is the text."""
    def write(file_name: str = "c.toml", /, **fields) -> Path:
        path = tmp_path / file_name
        path.write_text(campaign_toml(**fields))
        return path

    write.text = campaign_toml
    return write
