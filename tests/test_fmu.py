"""Pendulum-cart model (model/pendulum_cart.py) and its FMU (plant/fmu/src, build, check).

The FMU is built once from source into a temporary directory; every FMU test
uses that build. Needs gcc (the FMU is native C).
"""

from __future__ import annotations

import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from plant.fmu import build as fmu_build
from plant.fmu import check as fmu_check
from model.pendulum_cart import (
    PendulumCartParams,
    capture_point,
    cart_force,
    derivatives,
    energy,
    linear_solution,
    linearize,
    omega,
    step_correction,
)
from plant.fmu.reference import simulate

P = PendulumCartParams()
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")


# ------------------------------------------------------------ Python model

def test_defaults_and_validation():
    assert (P.l, P.m, P.M, P.g, P.d) == (0.45, 4.0, 2.5, 9.81, 0.0)
    assert omega(P) == pytest.approx(math.sqrt(9.81 / 0.45))
    for bad in ({"l": 0.0}, {"m": -1.0}, {"g": float("nan")}, {"d": -0.1}):
        with pytest.raises(ValueError):
            PendulumCartParams(**bad)


def test_signs_forward_cart_acceleration_tips_pendulum_backward():
    ds = derivatives([0.0, 0.0, 0.0, 0.0], 1.0, P)
    assert ds[3] == pytest.approx(-1.0 / P.l)
    tr = simulate(P, [0.0, 0.3], lambda t: 1.0, (0.0, 0.0, 0.0, 0.0))
    assert tr.theta[-1] < 0 and tr.theta_dot[-1] < 0 and tr.v[-1] == pytest.approx(0.3)
    # leaning forward without input falls forward
    tr = simulate(P, [0.0, 0.3], lambda t: 0.0, (0.0, 0.0, 0.01, 0.0))
    assert tr.theta[-1] > 0.01
    # the lean a/g balances a constant acceleration
    assert derivatives([0, 0, math.atan(1.0 / P.g), 0], 1.0, P)[3] == pytest.approx(0.0, abs=1e-12)


def test_small_angle_linear_solution_matches_nonlinear():
    t = np.linspace(0.0, 1.0, 51)
    for params in (P, PendulumCartParams(l=0.3, d=0.05)):
        a, th0, thd0 = 1e-5, 2e-6, -1e-6
        tr = simulate(params, t, lambda _t: a, (0.0, 0.0, th0, thd0))
        th_lin, thd_lin = linear_solution(t, th0, thd0, a, params)
        scale = np.max(np.abs(tr.theta))
        assert np.max(np.abs(tr.theta - th_lin)) < 1e-6 * scale
        assert np.max(np.abs(tr.theta_dot - thd_lin)) < 1e-6 * np.max(np.abs(tr.theta_dot))
    # and departs from it at large angles (the model is really nonlinear)
    tr = simulate(P, t, lambda _t: 0.0, (0.0, 0.0, 0.3, 0.0))
    assert abs(tr.theta[-1] - linear_solution(1.0, 0.3, 0.0, 0.0, P)[0]) > 0.1


def test_linear_solution_closed_form_and_linearization():
    w = omega(P)
    th, thd = linear_solution(0.7, 0.02, 0.1, 0.5, P)
    ap = 0.5 / P.g
    assert th == pytest.approx(ap + (0.02 - ap) * math.cosh(w * 0.7) + 0.1 / w * math.sinh(w * 0.7))
    A, B = linearize(P)
    expected_A = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, P.g / P.l, 0]])
    np.testing.assert_allclose(A, expected_A)
    np.testing.assert_allclose(B.ravel(), [0, 1, 0, -1 / P.l])
    # Jacobian against central differences at a non-trivial point
    params = PendulumCartParams(d=0.1)
    s0, a0, h = np.array([0.1, 0.2, 0.3, -0.4]), 0.7, 1e-6
    A, B = linearize(params, s0, a0)
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        fd = (derivatives(s0 + e, a0, params) - derivatives(s0 - e, a0, params)) / (2 * h)
        np.testing.assert_allclose(A[:, j], fd, atol=1e-8)
    fd = (derivatives(s0, a0 + h, params) - derivatives(s0, a0 - h, params)) / (2 * h)
    np.testing.assert_allclose(B.ravel(), fd, atol=1e-8)


def test_energy_conserved_without_damping_and_dissipated_with():
    t = np.linspace(0.0, 3.0, 301)
    x0 = (0.0, 0.5, 2.5, 1.0)  # swinging through the hanging position, big angles
    tr = simulate(P, t, lambda _t: 0.0, x0)
    e = np.array([energy(s, P) for s in tr.states])
    assert np.max(np.abs(e - e[0])) < 1e-9 * abs(e[0])
    damped = PendulumCartParams(d=0.05)
    tr = simulate(damped, t, lambda _t: 0.0, x0)
    e = np.array([energy(s, damped) for s in tr.states])
    assert np.all(np.diff(e) <= 1e-12) and e[-1] < e[0] - 0.1


def test_force_input_variant_reproduces_acceleration_run():
    t = np.linspace(0.0, 0.8, 81)

    def a_of_t(time):
        return 0.8 * math.sin(5.0 * time)

    params = PendulumCartParams(d=0.02)
    x0 = (0.0, 0.1, 0.05, -0.2)
    acc = simulate(params, t, a_of_t, x0)
    # the force that realises a(t) along the acceleration-driven trajectory
    dense = np.linspace(0.0, 0.8, 8001)
    tr = simulate(params, dense, a_of_t, x0)
    forces = np.array([cart_force(s, a_of_t(tt), params) for s, tt in zip(tr.states, dense)])
    frc = simulate(params, t, lambda time: float(np.interp(time, dense, forces)), x0, input_is_force=True)
    np.testing.assert_allclose(frc.theta, acc.theta, atol=1e-6)
    np.testing.assert_allclose(frc.v, acc.v, atol=1e-6)


def test_capture_point_and_step_correction():
    h = P.l
    w = math.sqrt(P.g / h)
    assert capture_point(0.0, 0.0, P) == 0.0
    th, thd = 0.1, 0.3
    expected = h * math.tan(th) + h * thd / math.cos(th) ** 2 / w
    assert capture_point(th, thd, P) == pytest.approx(expected)
    # leaning forward at step end -> longer step; backward -> shorter
    assert step_correction(0.05) > 0 > step_correction(-0.05)
    assert step_correction(0.0, 0.2) > 0
    # first order: dS = h theta + (h/omega) theta_dot
    assert step_correction(1e-4, 2e-4) == pytest.approx(h * 1e-4 + h / w * 2e-4, rel=1e-6)
    # meaning: a LIPM (x'' = omega^2 (x - p)) with the pivot moved to xi comes to rest over it
    x, v = h * math.tan(th), h * thd / math.cos(th) ** 2
    p = capture_point(th, thd, P)
    t = 2.0
    c1, c2 = 0.5 * (x - p + v / w), 0.5 * (x - p - v / w)
    assert abs(c1) < 1e-12  # no divergent component left
    assert abs(c2 * math.exp(-w * t)) < 1e-3 * abs(c2)  # x(t) - p decays to 0


# ------------------------------------------------------------------- FMU

@pytest.fixture(scope="module")
def fmu(tmp_path_factory) -> Path:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    return fmu_build.build_fmu(tmp_path_factory.mktemp("fmu") / "PendulumCart.fmu")


@pytest.fixture(scope="module")
def unzipped(fmu, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("unzipped")
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(out)
    return out


@needs_gcc
def test_fmu_layout_and_validation(fmu):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []
    names = set(zipfile.ZipFile(fmu).namelist())
    assert {"modelDescription.xml", "binaries/linux64/PendulumCart.so", "sources/buildDescription.xml",
            "sources/pendulum_cart.c", "sources/pendulum_cart.h", "sources/fmi2_pendulum_cart.c"} <= names
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "2.0" and md.modelExchange and md.coSimulation
    assert md.numberOfContinuousStates == 4
    assert md.coSimulation.canInterpolateInputs
    variables = {v.name: v for v in md.modelVariables}
    for name, value in P.as_dict().items():
        assert variables[name].causality == "parameter" and float(variables[name].start) == value
    assert variables["a"].causality == "input" and variables["a"].unit == "m/s2"
    assert all(v.unit for v in md.modelVariables)
    assert md.defaultExperiment.stopTime == "1.0"


@needs_gcc
def test_fmu_c_defaults_equal_python_defaults(fmu):
    assert set(fmu_check.check_defaults(fmu).values()) == {0.0}


@needs_gcc
@pytest.mark.parametrize("profile", fmu_check.PROFILES, ids=lambda p: p.name)
def test_fmu_cosimulation_matches_python(unzipped, profile):
    result = fmu_check.run_cs(unzipped, profile)
    assert result["max_err"] <= fmu_check.CS_TOL
    assert abs(result["theta_end"]) > 0.05  # the profile really moved the pendulum


@needs_gcc
@pytest.mark.parametrize("profile", fmu_check.PROFILES, ids=lambda p: p.name)
def test_fmu_model_exchange_matches_python(fmu, profile):
    result = fmu_check.run_me(fmu, profile)
    assert result["max_err"] <= fmu_check.ME_TOL
    # the held input is a faithful version of the continuous profile
    assert result["max_err_vs_continuous_input"] <= 1e-4


@needs_gcc
def test_fmu_directional_derivatives_and_output_derivatives(unzipped):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Model, FMU2Slave

    md = read_model_description(str(unzipped))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    params = PendulumCartParams(l=0.35, d=0.03)
    s0, a0 = np.array([0.1, 0.2, 0.3, -0.4]), 0.7
    model = FMU2Model(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier="PendulumCart", instanceName="jac")
    model.instantiate()
    model.setupExperiment(startTime=0.0)
    model.setReal([vr[k] for k in ("l", "d", "x", "v", "theta", "theta_dot", "a")], [0.35, 0.03, *s0, a0])
    model.enterInitializationMode()
    model.exitInitializationMode()
    model.enterContinuousTimeMode()
    knowns = [vr[k] for k in ("x", "v", "theta", "theta_dot", "a")]
    A, B = linearize(params, s0, a0)
    J_expected = np.hstack([A, B])
    ders = [vr[k] for k in ("der(x)", "der(v)", "der(theta)", "der(theta_dot)")]
    for j, known in enumerate(knowns):
        col = model.getDirectionalDerivative(ders, [known], [1.0])
        np.testing.assert_allclose(col, J_expected[:, j], atol=1e-12)
    # F against a central difference of the Python cart_force
    h = 1e-6
    for j, known in enumerate(knowns):
        e = np.zeros(5)
        e[j] = h
        z = np.append(s0, a0)
        fd = (cart_force((z + e)[:4], (z + e)[4], params) - cart_force((z - e)[:4], (z - e)[4], params)) / (2 * h)
        assert model.getDirectionalDerivative([vr["F"]], [known], [1.0])[0] == pytest.approx(fd, abs=1e-6)
    np.testing.assert_allclose(model.getReal([vr["F"], vr["xi"]]),
                               [cart_force(s0, a0, params), capture_point(0.3, -0.4, params)], rtol=1e-14)
    model.terminate()
    model.freeInstance()

    # CS: d(theta)/dt from fmi2GetRealOutputDerivatives equals the theta_dot output
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier="PendulumCart", instanceName="od")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.setReal([vr["theta"]], [0.05])
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 0.1)
    dtheta = slave.getRealOutputDerivatives([vr["theta"]], [1])[0]
    assert dtheta == pytest.approx(slave.getReal([vr["theta_dot"]])[0], rel=1e-14)
    # FMU state save / restore
    state = slave.getFMUstate()
    slave.doStep(0.1, 0.1)
    after = slave.getReal([vr["theta"]])[0]
    slave.setFMUstate(state)
    serialized = slave.serializeFMUstate(state)
    slave.freeFMUstate(state)
    slave.doStep(0.1, 0.1)
    assert slave.getReal([vr["theta"]])[0] == after
    state2 = slave.deSerializeFMUstate(serialized)
    slave.setFMUstate(state2)
    slave.freeFMUstate(state2)
    slave.doStep(0.1, 0.1)
    assert slave.getReal([vr["theta"]])[0] == after
    slave.terminate()
    slave.freeInstance()


@needs_gcc
def test_fmu_rejects_wrong_guid_and_bad_parameters(unzipped):
    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(unzipped))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    wrong = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=str(unzipped),
                      modelIdentifier="PendulumCart", instanceName="bad")
    with pytest.raises(Exception):
        wrong.instantiate()
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier="PendulumCart", instanceName="p")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.setReal([vr["l"]], [-1.0])
    slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        slave.exitInitializationMode()
    slave.freeInstance()


@needs_gcc
def test_c_host_runs_fmu_without_python(fmu, tmp_path):
    result = fmu_check.run_c_host(fmu, tmp_path)
    assert result["status"] == "ok", result
    assert result["theta_err"] <= fmu_check.HOST_TOL
    assert result["final"]["t"] == pytest.approx(0.8)


@needs_gcc
def test_fmu_rebuilds_from_its_sources(fmu, tmp_path):
    assert fmu_check.rebuild_from_sources(fmu, tmp_path, fmu_check.PROFILES[0])["status"] == "ok"


@needs_gcc
def test_cli_build_and_check(tmp_path, monkeypatch, capsys):
    import argparse
    import json

    from orchestrator.commands import fmu as cli

    parser = argparse.ArgumentParser()
    cli.configure(parser)
    monkeypatch.chdir(tmp_path)
    assert cli.main(parser.parse_args(["build"])) == 0
    assert (tmp_path / "dist" / "PendulumCart.fmu").is_file()
    assert fmu_build.is_up_to_date(tmp_path / "dist" / "PendulumCart.fmu")
    capsys.readouterr()
    # the full check, without rebuilding; the report is JSON and passes
    monkeypatch.setattr(fmu_check, "PROFILES", fmu_check.PROFILES[:1])
    assert cli.main(parser.parse_args(["check", "--json", "--no-build"])) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["validate_messages"] == 0 and report["c_host"] == "ok"
    assert report["rebuilt"] is False and report["up_to_date"] is True  # built just before: not "built": false
