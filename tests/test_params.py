"""The parameter tree: resolution, --params values, the one-line errors, and the services' view of it."""

import json
import os
import subprocess
import sys

import pytest

from orchestrator import campaign as cf
from orchestrator.params import StackParams, overrides, resolve, to_builtins
from services.runtime.params import SECTIONS, ParamsError


def test_every_section_of_the_tree_is_known_to_the_services():
    assert SECTIONS == StackParams.__struct_fields__


def test_later_layers_win_field_by_field_in_nested_tables():
    p = resolve({"learner": {"eta": 0.3, "gradient": {"quiet_band": 0.01}}}, {"learner": {"gradient": {"h": 0.5}}})
    assert (p.learner.eta, p.learner.gradient.quiet_band, p.learner.gradient.h) == (0.3, 0.01, 0.5)
    assert p.cpg == StackParams().cpg and p.learner.gradient.g == StackParams().learner.gradient.g


def test_params_values_from_json_toml_and_json_files(tmp_path):
    assert overrides('{"sim": {"kp": 70.0}}') == {"sim": {"kp": 70.0}}
    (tmp_path / "p.toml").write_text("[sim]\nkp = 70.0\n[learner.gradient]\nlean_deadband = 0.02\n")
    (tmp_path / "p.json").write_text('{"sim": {"kp": 70.0}}')
    assert resolve(overrides(str(tmp_path / "p.toml"))).learner.gradient.lean_deadband == 0.02
    assert resolve(overrides(str(tmp_path / "p.json"))).sim.kp == 70.0
    for bad, message in (('{"simulation": {}}', "unknown sections"), (str(tmp_path / "none.toml"), "not a readable file"),
                         ("[1, 2]", "not a JSON object and not a readable file")):
        with pytest.raises(ParamsError, match=message):
            overrides(bad)
    with pytest.raises(ParamsError, match=r"^params.sim.kp: Expected `float` > 0.0"):
        resolve({"sim": {"kp": -1.0}})


def test_biped_params_prints_a_campaign_files_resolved_tree():
    out = subprocess.run([sys.executable, "-m", "orchestrator.cli", "params", "--campaign", "campaigns/fig5.toml",
                          "--json", "--params", '{"learner": {"eta": 0.2}}'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    expected = to_builtins(resolve(to_builtins(cf.load("campaigns/fig5.toml")[0].params), {"learner": {"eta": 0.2}}))
    assert json.loads(out.stdout) == expected
    assert expected["learner"]["gradient"]["timing_direction"] is True and expected["learner"]["capture_norm"] == 0.03
    assert expected["learner"]["eta"] == 0.2


@pytest.mark.parametrize("service", ["motion", "estimation", "analytic", "learning", "plant"])
def test_a_service_with_bad_parameters_exits_with_one_line(service):
    env = {**os.environ, "BIPED_PARAMS": '{"cpg": {"step_freq": "fast"}, "estimator": {"attitude_source": "gps"}, '
                                         '"capture_step": {"law": "magic"}, "learner": {"eta": 0}, '
                                         '"sim": {"latency_ticks": 1.5}}',
           "BIPED_ZENOH_CONNECT": "tcp/127.0.0.1:9"}  # never reached: the parameters are read first
    out = subprocess.run([sys.executable, "-m", "orchestrator.cli", "service", service], capture_output=True,
                         text=True, timeout=60, env=env)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"biped service {service}: BIPED_PARAMS: "), out.stderr
