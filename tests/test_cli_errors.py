"""A user error is one line on stderr that says what and where, exit code 2, no traceback."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def biped(*argv: str, cwd: Path = REPO, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *argv], capture_output=True, text=True,
                          timeout=60, cwd=cwd, env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})})


@pytest.mark.parametrize("argv, needle", [
    (["service", "motion"], "biped service motion: cannot open a session to tcp/127.0.0.1:1"),
    (["campaign", "report", "runs/nonexistent"], "biped campaign: runs/nonexistent: no such folder"),
    (["demo", "--resume"], "biped demo: --resume: no earlier demo in runs/demo/"),
    (["trial", "--push", "3@"], "push '3@': expected IMPULSE@TIME"),
    (["campaign", "run", "nonexistent.toml"], "nonexistent.toml"),
    (["trial", "--params", "{bad"], "biped trial: --params: not JSON"),
    (["trial", "--params", "/nonexistent.toml"], "biped trial: --params: /nonexistent.toml: not a JSON object and not"),
    (["params", "--params", "{bad"], "biped params: --params: not JSON"),
    (["bench", "push_sweep", "--params", '{"nosuch": {}}'], "biped bench push_sweep: --params: unknown sections"),
    (["trial", "--duration", "-1"], "biped trial: argument --duration: '-1': expected a number > 0"),
    (["trial", "--seed", "-1"], "biped trial: argument --seed: '-1': expected a whole number >= 0"),
    (["campaign", "run", "campaigns/quick.toml", "--workers", "0"],
     "biped campaign run: argument --workers: '0': expected a whole number > 0"),
    (["bench", "ablation", "--models", "x", "--impulses", "4,a"],
     "biped bench ablation: argument --impulses: 'a': expected an impulse in [0, 100] N s"),
    (["bench", "headroom", "--delay", "-0.1"],
     "biped bench headroom: argument --delay: '-0.1': expected a finite number >= 0"),
    (["bench", "headroom", "--dt", "0,3"], "biped bench headroom: --dt: offsets are at most 2.0 in size"),
    (["bench", "push_sweep", "--impulses", ","],
     "biped bench push_sweep: argument --impulses: ',': expected at least one comma-separated value"),
    (["bench", "stall", "--stalls", "5,0"], "biped bench stall: argument --stalls: '0': expected a whole number > 0"),
    (["bench", "walk_check", "--step-sizes", "0.03,x"],
     "biped bench walk_check: argument --step-sizes: 'x': expected a finite number"),
    (["demo", "--bogus"], "biped demo: unrecognized arguments: --bogus"),
    (["bench", "lwpr", "--bogus"], "biped bench lwpr: unrecognized arguments: --bogus"),
])
def test_user_errors_are_one_line_with_exit_code_2(argv, needle, tmp_path):
    r = biped(*argv, cwd=tmp_path, env={"BIPED_ZENOH_CONNECT": "tcp/127.0.0.1:1"})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r
    assert "Traceback" not in r.stderr and needle in lines[-1], r.stderr
    assert len(lines) == 1, r.stderr
