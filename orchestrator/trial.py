"""`biped trial`: one lockstep trial of the whole stack, result as JSON.

Brings up a router (unless one runs) and the services the mode needs as real
processes under a private robot name, sets the mode (WalkCommand), resets the
plant with the seed, schedules the pushes at their plant ticks, records the
ground truth until ``duration`` s of plant time or a fall, tears everything
down and reports::

    {"fell", "fall_time", "fall_reason", "sim_time", "wall_time", "steps",
     "mean_step_size", "foot_clearance_m", "drift_m", "creep_per_step_m", "max_tilt", ...}

Gait figures (mean step size, clearance, support-foot creep) are over the steps after the CPG's
start-up ramp.

A process of the stack that dies or freezes ends the trial within ~2 s with
one line naming it (``StackDied``; exit status 1); the stack is leashed
(orchestrator.stack): killing the trial kills its processes.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import tempfile
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import zenoh

from interfaces import MODES, FallEvent, GroundTruth, SensorFrame, StepEvent, mode_services
from interfaces.robot import CONTROL_DT
from orchestrator import gait_metrics
from orchestrator.arguments import non_negative_int, positive_float
from orchestrator.link import Liveliness, RobotLink
from orchestrator.params import StackParams, service_env
from orchestrator.protocol import until_fall
from orchestrator.stack import BusClient, LocalStack, StackDied
from services.runtime.config import RuntimeConfig

CHECK_S = 0.1  # s of silence after which the stack's processes are checked
STALL_S = 10.0  # s without an event while every process runs = the stack stalled
RECORDER_READY_S = 10.0  # s a trial's recorder may take to hear the stack



@dataclass(frozen=True)
class PushSpec:
    impulse: float  # N s
    at: float  # s after the trial start
    direction: tuple[float, float] = (1.0, 0.0)
    duration: float = 0.1

    @classmethod
    def parse(cls, text: str) -> "PushSpec":
        """'2.5@10' = 2.5 N s at t = 10 s from behind; '2.5@10:0,1' = toward +y."""
        m = re.fullmatch(r"\s*([0-9.]+)\s*@\s*([0-9.]+)\s*(?::\s*(-?[0-9.]+)\s*,\s*(-?[0-9.]+))?\s*", text)
        if not m:
            raise argparse.ArgumentTypeError(f"push {text!r}: expected IMPULSE@TIME or IMPULSE@TIME:DX,DY")
        direction = (float(m[3]), float(m[4])) if m[3] else (1.0, 0.0)
        return cls(float(m[1]), float(m[2]), direction)


@dataclass
class Recording:
    """What a trial saw, sample by sample (ground truth at 100 Hz)."""

    truth: list[GroundTruth] = field(default_factory=list)
    steps: list[StepEvent] = field(default_factory=list)
    fall: FallEvent | None = None


def next_event(link: RobotLink, check: Callable[[], str | None] | None, timeout: float = STALL_S):
    """The link's next event; StackDied with ``check()``'s message as soon as it names a dead or frozen
    process (checked after every ``CHECK_S`` s of silence), or after ``timeout`` s without any."""
    deadline = time.monotonic() + timeout
    while (ev := link.next_event(CHECK_S)) is None:
        if check is not None and (dead := check()):
            raise StackDied(dead)
        if time.monotonic() > deadline:
            raise StackDied(f"robot {link.robot}: the stack stalled (no event for {timeout:.0f} s)")
    return ev


def record_trial(link: RobotLink, mode: str, step_size, seed: int, duration: float,
                 pushes: list[PushSpec], episode: int, check: Callable[[], str | None] | None = None,
                 on_truth: Callable[[float], None] = lambda t: None) -> Recording:
    """Run one episode on an up-and-running stack; ``episode`` is the number the Reset will start.
    ``check()`` names a dead process of the stack, or returns None (StackDied then; LocalStack.failure);
    ``on_truth(t)`` sees the plant time (s since the episode's start) of every ground-truth sample."""
    link.command(mode, step_size, from_episode=episode)  # what the robot steps before the Reset teaches nothing
    link.reset(seed)
    while not (isinstance(first := next_event(link, check, 20.0), GroundTruth) and first.episode >= episode):
        pass
    start = first.tick
    for i, p in enumerate(pushes):
        link.push(start + int(round(p.at / CONTROL_DT)), p.impulse, p.direction, p.duration, push_id=i)
    rec = Recording(truth=[first])
    end = start + int(round(duration / CONTROL_DT))
    while True:
        try:
            ev = next_event(link, check)
        except StackDied as exc:
            raise StackDied(f"{exc} (at tick {rec.truth[-1].tick})") from None
        if getattr(ev, "episode", episode) != episode:
            continue
        if isinstance(ev, GroundTruth):
            rec.truth.append(ev)
            on_truth(ev.t - first.t)
            if ev.tick >= end or (rec.fall is not None and ev.tick >= rec.fall.tick):
                rec.truth = until_fall(rec.truth, rec.fall)
                return rec
        elif isinstance(ev, StepEvent):
            rec.steps.append(ev)
        elif isinstance(ev, FallEvent):
            rec.fall = ev


def summarize(rec: Recording, startup: float, estimated: bool = True) -> dict:
    """The trial's figures; gait figures over the steps after ``startup`` s (the CPG's start-up).
    ``steps`` are counted from the ground-truth soles; ``estimated_steps`` are the StepEvents of the
    estimation service, None when the mode runs without it (``estimated`` False: open loop)."""
    tr = rec.truth
    t0 = tr[0].t
    t = np.array([g.t for g in tr]) - t0
    lf, rf = gait_metrics.feet(tr)
    tilt = np.array([np.hypot(g.trunk_rpy[0], g.trunk_rpy[1]) for g in tr])
    steps = gait_metrics.steps_of(tr)
    after = t[steps.index] > startup if len(steps.index) else np.zeros(0, bool)
    lengths, clear = steps.length[after], steps.clearance[after]
    creep = gait_metrics.support_creep(steps, lf, rf)[after[:-1]]
    return {
        "fell": rec.fall is not None,
        "fall_time": None if rec.fall is None else round(rec.fall.t - t0, 3),
        "fall_reason": None if rec.fall is None else rec.fall.reason,
        "sim_time": round(float(t[-1]), 3),
        "steps": int(len(steps.index)),
        "mean_step_size": round(float(lengths[:, 0].mean()), 4) if len(lengths) else None,
        "foot_clearance_m": round(float(np.median(clear)), 4) if len(clear) else None,
        "drift_m": round(gait_metrics.drift(lf, rf), 4),
        "creep_per_step_m": [round(float(v), 5) for v in creep.mean(axis=0)] if len(creep) else None,
        "max_tilt": round(float(tilt.max()), 4),
        "estimated_steps": len(rec.steps) if estimated else None,
        "trajectory_hash": trajectory_hash(rec.truth),
    }


def trajectory_hash(truth: list[GroundTruth]) -> str:
    """SHA-1 over the ground-truth CoM and trunk pose of every tick of the episode (ticks counted from its
    start): equal iff the runs are bit-identical."""
    h = hashlib.sha1()
    for g in truth:
        h.update(np.array([g.tick - truth[0].tick, *g.com, *g.com_vel, *g.trunk_pos, *g.trunk_rpy]).tobytes())
    return h.hexdigest()


def run_trial(mode: str = "open_loop", duration: float = 20.0, step_size: float = 0.0, pushes=(),
              seed: int = 0, config: RuntimeConfig | None = None, run_dir: Path | None = None,
              health: bool = False, params: StackParams = StackParams(), record: Path | None = None) -> dict:
    """Bring up a private stack with ``params``, run one trial, tear it down; the JSON-able result, with the
    resolved parameters, the code version and the numerical environment it was made with. ``record``: also
    write the trial's recording (Rerun .rrd) there."""
    from orchestrator.params import to_builtins
    from orchestrator.provenance import code_version, environment, environment_label

    config = config or RuntimeConfig.from_env(robot=f"trial{os.getpid()}")
    run_dir = run_dir or Path(tempfile.mkdtemp(prefix="biped-trial-"))
    stack = LocalStack(config, mode_services(mode), run_dir, {"BIPED_SEED": str(seed), **service_env(params)},
                       leash=True)
    wall0 = time.monotonic()
    stack.start()
    session = zenoh.open(config.zenoh_config("client"))
    link = RobotLink(session, config.robot)
    live = Liveliness(session, config.robot)
    recording = None
    version, env, tree = code_version(), environment(), to_builtins(params)
    try:
        if record is not None:
            from orchestrator.recording.bus import DRAIN_S, FileRecording

            recording = FileRecording(session, config.robot, record, dict(
                command="biped trial", mode=mode, seed=seed, duration_s=duration, step_size_m=step_size,
                pushes=", ".join(f"{p.impulse} N·s at {p.at} s along {p.direction}" for p in pushes) or "none",
                code_version=version, environment=environment_label(env), params=tree),
                episode=1)  # the trial's episode (its Reset starts it)
            # the stack walks from its start: once the recorder hears it, it misses nothing of the trial
            if not recording.bus.wait_heard((SensorFrame, GroundTruth), RECORDER_READY_S):
                raise StackDied(f"robot {config.robot}: the recorder heard no sensors or ground truth in "
                                f"{RECORDER_READY_S:.0f} s")
        t_run = time.monotonic()
        with PlantProgress(duration, f"{mode} trial") as bar:
            rec = record_trial(link, mode, (step_size, 0.0, 0.0), seed, duration, list(pushes), episode=1,
                               check=lambda: stack.failure(live.lost), on_truth=bar)
        wall_run = time.monotonic() - t_run
        drained = True
        if recording is not None:  # its callbacks can trail the link's on a loaded machine: it logs to the end
            recording.bus.ticks = (rec.truth[0].tick, rec.truth[-1].tick)
            drained = recording.bus.wait_logged(rec.truth[-1].tick, DRAIN_S)
        result = summarize(rec, params.cpg.stand_time + params.cpg.ramp_time, "estimation" in stack.services)
        result.update(mode=mode, seed=seed, wall_time=round(time.monotonic() - wall0, 2),
                      loop_rtf=round(result["sim_time"] / wall_run, 2), commanded_step_size=step_size)
        if health:
            admin = BusClient(config)
            health_of = {s: h for s in stack.services if (h := admin.health(config.robot, s)) is not None}
            result["handler_p50_ms"] = {s: round(h.handler_p50_ms, 3) for s, h in health_of.items()}
            result["handler_p99_ms"] = {s: round(h.handler_p99_ms, 3) for s, h in health_of.items()}
            result["deadline_misses"] = {s: h.deadline_misses for s, h in health_of.items()}
            admin.close()
        result.update(code_version=version, environment=env, params=tree)
        if recording is not None:
            result["recording"] = str(record)
            result["recording_frames"] = recording.bus.recorder.ticks  # robot frames drawn (one per tick heard)
            if not drained:  # said, not hidden: the file ends before the trial did
                result["recording_ends_at_tick"] = recording.bus.last_tick
        return result
    finally:
        if recording is not None:
            recording.close()
        live.close()
        link.close()
        session.close()
        stack.stop()


class PlantProgress:
    """A progress bar of ``total`` s of plant time on stderr (tqdm; shown on a terminal only);
    call it with the plant time reached (s)."""

    def __init__(self, total: float, what: str) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=round(total, 2), desc=what, unit="s plant", leave=False,
                        disable=None, bar_format="{desc}: {bar} {n:.1f}/{total:.1f} s plant {elapsed}")
        self.shown = 0.0

    def __call__(self, t: float) -> None:
        if t - self.shown >= 0.1:
            self.bar.update(round(t - self.shown, 2))
            self.shown = t

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()


def configure(parser: argparse.ArgumentParser) -> None:
    from orchestrator.params import add_params_argument

    parser.add_argument("--mode", choices=MODES, default="open_loop", help="controller mode (default %(default)s)")
    parser.add_argument("--duration", type=positive_float, default=20.0, help="plant time, s (default %(default)s)")
    parser.add_argument("--step-size", type=float, default=0.0,
                        help="commanded sagittal step size, m/step (default %(default)s)")
    parser.add_argument("--push", type=PushSpec.parse, action="append", default=[], metavar="J@T",
                        help="push of J N s from behind at T s (repeatable; J@T:DX,DY for a direction)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the plant's noise (default %(default)s)")
    parser.add_argument("--record", type=Path, metavar="FILE.rrd",
                        help="write the trial's recording (Rerun .rrd: robot, footsteps, push, time series)")
    parser.add_argument("--health", action="store_true", help="add each service's handler p99 (ms) and deadline misses")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_params_argument(parser)


def main(args: argparse.Namespace) -> int:
    from orchestrator.cli import print_result

    from orchestrator.params import params_from_args

    params = params_from_args(args)
    if args.record is not None:
        from orchestrator.recording import ViewerMissing, require_rerun
        try:
            require_rerun()
        except ViewerMissing as exc:
            print(f"biped trial: --record: {exc}", file=sys.stderr)
            return 2
    try:
        result = run_trial(args.mode, args.duration, args.step_size, args.push, args.seed, health=args.health,
                           params=params, record=args.record)
    except (StackDied, RuntimeError) as exc:  # RuntimeError: the stack did not come up; ViewerMissing
        print(f"biped trial: {exc}", file=sys.stderr)
        return 1
    print_result(result, args.json)
    return 0
