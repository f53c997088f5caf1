"""The deployment files say what the stack needs (no Docker Engine needed to check these)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_compose_router_is_the_zenoh_release_of_pyproject():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    pinned = next(re.fullmatch(r"eclipse-zenoh==([\d.]+)", d.split(";")[0].strip()) for d in deps if d.startswith("eclipse-zenoh"))
    assert pinned, "pyproject.toml must pin eclipse-zenoh exactly (the router image matches it)"
    images = re.findall(r"image:\s*eclipse/zenoh:(\S+)", (ROOT / "docker" / "docker-compose.yml").read_text())
    assert images == [pinned.group(1)]


def test_the_image_builds_on_a_pullable_base_or_a_local_one_and_leaves_the_venv_out():
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    assert "ARG BASE_IMAGE=python:3.11-slim" in dockerfile and "FROM ${BASE_IMAGE}" in dockerfile
    assert "libgl1" in dockerfile and "libx11-6" in dockerfile  # dartpy loads libGL.so.1 and libX11.so.6
    ignore = (ROOT / ".dockerignore").read_text().splitlines()
    assert "**" in ignore and not any(line.startswith("!.venv") for line in ignore)  # everything out but the sources


def test_every_service_has_a_healthcheck_a_restart_policy_and_its_login():
    compose = (ROOT / "docker" / "docker-compose.yml").read_text()
    assert re.search(r"^version:", compose, re.M), "docker-compose v1 needs the version key"
    for name in ("plant", "estimation", "analytic", "learning", "motion"):
        block = re.search(rf"^  {name}:\n((?:    .*\n)+)", compose, re.M).group(1)
        assert f'"services.runtime.health", "{name}"' in block, name
        assert f"secrets/{name}.env" in block, name
    assert "restart: unless-stopped" in compose and "learned-models:" in compose and "results:" in compose
