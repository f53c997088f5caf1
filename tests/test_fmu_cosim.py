"""``biped fmu cosim``: PendulumCart.fmu in lockstep with the DART biped (orchestrator/cosim.py).

One short co-simulation (6 s of walking in place, a push at 4 s) through the CLI,
with the FMU built from source into a temporary directory. Needs gcc.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import shutil

import pytest

from orchestrator.commands import fmu as cli
from orchestrator.cosim import DIVERGED_RAD, CosimConfig

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cosim")
    parser = argparse.ArgumentParser()
    cli.configure(parser)
    args = parser.parse_args(["cosim", "--json", "--duration", "6", "--push", "0.8@4", "--out",
                              str(tmp / "PendulumCart.fmu"), "--out-dir", str(tmp / "figs")])
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(args) == 0
    return json.loads(out.getvalue())


def test_report_is_finite_and_complete(report):
    for key in ("rmse_rad", "rmse_deg", "rmse_after_push_deg", "corr"):
        assert math.isfinite(report[key]), key
        assert math.isfinite(report["anchored"][key]), key
    assert report["rmse_deg"] == pytest.approx(math.degrees(report["rmse_rad"]))
    assert report["input"] == "support" and report["l"] == 0.45 and report["d"] == 0.0
    assert report["duration"] == 6.0 and report["push"]["impulse"] == 0.8 and report["fall"] is None
    assert report["per_step"]["n"] >= 8 and report["per_step"]["after_push"]["n"] >= 3


def test_figure_is_a_png(report):
    with open(report["figure"], "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_free_running_pendulum_diverges_and_anchoring_holds_it(report):
    # an inverted pendulum driven open loop by the measured input runs away within about a second
    assert report["diverged_after_s"] is not None and report["diverged_after_s"] < 1.5
    assert report["rmse_rad"] > DIVERGED_RAD
    # re-initialised at every support exchange it stays within a few degrees and follows the pitch
    assert report["anchored"]["rmse_deg"] < 0.2 * report["rmse_deg"]
    assert report["anchored"]["rmse_deg"] < 10.0
    assert report["anchored"]["corr"] > 0.3


def test_config_validation():
    with pytest.raises(ValueError):
        CosimConfig(input="knee")
    with pytest.raises(ValueError):
        CosimConfig(l=0.0)
    with pytest.raises(ValueError):
        CosimConfig(start=7.0, duration=6.0)
