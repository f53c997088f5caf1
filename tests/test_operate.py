"""`biped walk | push | reset | status` on a running stack (real router and services on 127.0.0.1)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
import zenoh

from interfaces import FallEvent, GroundTruth, decode, keys, mode_services
from orchestrator.stack import LocalStack

pytestmark = pytest.mark.integration


def biped(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], env=env, capture_output=True,
                          text=True, timeout=60)


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def test_an_operator_walks_pushes_and_resets_a_running_robot(tmp_path, private_config):
    config = private_config("op")
    env = {**os.environ, "BIPED_ZENOH_CONNECT": config.endpoints[0], "BIPED_ROBOT": "op"}
    truth: list[GroundTruth] = []
    falls: list[FallEvent] = []
    # the stack walks under analytic from its start, as compose's does (BIPED_MODE); the switch from open loop
    # is tests/test_mode_switch.py's
    with LocalStack(config, mode_services("analytic"), tmp_path, {"BIPED_MODE": "analytic"}) as stack:
        session = zenoh.open(config.zenoh_config("client"))
        sub = session.declare_subscriber(keys.truth("op"), lambda s: truth.append(decode(s.payload.to_bytes(),
                                                                                           GroundTruth)))
        fall_sub = session.declare_subscriber(keys.fall("op"), lambda s: falls.append(decode(s.payload.to_bytes(),
                                                                                              FallEvent)))
        try:
            sent_at = truth[-1].tick if truth else None
            walk = biped(env, "walk", "--mode", "analytic", "--step-size", "0.05", "--json")
            assert walk.returncode == 0, walk.stderr
            assert json.loads(walk.stdout) == {"robot": "op", "mode": "analytic", "step_size": [0.05, 0.0, 0.0],
                                               "learning": True}
            start, deadline = len(truth), time.monotonic() + 30
            while not (len(truth) > start + 10 and truth[-1].com[0] - truth[start].com[0] > 0.1):
                if time.monotonic() > deadline:
                    plant = json.loads(biped(env, "status", "--json").stdout)["health"]["plant"]
                    fell = "; ".join(f"fell at tick {f.tick}: {f.reason} ({f.detail})" for f in falls) or "no fall"
                    pytest.fail(f"the robot did not walk 0.1 m forward in 30 s: plant {plant['info']['state']}, "
                                f"walk sent near tick {sent_at}, answered by tick {truth[start - 1].tick if start else None}, "
                                f"{fell}, {len(truth) - start} ground truths, {plant['deadline_misses']} deadline misses")
                time.sleep(0.1)

            push = biped(env, "push", "1.0", "--json")
            assert push.returncode == 0, push.stderr
            applied = json.loads(push.stdout)
            assert applied["applied_tick"] == applied["planned_tick"] and applied["impulse"] == 1.0
            assert applied["direction"] == [1.0, 0.0]

            reset = biped(env, "reset", "--seed", "4", "--json")
            assert reset.returncode == 0, reset.stderr
            assert json.loads(reset.stdout)["episode"] >= 1

            status = json.loads(biped(env, "status", "--json").stdout)
            for controller in ("estimation", "analytic", "motion"):  # each holds the walk command
                assert status["health"][controller]["info"]["command"] == "analytic 0.05,0,0 learning on"
            plant = status["health"]["plant"]
            assert plant["info"]["plant"] == "sim" and plant["info"]["state"] == "upright"
            assert plant["info"]["episode"] == str(json.loads(reset.stdout)["episode"])
            assert plant["tick_rate"] > 10.0
            assert "sim, upright" in biped(env, "status").stdout

            refused = one_line_error(biped(env, "push", "30", "--timeout", "3"))  # above max_push_impulse
            assert refused.startswith("biped push: op did not apply the push within 3 s")
            status = json.loads(biped(env, "status", "--json").stdout)
            assert status["health"]["plant"]["rejected"][keys.push("op")] == {"push_limit": 1}
            assert one_line_error(biped(env, "walk", "--mode", "analytic", "--step-size", "0.4")) == (
                "biped walk: --step-size: step size x 0.4 beyond the robot's reach 0.25")
            ghost = {**env, "BIPED_ROBOT": "ghost"}  # the router runs, no stack of that robot
            assert one_line_error(biped(ghost, "walk", "--mode", "analytic", "--timeout", "2")) == (
                "biped walk: the motion service of ghost does not hold the command 'analytic 0,0,0 learning on' "
                "after 2 s: is it running?")
        finally:
            sub.undeclare()
            fall_sub.undeclare()
            session.close()
        assert all(p.poll() is None for p in stack.processes.values())
    nobody = {**env, "BIPED_ZENOH_CONNECT": "tcp/127.0.0.1:1"}
    assert one_line_error(biped(nobody, "reset", "--timeout", "2")).startswith(
        "biped reset: cannot open a session to tcp/127.0.0.1:1")
