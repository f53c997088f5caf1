"""Campaigns on a stack that is already up (`--attach`), its checks, and the walk command from the environment."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import time

import msgspec
import pytest

from conftest import free_port
from interfaces import mode_services
from orchestrator import campaign as campaign_file
from orchestrator.campaign_runner import CampaignFailed, survey_attached
from orchestrator.results import DB_NAME
from orchestrator.stack import LocalStack, endpoint_reachable
from services.runtime.command import startup_command
from services.runtime.params import ParamsError, digest

TINY = """name = "{name}"
modes = {modes}
seed = 5
workers = 1
[walk]
step_size = 0.0
startup = 2.0
[push]
count = {count}
impulse = {{ uniform = [0.5, 3.0] }}
direction = [1.0, 0.0]
duration = 0.1
window = 2.0
settle = 2.0
jitter = 0.3
{extra}"""


def campaign(tmp_path, modes=("open_loop", "analytic"), count=2, extra="", name="attached"):
    path = tmp_path / f"{name}.toml"
    path.write_text(TINY.format(name=name, modes=list(modes), count=count, extra=extra).replace("'", '"'))
    return path, campaign_file.load(path)[0]


def test_the_startup_command_comes_from_the_environment():
    assert startup_command({}).mode == "open_loop" and startup_command({}).step_size == [0.0, 0.0, 0.0]
    cmd = startup_command({"BIPED_MODE": "analytic", "BIPED_STEP_SIZE": "0.03,0.01", "BIPED_LEARNING": "0"})
    assert (cmd.mode, cmd.step_size, cmd.learning) == ("analytic", [0.03, 0.01, 0.0], False)
    for env, where in (({"BIPED_MODE": "fast"}, "BIPED_MODE"), ({"BIPED_STEP_SIZE": "a"}, "BIPED_STEP_SIZE"),
                       ({"BIPED_STEP_SIZE": "0.5"}, "BIPED_STEP_SIZE"), ({"BIPED_STEP_SIZE": "0,0,0,0"}, "BIPED_STEP_SIZE"),
                       ({"BIPED_LEARNING": "yes"}, "BIPED_LEARNING")):
        with pytest.raises(ParamsError, match=where):
            startup_command(env)


def test_a_params_digest_tells_parameters_apart():
    from services.analytic.capture_step import CaptureStepParams

    assert digest(CaptureStepParams()) == digest(msgspec.convert({}, CaptureStepParams))
    other = msgspec.structs.replace(CaptureStepParams(), com_offset_y=CaptureStepParams().com_offset_y + 0.001)
    assert digest(other) != digest(CaptureStepParams()) and len(digest(other)) == 16


@pytest.mark.integration
def test_a_campaign_attaches_to_a_running_stack_after_checking_it(tmp_path, private_config):
    """The stack's router and the campaign's are two routers joined (`biped router --join`), as on two hosts."""
    config = private_config("att")
    other = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "BIPED_ZENOH_CONNECT": other, "BIPED_ZENOH_CREDENTIALS": ""}
    with LocalStack(config, mode_services("analytic"), tmp_path / "stack"), \
            subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "router", "--listen", other,
                              "--join", config.endpoints[0]], env=env, stdout=subprocess.DEVNULL) as router:
        deadline = time.monotonic() + 15
        while not endpoint_reachable(other):
            assert router.poll() is None and time.monotonic() < deadline, "the second router did not start"
            time.sleep(0.05)
        path, c = campaign(tmp_path)
        assert survey_attached(c, ["att"], c.modes, config) == "attached att (sim plant, lockstep)"
        with pytest.raises(CampaignFailed, match="learned learn from zero"):
            survey_attached(c, ["att"], ["learned"], config)
        with pytest.raises(CampaignFailed, match="nobody: .*not alive"):
            survey_attached(c, ["att", "nobody"], c.modes, config)
        _, other = campaign(tmp_path, extra="[params.capture_step]\ncom_offset_y = 0.05\n", name="other")
        with pytest.raises(CampaignFailed, match="analytic runs other capture_step parameters"):
            survey_attached(other, ["att"], other.modes, config)

        out = tmp_path / "out"
        run = subprocess.run([sys.executable, "-m", "orchestrator.cli", "campaign", "run", str(path), "--attach", "att",
                              "--out", str(out)], env=env, capture_output=True, text=True, timeout=240)
        assert run.returncode == 0, run.stdout + run.stderr
        db = sqlite3.connect(out / DB_NAME)
        rows = db.execute("SELECT mode, push_index, valid FROM pushes ORDER BY mode, push_index").fetchall()
        backend = db.execute("SELECT backend FROM campaign").fetchone()[0]
        db.close()
        assert rows == [("analytic", 0, 1), ("analytic", 1, 1), ("open_loop", 0, 1), ("open_loop", 1, 1)]
        assert backend == "attached att (sim plant, lockstep)"

        refused = subprocess.run([sys.executable, "-m", "orchestrator.cli", "campaign", "run",
                                  str(tmp_path / "other.toml"), "--attach", "att", "--out", str(tmp_path / "o2")],
                                 env=env, capture_output=True, text=True, timeout=60)
        assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr
        assert "other capture_step parameters" in refused.stderr and not (tmp_path / "o2" / DB_NAME).exists()
        router.terminate()
