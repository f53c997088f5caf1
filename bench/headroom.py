"""`biped bench headroom`: how many of the analytic controller's falls any step-size or timing offset could save.

The learner (services/learning) only adds offsets to the analytic footstep and timing (Missura & Behnke,
"Online Learning of Bipedal Walking Stabilization": dS, dT). This bench measures the ceiling of that
policy class on the pushes of `biped bench ablation` (the same trials, target phases of the step and
impulses, so its analytic baseline is push for push that bench's): each episode walks under the analytic
law until its push, and there the process forks (an exact copy of the plant, the controllers and the
random generators), once per offset of the grid ``--dx`` x ``--dt`` (m added to the footstep's x, s added
to the step timing); each copy holds its offset from ``--delay`` s after the push's first tick for
``--hold`` s (a learner sees a push only through the state it causes: a delay asks how much of the gain
needs knowing the push at once), then walks on under the analytic law, and the push fells the robot if it
falls within ``--after`` s of it. The grid point (0, 0) is the analytic law itself.

Result:

* ``analytic``: falls / pushes at (0, 0), in total, per part of the step and per impulse;
* ``any_offset``: the pushes analytic falls on that at least one offset survives (``rescued``), and the
  falls left when each push gets its best offset: an upper bound for this class that includes luck (a
  chaotic gait may survive one offset by chance);
* ``per_offset``: each offset applied to every push: falls, and the paired counts against analytic (only
  analytic fell, only this fell, exact McNemar p);
* ``cell_policy``: one offset per (part of the step, impulse), chosen on half the pushes of the cell (even
  or odd i) and scored on the other half, both ways: what a policy that knows only the phase and the
  impulse could gain, the luck of the choosing half left out; the paired counts against analytic on the
  scoring halves.

Episodes run in a pool of ``--workers`` (at most 2) processes; each forks its grid one copy at a time.

    biped bench headroom --campaign campaigns/fig4.toml --json
"""

from __future__ import annotations

import argparse
import os
import pickle
import time
from multiprocessing import Pool
from pathlib import Path

from bench.ablation import add_push_arguments, count_falls, fell_within, push_at_phase, target_phase, trial_seed
from interfaces import LearnedOffsets, StateEstimate, WalkCommand
from interfaces.robot import CONTROL_DT
from orchestrator.arguments import UsageError, comma_separated, finite_float, non_negative_float, positive_float
from orchestrator.params import StackParams, campaign_params, params_from_args, to_builtins
from orchestrator.report.stats import paired_falls


MAX_DX, MAX_DT = 0.5, 2.0  # m, s: the ranges of LearnedOffsets.d_step and .d_time


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--campaign", type=Path, default=None,
                        help="campaign file whose [params] set the plant and the controllers")
    parser.add_argument("--dx", type=comma_separated(finite_float), default="-0.1,-0.05,0,0.05,0.1",
                        help="footstep x offsets, m (default %(default)s)")
    parser.add_argument("--dt", type=comma_separated(finite_float), default="-0.1,-0.05,0,0.05,0.1",
                        help="step timing offsets, s (default %(default)s)")
    parser.add_argument("--hold", type=positive_float, default=1.0, help="s an offset is held")
    parser.add_argument("--delay", type=non_negative_float, default=0.0, help="s from the push to the offset's start")
    add_push_arguments(parser)


class HeldOffsets:
    """Stands in for the learning node: answers (dx, 0) m and dt s from ``start`` for ``hold`` ticks, zero
    otherwise, and never learns."""

    def __init__(self) -> None:
        self.dx, self.dt, self.start, self.hold = 0.0, 0.0, None, 0

    def hold_from(self, tick: int, dx: float, dt: float, hold_ticks: int) -> None:
        self.dx, self.dt, self.start, self.hold = dx, dt, tick, hold_ticks

    def tick(self, e: StateEstimate, command: WalkCommand) -> LearnedOffsets:
        on = self.start is not None and self.start <= e.tick < self.start + self.hold
        return LearnedOffsets(tick=e.tick, t=e.t, d_step=[self.dx if on else 0.0, 0.0],
                              d_time=self.dt if on else 0.0)

    def step_job(self, *_):
        return None

    def fall_job(self, *_):
        return None


_STACKS: dict = {}


def _stack(params: StackParams):
    """One stack per process, reused over its episodes (each resets the chain)."""
    if params not in _STACKS:
        from orchestrator.inproc import InProcessStack

        stack = InProcessStack(mode="learned", params=params, learning=False)
        stack.learning_node = HeldOffsets()
        _STACKS[params] = stack
    return _STACKS[params]


def _forked(run) -> object:
    """run() in a forked copy of this process (its whole state: plant, controllers, generators); its result."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the copy: run, send, leave without the parent's exit handlers
        os.close(read)
        try:
            data = pickle.dumps(run())
        except BaseException as exc:  # noqa: BLE001 - carried to the parent, which raises it
            data = pickle.dumps(exc)
        with os.fdopen(write, "wb") as out:
            out.write(data)
        os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as inp:
        data = inp.read()
    _, status = os.waitpid(pid, 0)
    if not data:
        raise RuntimeError(f"the forked copy {pid} ended without a result (wait status {status})")
    result = pickle.loads(data)
    if isinstance(result, BaseException):
        raise result
    return result


def episode(job: tuple) -> dict:
    """One trial pushed at step fraction u -> {"pushed", "phase", "fell": {(dx, dt): bool}}."""
    params, grid, delay, hold, impulse, seed, u, startup, after = job
    stack = _stack(params)
    first = stack.reset(seed)
    ticks = stack.run()
    pushed = push_at_phase(stack, ticks, first.tick, u, startup, impulse)
    if pushed is None:
        return {"pushed": False, "phase": None, "fell": {}}
    pushed_at, phase = pushed

    def outcome(dx: float, dt: float):
        def run() -> bool:
            stack.learning_node.hold_from(pushed_at + round(delay / CONTROL_DT), dx, dt, round(hold / CONTROL_DT))
            return fell_within(ticks, pushed_at, after)
        return run

    return {"pushed": True, "phase": phase, "fell": {(dx, dt): _forked(outcome(dx, dt)) for dx, dt in grid}}


def headroom(params: StackParams, dxs: list[float], dts: list[float], hold: float, impulses: list[float],
             pushes: int, parts: int, seed: int = 0, startup: float = 6.0, after: float = 3.0,
             workers: int = 2, delay: float = 0.0) -> dict:
    grid = [(float(dx), float(dt)) for dx in dxs for dt in dts]
    if (0.0, 0.0) not in grid:
        grid.append((0.0, 0.0))
    keys = [(k, j, i) for k in range(parts) for j in impulses for i in range(pushes)]
    jobs = [(params, grid, delay, hold, j, trial_seed(seed, i), target_phase(seed, k, i, parts), startup, after)
            for k, j, i in keys]
    t0 = time.monotonic()
    with Pool(max(1, min(workers, 2))) as pool:
        results = dict(zip(keys, pool.map(episode, jobs, chunksize=2)))
    done = {key: r["fell"] for key, r in results.items() if r["pushed"]}
    base = {key: fell[(0.0, 0.0)] for key, fell in done.items()}
    best = {key: all(fell.values()) for key, fell in done.items()}

    def counts(fell: dict) -> dict:
        return {"falls": int(sum(fell.values())), "pushes": len(fell),
                "by_part": [count_falls(fell, lambda key, k=k: key[0] == k) for k in range(parts)],
                "by_impulse": {j: count_falls(fell, lambda key, j=j: key[1] == j) for j in impulses}}

    def against_analytic(fell: dict) -> dict:
        paired = paired_falls(base, fell)
        return {"only_analytic": paired.only_first, "only_this": paired.only_second,
                "p_value": round(paired.p_value, 4)}

    per_offset = [{"dx": dx, "dt": dt, **counts({k: f[(dx, dt)] for k, f in done.items()}),
                   **against_analytic({k: f[(dx, dt)] for k, f in done.items()})} for dx, dt in grid]
    policy, chosen = _cell_policy(done, grid, parts, impulses)
    return {"grid": {"dx_m": dxs, "dt_s": dts}, "delay_s": delay, "hold_s": hold, "parts": parts, "impulses": impulses,
            "pushes_per_cell": pushes, "seed": seed, "startup_s": startup, "after_s": after,
            "not_pushed": len(results) - len(done),
            "analytic": counts(base),
            "any_offset": {**counts(best), "rescued": sum(base[k] and not best[k] for k in done)},
            "per_offset": per_offset,
            "cell_policy": {**counts(policy), **against_analytic(policy), "chosen": chosen},
            "wall_time_s": round(time.monotonic() - t0, 1), "params": to_builtins(params)}


def _cell_policy(done: dict, grid: list, parts: int, impulses: list[float]) -> tuple[dict, list]:
    """Falls of the offset chosen per (part, impulse) on one parity of i and scored on the other (ties go to
    (0, 0), then to the first in the grid); the choices as [part, impulse, parity scored, dx, dt]."""
    order = sorted(grid, key=lambda o: o != (0.0, 0.0))
    fell, chosen = {}, []
    for k in range(parts):
        for j in impulses:
            for scored in (0, 1):
                choose = [f for (kk, jj, i), f in done.items() if kk == k and jj == j and i % 2 != scored]
                pick = min(order, key=lambda o: sum(f[o] for f in choose))
                chosen.append([k, j, scored, *pick])
                fell.update({key: f[pick] for key, f in done.items()
                             if key[0] == k and key[1] == j and key[2] % 2 == scored})
    return fell, chosen


def run(args: argparse.Namespace) -> dict:
    for name, values, bound in (("--dx", args.dx, MAX_DX), ("--dt", args.dt, MAX_DT)):
        if any(abs(v) > bound for v in values):
            raise UsageError(f"{name}: offsets are at most {bound} in size (LearnedOffsets' range)")
    params = params_from_args(args, campaign_params(args.campaign))
    return headroom(params, args.dx, args.dt, args.hold, args.impulses, args.pushes, args.parts, args.seed,
                    args.startup, args.after, args.workers, args.delay)
