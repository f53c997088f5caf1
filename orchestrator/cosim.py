"""Co-simulation of PendulumCart.fmu with the DART biped (``biped fmu cosim``).

Question: how well does the pendulum-cart model behind the learning gradient
(Missura & Behnke, *Online Learning of Bipedal Walking Stabilization*: a model
"that resembles the angular dynamics of a biped") predict the biped's trunk
pitch? The DART plant (:class:`plant.sim.service.SimPlant`, the plant service's
core) walks in place with the open-loop CPG (:class:`services.motion.service.MotionNode`,
mode ``open_loop``, the motion service's core) and the FMU runs beside it in
lockstep as FMI 2.0 Co-Simulation (fmpy's ``FMU2Slave``, as in
:mod:`plant.fmu.check`), one ``doStep`` of ``control_dt`` = 10 ms per control tick.

Lockstep (tick k, t_k = k * 10 ms)
----------------------------------
1. the CPG makes the joint targets of tick k from the sensor frame of tick k;
2. DART advances t_k -> t_k+1 (a queued push starts on its tick);
3. the input ``a`` is the mean horizontal acceleration over that interval of
   the chosen point, (v(t_k+1) - v(t_k)) / 10 ms projected on the heading
   (cos yaw, sin yaw, 0) at t_k; v is the world-frame linear velocity of the DART
   body frame, noise-free;
4. the FMU steps t_k -> t_k+1 with ``a`` held (fmi2SetReal, no input derivative).

A held mean acceleration makes the cart's velocity change over each step exactly
the measured one, which a sampled acceleration would not. The IMU alternative
(specific force rotated to world, minus gravity) measures the same mean for the
hip but adds sensor noise, and a 0.005 rad orientation error leaks
0.005 * 9.81 = 0.05 m/s^2 of gravity into ``a``; this comparison is about the
model, not the estimator, so the ground-truth velocities are used.

The input point (``input``)
---------------------------
``support`` (default): the support foot's frame origin (ankle-axis intersection,
4 cm above the sole); the support foot is the CPG's support label of tick k, so
the support exchange switches to the other foot's acceleration, never
differentiates a jump between the feet. This is the cart of the pendulum-cart
picture: the legs are the cart, the body above the support point the pendulum.
``hip``: the trunk origin (hip-joint plane centre). With position-controlled legs
the hip is held rigidly on the trunk, so the hip moves *with* the pendulum, not
under it: its acceleration is (to first order) the pendulum's own, and feeding it
as the cart acceleration turns cause and effect around (a push forward
accelerates the hip forward, the model then tips the trunk backward,
theta'' = -a/l). ``hip`` is kept to show that in numbers.

The compared angles
-------------------
Measured: theta_meas = trunk pitch - ``pitch_offset`` (rad; ground truth, + = lean
forward) and its rate, pitch_dot = cos(yaw) w_y - sin(yaw) w_x (w = world
angular velocity, exact for the Z-Y-X angles). The model's theta = 0 is "body
balanced over the pivot", which the CPG produces with the trunk pitched by its
``lean_pitch`` (0.05 rad, the default offset); the learning gradient removes the
same bias with its running reference xi_ref. The FMU starts at ``start`` (s, by
default the end of the CPG's standing phase) from (theta_meas, pitch_dot) there.

Two FMU instances run side by side on the same input:

* **free-running**: initialised once. An inverted pendulum amplifies every
  difference by exp(omega t) (omega = sqrt(g/l) = 4.7 1/s at l = 0.45 m), so it
  diverges within about a second; ``diverged_after_s`` is the time from
  ``start`` until |theta_fmu - theta_meas| first exceeds ``DIVERGED_RAD``.
* **anchored**: re-initialised (fmi2Reset, then the parameters and
  theta = theta_meas, theta_dot = pitch_dot set before initialisation; x, v
  restart at 0 and do not enter theta) at every support exchange after
  ``start``. Its value just before a re-initialisation is the per-step
  prediction theta_E from the state at the step start, the quantity the learning
  gradient relies on. The baseline ``hold`` predicts theta_E = theta at step
  start; a model worth using beats it.

Report (:func:`run`; angles in rad and deg, times in s)
-------------------------------------------------------
``rmse_rad``, ``rmse_deg``, ``corr``: free-running theta_fmu vs theta_meas at
every tick from ``start`` (to the end or the fall); ``rmse_after_push_deg`` the
same over (push, push + ``AFTER_PUSH``] (None without a push). ``anchored``: the
same four for the anchored instance. ``per_step``: over all full steps (``n``)
and (``after_push``) over the steps ending within ``AFTER_PUSH`` after the push,
the RMSE of the step-end prediction of the model (``rmse_deg``) and of ``hold``
(``hold_rmse_deg``), and ``change_corr``, the correlation of the predicted with
the measured change of theta over the step (does the model get the direction
and relative size of what a step does to the trunk?). Correlations are Pearson's r
of the two series (None if one is constant). ``fall``: None or the plant's fall
(reason, t); the comparison ends there. ``figure``: PNG overlay (top: trunk
pitch, free-running and anchored theta_fmu + ``pitch_offset``, support
exchanges and push marked; bottom: step-end prediction errors of the model and
of ``hold``), written to ``out_dir``.
"""

from __future__ import annotations

import math
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from interfaces import Push, WalkCommand
from interfaces.robot import CONTROL_DT
from orchestrator.trial import PushSpec
from plant.fmu import build as fmu_build
from model.pendulum_cart import PendulumCartParams
from plant.sim.config import SimConfig
from plant.sim.service import SimPlant
from services.motion.cpg import CPGParams
from services.motion.service import MotionNode

INPUTS = ("support", "hip")
DIVERGED_RAD = 0.1  # rad, |theta_fmu - theta_meas| that counts as diverged
AFTER_PUSH = 2.0  # s, window after the push onset
DEFAULT_OUT_DIR = Path("runs") / "cosim"


@dataclass(frozen=True)
class CosimConfig:
    """One co-simulation run (SI units, angles rad)."""

    duration: float = 14.0  # s of plant time from reset
    push: PushSpec | None = None  # impulse N s at s, from behind unless a direction is given
    seed: int = 0
    input: str = "support"  # "support" | "hip", see the module docstring
    l: float = PendulumCartParams().l  # m
    d: float = PendulumCartParams().d  # N m s/rad
    start: float = CPGParams().stand_time  # s, FMU start
    pitch_offset: float = CPGParams().lean_pitch  # rad, trunk pitch of the balanced posture

    def __post_init__(self) -> None:
        if self.input not in INPUTS:
            raise ValueError(f"input must be one of {INPUTS}, got {self.input!r}")
        if not 0.0 <= self.start < self.duration:
            raise ValueError(f"need 0 <= start < duration, got start={self.start}, duration={self.duration}")
        PendulumCartParams(l=self.l, d=self.d)  # validates l > 0, d >= 0


@dataclass
class Series:
    """Per-tick samples from ``start`` (t in s, angles in rad) and the step-end predictions."""

    t: list[float] = field(default_factory=list)
    theta_meas: list[float] = field(default_factory=list)
    theta_free: list[float] = field(default_factory=list)
    theta_anchored: list[float] = field(default_factory=list)
    exchanges: list[float] = field(default_factory=list)  # s, support exchanges (anchoring instants)
    step_end: list[tuple[float, float, float, float]] = field(default_factory=list)  # t_E, meas, model, hold


class _Pendulum:
    """One Co-Simulation instance of the FMU with the parameters l, d; (re)started from (theta, theta_dot)."""

    def __init__(self, unzipdir: str, name: str, l: float, d: float) -> None:
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(unzipdir)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.params = {"l": l, "d": d}
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate()
        self.fresh = True

    def start(self, t: float, theta: float, theta_dot: float) -> None:
        if not self.fresh:
            self.slave.reset()
        self.fresh = False
        values = {**self.params, "theta": theta, "theta_dot": theta_dot}
        self.slave.setupExperiment(startTime=t)
        self.slave.setReal([self.vr[k] for k in values], list(values.values()))
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def step(self, t: float, a: float) -> float:
        """Hold ``a`` over [t, t + CONTROL_DT]; returns theta at the end."""
        self.slave.setReal([self.vr["a"]], [a])
        self.slave.doStep(currentCommunicationPoint=t, communicationStepSize=CONTROL_DT)
        return self.slave.getReal([self.vr["theta"]])[0]

    def close(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()


def _measure(plant: SimPlant) -> tuple[float, float, float, np.ndarray]:
    """(pitch rad, pitch rate rad/s, yaw rad, linear velocities (3, 3) of trunk, left foot, right foot m/s)."""
    sim = plant.sim
    g = sim.ground_truth()
    _, pitch, yaw = g.trunk_rpy
    w = g.trunk_angvel
    rate = math.cos(yaw) * w[1] - math.sin(yaw) * w[0]
    vel = np.array([sim.trunk.getLinearVelocity(), *(f.getLinearVelocity() for f in sim.feet)])
    return float(pitch), float(rate), float(yaw), vel


def cosimulate(unzipdir: str, cfg: CosimConfig) -> tuple[Series, dict | None]:
    """Run the lockstep loop of the module docstring; returns the samples and the fall (or None)."""
    plant = SimPlant(SimConfig(), cfg.seed)
    motion = MotionNode()
    command = WalkCommand(tick=0, t=0.0, mode="open_loop")
    if cfg.push is not None:
        p = cfg.push
        plant.request_push(Push(tick=int(round(p.at / CONTROL_DT)), t=0.0, push_id=0, impulse=p.impulse,
                                direction=list(p.direction), duration=p.duration))
    free = _Pendulum(unzipdir, "cosim-free", cfg.l, cfg.d)
    anchored = _Pendulum(unzipdir, "cosim-anchored", cfg.l, cfg.d)
    series = Series()
    fall = None
    point = {"hip": lambda support: 0, "support": lambda support: 1 if support == "left" else 2}[cfg.input]
    k_start = int(round(cfg.start / CONTROL_DT))
    pitch, rate, yaw, vel = _measure(plant)
    last_support = None
    step_start: float | None = None
    try:
        for k in range(int(round(cfg.duration / CONTROL_DT))):
            t = k * CONTROL_DT
            targets = motion.tick(plant.sensor_frame(), command)
            event = plant.advance(np.asarray(targets.positions))
            pitch1, rate1, yaw1, vel1 = _measure(plant)
            i = point(targets.support)
            a = float(np.dot(vel1[i, :2] - vel[i, :2], (math.cos(yaw), math.sin(yaw)))) / CONTROL_DT
            theta = pitch - cfg.pitch_offset
            if k == k_start:
                free.start(t, theta, rate)
                anchored.start(t, theta, rate)
                series.t.append(t)
                series.theta_meas.append(theta)
                series.theta_free.append(theta)
                series.theta_anchored.append(theta)
            elif k > k_start and targets.support != last_support:
                if step_start is not None:
                    series.step_end.append((t, theta, series.theta_anchored[-1], step_start))
                anchored.start(t, theta, rate)
                series.exchanges.append(t)
                step_start = theta
            if k >= k_start:
                series.theta_free.append(free.step(t, a))
                series.theta_anchored.append(anchored.step(t, a))
                series.t.append(t + CONTROL_DT)
                series.theta_meas.append(pitch1 - cfg.pitch_offset)
            last_support = targets.support
            pitch, rate, yaw, vel = pitch1, rate1, yaw1, vel1
            if event is not None:
                fall = {"reason": event.reason, "t": round(event.t, 3)}
                break
    finally:
        free.close()
        anchored.close()
    return series, fall


def _rmse(err: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(err**2))) if err.size else None


def _corr(x: np.ndarray, y: np.ndarray) -> float | None:
    if x.size < 2 or np.std(x) == 0.0 or np.std(y) == 0.0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


def _deg(v: float | None) -> float | None:
    return None if v is None else math.degrees(v)


def _compare(model: np.ndarray, meas: np.ndarray, window: np.ndarray | None) -> dict:
    err = model - meas
    after = _rmse(err[window]) if window is not None else None
    rmse = _rmse(err)
    return {"rmse_rad": rmse, "rmse_deg": _deg(rmse), "rmse_after_push_deg": _deg(after), "corr": _corr(model, meas)}


def _per_step(meas: np.ndarray, model: np.ndarray, hold: np.ndarray) -> dict:
    return {"n": int(meas.size), "rmse_deg": _deg(_rmse(model - meas)), "hold_rmse_deg": _deg(_rmse(hold - meas)),
            "change_corr": _corr(model - hold, meas - hold)}


#: why the free-running RMSE is large by design, printed with it
FREE_RUNNING_NOTE = ("free-running: initialised once, an inverted pendulum amplifies any difference by exp(omega t), "
                     "so it diverges within about a second and its RMSE measures nothing; compare the anchored and "
                     "step-end figures")


def summarize(series: Series, cfg: CosimConfig) -> dict:
    """The numbers of the report (see the module docstring) from the samples."""
    t = np.array(series.t)
    meas = np.array(series.theta_meas)
    free = np.array(series.theta_free)
    anchored = np.array(series.theta_anchored)
    window = None
    if cfg.push is not None:
        window = (t > cfg.push.at) & (t <= cfg.push.at + AFTER_PUSH)
    report = _compare(free, meas, window)
    off = np.flatnonzero(np.abs(free - meas) > DIVERGED_RAD)
    report["diverged_after_s"] = round(float(t[off[0]] - t[0]), 3) if off.size else None
    report["free_running_note"] = FREE_RUNNING_NOTE
    report["anchored"] = _compare(anchored, meas, window)
    steps = np.array(series.step_end).reshape(-1, 4)
    t_e, th_e, model_e, hold_e = steps.T
    report["per_step"] = _per_step(th_e, model_e, hold_e)
    if cfg.push is not None:
        sel = (t_e > cfg.push.at) & (t_e <= cfg.push.at + AFTER_PUSH)
        report["per_step"]["after_push"] = _per_step(th_e[sel], model_e[sel], hold_e[sel])
    return report


def plot(series: Series, cfg: CosimConfig, path: Path) -> Path:
    """Write the overlay figure (see the module docstring) as PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(series.t)
    off = cfg.pitch_offset
    meas = np.degrees(np.array(series.theta_meas) + off)
    fig, (ax, ax_e) = plt.subplots(2, 1, figsize=(11, 7), sharex=True, height_ratios=(2, 1))
    ax.plot(t, meas, "k", lw=1.6, label="trunk pitch (DART)")
    ax.plot(t, np.degrees(np.array(series.theta_anchored) + off), "tab:blue", lw=1.0,
            label="FMU theta + offset, anchored at each support exchange")
    ax.plot(t, np.degrees(np.array(series.theta_free) + off), "tab:red", lw=1.0, ls="--",
            label="FMU theta + offset, free-running")
    span = max(float(np.ptp(meas)), 2.0)
    ax.set_ylim(meas.min() - 0.5 * span, meas.max() + 0.5 * span)
    for te in series.exchanges:
        ax.axvline(te, color="0.85", lw=0.5, zorder=0)
    steps = np.array(series.step_end).reshape(-1, 4)
    ax_e.plot(steps[:, 0], np.degrees(steps[:, 2] - steps[:, 1]), "o", color="tab:blue", ms=3.5,
              label="model (anchored FMU)")
    ax_e.plot(steps[:, 0], np.degrees(steps[:, 3] - steps[:, 1]), "x", color="0.4", ms=4, label="hold (theta at step start)")
    ax_e.axhline(0.0, color="0.6", lw=0.6)
    for a in (ax, ax_e):
        if cfg.push is not None:
            a.axvspan(cfg.push.at, cfg.push.at + cfg.push.duration, color="tab:orange", alpha=0.35,
                      label=f"push {cfg.push.impulse:g} N s" if a is ax else None)
        a.grid(alpha=0.3)
        a.legend(loc="upper left", fontsize=8)
    ax.set_ylabel("pitch (deg, + forward)")
    ax_e.set_ylabel("step-end error (deg)")
    ax_e.set_xlabel("t (s)")
    ax.set_title(f"PendulumCart.fmu vs DART biped, input = {cfg.input}, l = {cfg.l:g} m, d = {cfg.d:g} N m s/rad, "
                 f"offset {math.degrees(off):.2f} deg", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_name(cfg: CosimConfig) -> str:
    push = f"push{cfg.push.impulse:g}@{cfg.push.at:g}" if cfg.push is not None else "nopush"
    return f"cosim-{cfg.input}-{push}-l{cfg.l:g}-d{cfg.d:g}-seed{cfg.seed}.png"


def run(cfg: CosimConfig, fmu: str | Path = fmu_build.DEFAULT_OUT, out_dir: str | Path = DEFAULT_OUT_DIR,
        build: bool = True) -> dict:
    """Build the FMU if needed, co-simulate, write the figure; returns the report (JSON-ready)."""
    fmu = Path(fmu)
    if build:
        fmu, _ = fmu_build.ensure_built(fmu)
    with tempfile.TemporaryDirectory(prefix="pcfmu-cosim-") as unzip:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(unzip)
        series, fall = cosimulate(unzip, cfg)
    report = summarize(series, cfg)
    figure = plot(series, cfg, Path(out_dir) / figure_name(cfg))
    push = None if cfg.push is None else {"impulse": cfg.push.impulse, "at": cfg.push.at,
                                          "direction": list(cfg.push.direction), "duration": cfg.push.duration}
    report.update({"figure": str(figure), "input": cfg.input, "l": cfg.l, "d": cfg.d, "duration": cfg.duration,
                   "start": cfg.start, "pitch_offset": cfg.pitch_offset, "push": push, "seed": cfg.seed,
                   "fall": fall, "fmu": str(fmu)})
    return report
