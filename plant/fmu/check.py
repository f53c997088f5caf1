"""Checks of PendulumCart.fmu against the Python model (``biped fmu check``).

:func:`run_checks` builds the FMU if it is missing or stale and then

1. validates it with ``fmpy.validation.validate_fmu`` (must report 0 messages);
2. simulates every input profile of :data:`PROFILES` as Co-Simulation (driven
   step by step through fmpy's ``FMU2Slave`` with first-order input derivatives,
   communication step 1 ms, the FMU's internal RK4 step ``cs_step`` = 1e-4 s) and
   as Model Exchange (fmpy ``simulate_fmu`` with CVode, relative tolerance 1e-12,
   the input held on the 1 ms grid, see :func:`run_me`) and compares theta at
   every 1 ms sample with scipy ``solve_ivp`` (DOP853, rtol 1e-12) of
   :mod:`model.pendulum_cart` driven by the same input; limits 1e-6 rad (CS)
   and 1e-5 rad (ME);
3. reads the C defaults of every parameter from a fresh instance and compares
   them with :class:`~model.pendulum_cart.PendulumCartParams`;
4. builds ``tests/c_host/host.c`` with gcc (against the FMU's own sources/ header),
   runs it on the extracted FMU (dlopen, Co-Simulation, no Python involved) and
   compares its final state with the Python model;
5. recompiles the FMU's sources/ alone into a fresh binary and runs one profile
   with it (the FMU is rebuildable by other tools).

Profiles are piecewise linear in time (knots in :class:`Profile`). The CS driver
sets, at every communication point, a(t_c+) and the slope of the segment ahead,
and the knots are communication points, so the FMU sees exactly the continuous
a(t) of the reference. Profile duration is 1 s: an unstabilised inverted pendulum
multiplies any error by up to cosh(omega t) = 53 over that time.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from plant.fmu import build as fmu_build
from model.pendulum_cart import PendulumCartParams
from plant.fmu.reference import simulate

CS_TOL = 1e-6  # rad
ME_TOL = 1e-5  # rad
HOST_TOL = 1e-6  # rad
OUTPUT_INTERVAL = 1e-3  # s
ME_RTOL = 1e-12
STOP_TIME = 1.0  # s
REPO_ROOT = Path(__file__).resolve().parents[2]
HOST_SOURCE = REPO_ROOT / "tests" / "c_host" / "host.c"


@dataclass(frozen=True)
class Profile:
    """A piecewise-linear cart acceleration a(t) (m/s^2) through the knots (times s, values m/s^2)."""

    name: str
    times: tuple[float, ...]
    values: tuple[float, ...]
    x0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    params: PendulumCartParams = field(default_factory=PendulumCartParams)
    description: str = ""

    @cached_property
    def _t(self) -> np.ndarray:
        return np.asarray(self.times, dtype=float)

    def a(self, t: float) -> float:
        """a(t); at a repeated knot (a jump) the right-hand value."""
        ts = self._t
        i = int(np.searchsorted(ts, t, side="right"))
        if i <= 0:
            return self.values[0]
        if i >= len(ts):
            return self.values[-1]
        t0, t1, v0, v1 = ts[i - 1], ts[i], self.values[i - 1], self.values[i]
        return v0 if t1 == t0 else v0 + (v1 - v0) * (t - t0) / (t1 - t0)

    def slope(self, t: float) -> float:
        """da/dt (m/s^3) of the segment that starts at or contains t (right derivative)."""
        ts = self._t
        i = int(np.searchsorted(ts, t, side="right"))
        if i <= 0 or i >= len(ts):
            return 0.0
        t0, t1 = ts[i - 1], ts[i]
        return 0.0 if t1 == t0 else (self.values[i] - self.values[i - 1]) / (t1 - t0)

    @property
    def breakpoints(self) -> list[float]:
        return sorted(set(self.times))

    def fmpy_input(self) -> np.ndarray:
        """Structured array for fmpy's ``input=``; every interior knot repeated (an input event)."""
        rows: list[tuple[float, float]] = []
        for k, (t, v) in enumerate(zip(self.times, self.values)):
            rows.append((t, v))
            interior = 0 < k < len(self.times) - 1
            repeated = (k > 0 and self.times[k - 1] == t) or (k + 1 < len(self.times) and self.times[k + 1] == t)
            if interior and not repeated:
                rows.append((t, v))
        return np.array(rows, dtype=[("time", np.float64), ("a", np.float64)])

    def held(self, points: list[float]) -> "Profile":
        """Piecewise-constant version: on each [t_k, t_k+1] the mean of a(t) there.

        ``points`` must contain every knot, so each interval lies on one linear
        piece and its mean is the value at the midpoint.
        """
        ts: list[float] = []
        vs: list[float] = []
        pts = sorted(set(points))
        for t0, t1 in zip(pts[:-1], pts[1:]):
            v = self.a(0.5 * (t0 + t1))
            ts += [t0, t1]
            vs += [v, v]
        return Profile(f"{self.name}-held", tuple(ts), tuple(vs), self.x0, self.params, self.description)

    def grid(self, interval: float = OUTPUT_INTERVAL) -> list[float]:
        """The regular output grid on [0, STOP_TIME] plus every interior knot."""
        n = int(round(STOP_TIME / interval))
        pts = {round(k * interval, 12) for k in range(n + 1)}
        return sorted(pts | {t for t in self.times if 0.0 < t < STOP_TIME})

    def start_values(self) -> dict[str, float]:
        sv = dict(zip(("x", "v", "theta", "theta_dot"), self.x0))
        defaults = PendulumCartParams().as_dict()
        sv.update({k: v for k, v in self.params.as_dict().items() if v != defaults[k]})
        return sv


def _sampled(name: str, fn: Callable[[float], float], t0: float, t1: float, dt: float, **kw) -> Profile:
    n = int(round((t1 - t0) / dt))
    ts = [t0 + i * dt for i in range(n + 1)]
    return Profile(name, tuple(ts), tuple(fn(t) for t in ts), **kw)


def _push_profile() -> Profile:
    # a push from behind on the trunk: the legs lag, i.e. relative to the trunk
    # the cart decelerates hard for 50 ms, then the legs catch up (decay, 60 ms)
    ts = [0.0, 0.2, 0.2, 0.25]
    vs = [0.0, 0.0, -2.0, -2.0]
    for k in range(1, 376):  # 2 ms samples of the decay until 1.0 s
        t = round(0.25 + 0.002 * k, 12)
        ts.append(t)
        vs.append(-2.0 * math.exp(-(t - 0.25) / 0.06))
    return Profile("push", tuple(ts), tuple(vs), x0=(0.0, 0.3, -0.01, 0.0),
                   params=PendulumCartParams(l=0.40, d=0.05),
                   description="-2 m/s^2 for 50 ms from t = 0.2 s, then exponential decay (60 ms); l = 0.4, d = 0.05")


PROFILES: tuple[Profile, ...] = (
    Profile("step", (0.0, 0.1, 0.1, STOP_TIME), (0.0, 0.0, 0.15, 0.15),
            description="a jumps from 0 to 0.15 m/s^2 at t = 0.1 s"),
    Profile("ramp", (0.0, 0.1, 0.6, STOP_TIME), (0.0, 0.0, 0.2, 0.2), x0=(0.0, 0.0, 0.01, 0.0),
            description="a ramps 0 -> 0.2 m/s^2 over 0.1..0.6 s, theta0 = 0.01 rad"),
    _sampled("sine", lambda t: 0.6 * math.sin(2 * math.pi * 2.2 * t), 0.0, STOP_TIME, 0.002,
             x0=(0.0, 0.1, 0.005, 0.0), description="a = 0.6 sin(2 pi 2.2 t) m/s^2 sampled at 2 ms, theta0 = 0.005"),
    _push_profile(),
)


def _reference(profile: Profile, t: np.ndarray) -> np.ndarray:
    return simulate(profile.params, t, profile.a, profile.x0, breakpoints=profile.breakpoints).theta


def run_me(fmu: str | os.PathLike, profile: Profile) -> dict:
    """Model Exchange through fmpy's ``simulate_fmu`` (CVode) with an input table.

    fmpy's CVode right-hand side does not re-evaluate the input table: the input is
    set at each communication point and held until the next one, and CVode's
    multistep history runs on across those changes. So ME is driven with the
    profile's piecewise-constant version (:meth:`Profile.held`: the interval means
    on the 1 ms grid), written as a table with a jump at every grid point; each
    jump is an input event at which fmpy restarts CVode. The gate compares with
    the Python model driven by that same held input; the difference to the
    continuous profile is reported separately (``me_input_hold_effect``).
    """
    from fmpy import simulate_fmu

    held = profile.held(profile.grid())
    t0 = time.perf_counter()
    res = simulate_fmu(
        str(fmu),
        fmi_type="ModelExchange",
        solver="CVode",
        relative_tolerance=ME_RTOL,
        start_values=profile.start_values(),
        input=held.fmpy_input(),
        output=["theta", "theta_dot", "x", "v"],
        start_time=0.0,
        stop_time=STOP_TIME,
        output_interval=OUTPUT_INTERVAL,
    )
    wall = time.perf_counter() - t0
    t_out, idx = np.unique(res["time"], return_index=True)  # events are recorded twice
    out = _compare(held, t_out, res["theta"][idx], wall)
    out["max_err_vs_continuous_input"] = _compare(profile, t_out, res["theta"][idx], wall)["max_err"]
    return out


def run_cs(unzipdir: str | os.PathLike, profile: Profile) -> dict:
    """Co-Simulation of an extracted FMU, driven step by step through fmpy's FMU2Slave.

    Communication points are the 1 ms output grid plus every knot of the profile.
    At each point the input value a(t_c+) and the slope of the segment ahead are
    set (fmi2SetReal, fmi2SetRealInputDerivatives), so the FMU sees the exact
    piecewise-linear a(t). (fmpy's own ``simulate_fmu(..., set_input_derivatives=True)``
    cannot be used: fmpy 0.3.32 sizes its derivative buffer wrongly and raises.)
    """
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=f"cs-{profile.name}")
    t_start = time.perf_counter()
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=0.0, stopTime=STOP_TIME)
        start = profile.start_values()
        slave.setReal([vr[k] for k in start], list(start.values()))
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        points = profile.grid()
        times, thetas = [0.0], [slave.getReal([vr["theta"]])[0]]
        for t0, t1 in zip(points[:-1], points[1:]):
            slave.setReal([vr["a"]], [profile.a(t0)])
            slave.setRealInputDerivatives([vr["a"]], [1], [profile.slope(t0)])
            slave.doStep(currentCommunicationPoint=t0, communicationStepSize=t1 - t0)
            times.append(t1)
            thetas.append(slave.getReal([vr["theta"]])[0])
        slave.terminate()
    finally:
        slave.freeInstance()
    return _compare(profile, np.array(times), np.array(thetas), time.perf_counter() - t_start)


def _compare(profile: Profile, t: np.ndarray, theta: np.ndarray, wall: float) -> dict:
    err = np.abs(theta - _reference(profile, t))
    return {"max_err": float(err.max()), "theta_end": float(theta[-1]), "samples": int(t.size),
            "wall_s": round(wall, 3)}


def check_defaults(fmu: str | os.PathLike) -> dict[str, float]:
    """Parameter values of a fresh C instance minus the Python defaults (all must be 0)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    unzip = extract(str(fmu))
    try:
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName="defaults")
        slave.instantiate()
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        py = PendulumCartParams().as_dict()
        values = slave.getReal([vrs[k] for k in py])
        slave.freeInstance()
        starts = {v.name: float(v.start) for v in md.modelVariables if v.name in py}
        return {k: max(abs(c - py[k]), abs(starts[k] - py[k])) for k, c in zip(py, values)}
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def run_c_host(fmu: str | os.PathLike, workdir: Path, cc: str = "gcc") -> dict:
    """Build and run tests/c_host/host.c on the extracted FMU; compare with Python."""
    fmu_dir = workdir / "fmu"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(fmu_dir)
    exe = workdir / "host"
    cmd = [cc, "-std=c99", "-O2", "-Wall", f"-I{fmu_dir / 'sources'}", f"-I{fmu_build.fmi2_include_dir()}",
           str(HOST_SOURCE), "-o", str(exe), "-ldl"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        return {"status": "build failed", "stderr": proc.stderr[-2000:]}
    theta0, theta_dot0, a, t_end, step = 0.02, -0.05, 0.1, 0.8, 0.01
    proc = subprocess.run([str(exe), str(fmu_dir.resolve()), str(t_end), str(step), str(theta0), str(theta_dot0),
                           str(a)], capture_output=True, text=True, timeout=30)
    if proc.returncode != 0:
        return {"status": f"exit {proc.returncode}", "stderr": proc.stderr[-2000:]}
    out = json.loads(proc.stdout)
    ref = simulate(PendulumCartParams(), [0.0, t_end], lambda _t: a, (0.0, 0.0, theta0, theta_dot0)).states[-1]
    got = np.array([out["x"], out["v"], out["theta"], out["theta_dot"]])
    err = float(abs(got[2] - ref[2]))
    return {"status": "ok" if err <= HOST_TOL else "mismatch", "theta_err": err, "final": out}


def rebuild_from_sources(fmu: str | os.PathLike, workdir: Path, profile: Profile) -> dict:
    """Compile only the FMU's sources/ into a new binary, swap it in, rerun a CS profile."""
    unzip = workdir / "rebuilt"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    sources = sorted((unzip / "sources").glob("*.c"))
    so = unzip / "binaries" / "linux64" / f"{fmu_build.MODEL_IDENTIFIER}.so"
    so.unlink()
    fmu_build.compile_shared(sources, so)
    result = run_cs(unzip, profile)
    return {"status": "ok" if result["max_err"] <= CS_TOL else "mismatch", "max_err": result["max_err"]}


def run_checks(fmu: str | os.PathLike = fmu_build.DEFAULT_OUT, build: bool = True) -> dict:
    """Run every check; returns the report (``report["ok"]`` tells pass/fail)."""
    from fmpy.validation import validate_fmu

    fmu = Path(fmu)
    rebuilt = False
    if build:
        fmu, rebuilt = fmu_build.ensure_built(fmu)
    problems = validate_fmu(str(fmu))
    # rebuilt: this check built it (it was missing or older than its sources); up_to_date: newer than them now
    report: dict = {"fmu": str(fmu), "rebuilt": rebuilt, "up_to_date": fmu_build.is_up_to_date(fmu),
                    "validate_messages": len(problems)}
    if problems:
        report["validate_problems"] = problems
    profiles: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="pcfmu-cs-") as unzip:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(unzip)
        cs_results = {p.name: run_cs(unzip, p) for p in PROFILES}
    for p in PROFILES:
        cs = cs_results[p.name]
        me = run_me(fmu, p)
        profiles[p.name] = {"description": p.description, "cs_max_err": cs["max_err"], "me_max_err": me["max_err"],
                            "me_input_hold_effect": me["max_err_vs_continuous_input"],
                            "theta_end": cs["theta_end"], "cs_wall_s": cs["wall_s"], "me_wall_s": me["wall_s"]}
    report["cs_max_err"] = max(v["cs_max_err"] for v in profiles.values())
    report["me_max_err"] = max(v["me_max_err"] for v in profiles.values())
    defaults = check_defaults(fmu)
    report["defaults_max_diff"] = max(defaults.values())
    with tempfile.TemporaryDirectory(prefix="pcfmu-check-") as tmp:
        host = run_c_host(fmu, Path(tmp))
        report["c_host"] = host["status"]
        report["c_host_theta_err"] = host.get("theta_err")
        if host["status"] != "ok":
            report["c_host_detail"] = host
        src = rebuild_from_sources(fmu, Path(tmp), PROFILES[-1])
        report["rebuild_from_sources"] = src["status"]
    report["profiles"] = profiles
    report["tolerances"] = {"cs": CS_TOL, "me": ME_TOL, "c_host": HOST_TOL, "me_rtol": ME_RTOL,
                            "output_interval": OUTPUT_INTERVAL}
    report["ok"] = bool(
        report["validate_messages"] == 0
        and report["cs_max_err"] <= CS_TOL
        and report["me_max_err"] <= ME_TOL
        and report["defaults_max_diff"] == 0.0
        and report["c_host"] == "ok"
        and report["rebuild_from_sources"] == "ok"
    )
    return report
