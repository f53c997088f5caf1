"""`biped bench ablation`: which outputs of a trained learner help, and where in the step, against analytic.

A saved learner (``--models``: a learning folder, e.g. ``runs/<campaign>/models/learned-r0``, which every
learning run of a campaign leaves, or a learning service's ``BIPED_LEARNING_DIR``) is frozen and run in
the ``learned`` mode with all or only some of its outputs (the others answer zero), and the analytic
controller alone on exactly the same pushes. The plant and controller parameters are those of
``--campaign`` (the campaign the learner learned in) with ``--params`` laid over them; the learner's
own parameters are the saved ones (they define its models' inputs).

Pushes: for each part k of ``--parts`` equal parts of the step, each impulse J of ``--impulses`` (N s,
from behind, 0.1 s) and each i < ``--pushes``, the stack is reset with a seed drawn from (``--seed``, i),
walks ``--startup`` s and is pushed on the first tick at which the CPG's step fraction (time since its
support exchange over the step) passes u, drawn uniformly in part k from (``--seed``, k, i); the push
fells the robot if it falls within ``--after`` s. The same (i, k, J) is the same trial and the same
target phase in every variant, so two variants are compared push by push (exact McNemar test).

Result per variant: falls / pushes per part and per impulse, in total, the paired counts against analytic
(only analytic fell, only this variant fell, p), what the learner did in the ``OFFSET_WINDOW`` s after
the push (mean over the pushes of the largest forward footstep offset, m, and of the most negative timing
offset, s; per part of the step, ``mean_offsets_by_part``, the mean footstep and timing offsets over the
window) and how the robot walked before it (``quiet_step_m``: the mean measured step length and width, m,
over the ``QUIET_STEPS_S`` s before the push window). Episodes run in a pool of ``--workers`` (at most 2)
processes.

    biped bench ablation --models runs/fig4/models/learned-r0 --campaign campaigns/fig4.toml --json
"""

from __future__ import annotations

import argparse
import json
import time
from functools import lru_cache
from multiprocessing import Pool
from pathlib import Path

import msgspec
import numpy as np

from interfaces import Push
from interfaces.robot import CONTROL_DT
from orchestrator.arguments import UsageError, comma_separated, impulse, non_negative_int, positive_float, positive_int
from orchestrator.params import StackParams, add_params_argument, campaign_params, params_from_args, to_builtins
from orchestrator.report.stats import paired_falls, step_fraction
from services.learning.learner import DIMENSIONS, LearnerParams
from services.learning.store import ModelStore, ModelStoreError

OFFSET_WINDOW = 0.5  # s after the push over which the learner's offsets are summarised
QUIET_STEPS_S = 2.0  # s before the push window over which the quiet steps are measured
PUSH_SEARCH = 2.0  # s after the start-up within which the target phase must come (a step lasts ~0.45 s)
BASELINE = "analytic"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--models", required=True, type=Path, help="saved learner folder (holds current/)")
    parser.add_argument("--campaign", type=Path, default=None,
                        help="campaign file whose [params] the learner learned with (plant, controllers)")
    parser.add_argument("--variants", default=None,
                        help="comma-separated: 'analytic', 'all', or outputs joined by '+' (e.g. sagittal+timing);"
                             " default: analytic, all, and all but each output")
    add_push_arguments(parser)


def add_push_arguments(parser: argparse.ArgumentParser) -> None:
    """The pushes (impulses, cells of the step, trials) and the pool: shared with `biped bench headroom`."""
    parser.add_argument("--impulses", type=comma_separated(impulse), default="4,4.6,5.2", help="comma-separated impulses, N s (default %(default)s)")
    parser.add_argument("--pushes", type=positive_int, default=20, help="pushes per impulse and part of the step")
    parser.add_argument("--parts", type=positive_int, default=4, help="equal parts of the step the pushes target")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seed of the trials and target phases")
    parser.add_argument("--startup", type=positive_float, default=6.0, help="s of walking before the push window")
    parser.add_argument("--after", type=positive_float, default=3.0, help="s the robot must stand after the push")
    parser.add_argument("--workers", type=positive_int, default=2, help="processes (at most 2)")
    add_params_argument(parser)


def variant_dimensions(name: str, learned: tuple[str, ...]) -> tuple[str, ...] | None:
    """The outputs a variant uses (None: the analytic baseline); ``learned`` the saved learner's."""
    if name == BASELINE:
        return None
    if name == "all":
        return learned
    dims = tuple(name.split("+"))
    unknown = [d for d in dims if d not in DIMENSIONS]
    if unknown or len(set(dims)) != len(dims):
        raise UsageError(f"--variants: {name!r}: outputs are {', '.join(DIMENSIONS)}, each once, joined by '+'")
    missing = [d for d in dims if d not in learned]
    if missing:
        raise UsageError(f"--variants: {name!r}: the saved learner does not learn {', '.join(missing)}")
    return tuple(d for d in DIMENSIONS if d in dims)


def default_variants(learned: tuple[str, ...]) -> list[str]:
    """analytic, all, and (with more than one output) all but each one."""
    out = [BASELINE, "all"]
    if len(learned) > 1:
        out += ["+".join(d for d in learned if d != left) for left in learned]
    return out


def load_learner(folder: Path) -> tuple[dict, dict]:
    """(meta, models) of the saved learner's current version; UsageError naming the folder otherwise."""
    if not (folder / "current").exists():
        raise UsageError(f"--models: {folder}: no saved learner (no current/ in it)")
    try:
        meta, models = ModelStore(folder).load()
    except ModelStoreError as exc:
        raise UsageError(f"--models: {exc}") from None
    return meta, models


@lru_cache(maxsize=None)
def _stack(dims: tuple[str, ...] | None, params: StackParams, folder: str):
    """One frozen stack per variant and process, reused over its episodes (each resets the chain)."""
    from orchestrator.inproc import InProcessStack

    if dims is None:
        return InProcessStack(mode="analytic", params=params, learning=False)
    meta, models = load_learner(Path(folder))
    stack = InProcessStack(mode="learned", params=msgspec.structs.replace(
        params, learner=msgspec.structs.replace(params.learner, dimensions=dims)), learning=False)
    stack.learning_node.models, stack.learning_node.n_updates = models, int(meta["n_updates"])
    return stack


def target_phase(seed: int, part: int, i: int, parts: int) -> float:
    """Step fraction in [part / parts, (part + 1) / parts) at which push i of ``part`` comes."""
    return (part + float(np.random.default_rng([seed, part, i]).uniform())) / parts


def trial_seed(seed: int, i: int) -> int:
    return int(np.random.SeedSequence([seed, i]).generate_state(1)[0])


def episode(job: tuple) -> dict:
    """One pushed episode -> {"pushed", "fell", "phase" (step fraction at the push), "max_dx", "min_dt",
    "quiet_x", "quiet_width" (mean measured step length and |width| before the push, m)}."""
    dims, params, folder, impulse, seed, u, startup, after = job
    stack = _stack(dims, params, folder)
    first = stack.reset(seed)
    window = round(OFFSET_WINDOW / CONTROL_DT)
    pushed_at: int | None = None
    offsets: list[tuple[float, float]] = []

    def on_tick(tick: int, plan, off) -> None:
        if pushed_at is not None and off is not None and tick <= pushed_at + window:
            offsets.append((off.d_step[0], off.d_time))

    quiet_from = first.tick + round(startup / CONTROL_DT) - round(QUIET_STEPS_S / CONTROL_DT)
    quiet: list[tuple[float, float]] = []  # measured steps (x, |y| m) in the QUIET_STEPS_S s before the push

    def before_push(tick) -> None:
        if tick.step is not None and tick.truth.tick >= quiet_from:
            quiet.append((tick.step.step_size[0], abs(tick.step.step_size[1])))

    def result(pushed: bool, fell: bool, phase: float | None = None) -> dict:
        steps = np.asarray(quiet).reshape(-1, 2)
        return {"pushed": pushed, "fell": fell, "phase": phase, **_offset_summary(offsets),
                "quiet_x": float(steps[:, 0].mean()) if len(steps) else None,
                "quiet_width": float(steps[:, 1].mean()) if len(steps) else None}

    ticks = stack.run(on_tick)
    pushed = push_at_phase(stack, ticks, first.tick, u, startup, impulse, before_push)
    if pushed is None:
        return result(False, False)
    pushed_at, phase = pushed
    return result(True, fell_within(ticks, pushed_at, after), phase)


def push_at_phase(stack, ticks, first_tick: int, u: float, startup: float, impulse: float,
                  each=None) -> tuple[int, float] | None:
    """Walks ``ticks`` (``stack.run()``) from ``startup`` s after ``first_tick`` to the first tick at which the
    CPG's step fraction passes ``u`` (within PUSH_SEARCH s) and asks for a push of ``impulse`` N s from behind
    over 0.1 s on the next tick: (that tick, the step fraction), or None if the robot fell first or the phase
    did not come. ``each(tick)`` sees every tick up to that one that did not fall."""
    earliest = first_tick + round(startup / CONTROL_DT)
    give_up = first_tick + round((startup + PUSH_SEARCH) / CONTROL_DT)
    last = None
    for tick in ticks:
        now, frac = tick.truth.tick, float(step_fraction(tick.targets.phase))
        if tick.fall is not None:
            return None
        if each is not None:
            each(tick)
        if now >= earliest and last is not None and last < u <= frac:
            stack.request_push(Push(tick=now + 1, t=0.0, push_id=0, impulse=impulse, direction=[1.0, 0.0],
                                    duration=0.1))
            return now + 1, frac
        if now >= give_up:
            return None
        last = frac
    raise AssertionError("unreachable: run() never ends")


def fell_within(ticks, pushed_at: int, after: float) -> bool:
    """Whether the robot falls within ``after`` s of tick ``pushed_at``, walking on through ``ticks``."""
    for tick in ticks:
        if tick.fall is not None:
            return True
        if tick.truth.tick >= pushed_at + round(after / CONTROL_DT):
            return False
    raise AssertionError("unreachable: run() never ends")


def _offset_summary(offsets: list[tuple[float, float]]) -> dict:
    """The largest forward footstep offset (m), the most negative timing offset (s) and the mean of each."""
    if not offsets:
        return {"max_dx": 0.0, "min_dt": 0.0, "mean_dx": 0.0, "mean_dt": 0.0}
    a = np.asarray(offsets)
    return {"max_dx": float(a[:, 0].max()), "min_dt": float(a[:, 1].min()),
            "mean_dx": float(a[:, 0].mean()), "mean_dt": float(a[:, 1].mean())}


def ablation(folder: Path, params: StackParams, variants: list[str] | None, impulses: list[float], pushes: int,
             parts: int, seed: int = 0, startup: float = 6.0, after: float = 3.0, workers: int = 2) -> dict:
    meta, _ = load_learner(folder)
    learner = msgspec.convert(meta["params"], LearnerParams)
    params = msgspec.structs.replace(params, learner=learner)
    variants = variants or default_variants(learner.dimensions)
    if BASELINE not in variants:
        variants = [BASELINE, *variants]
    dims = {v: variant_dimensions(v, learner.dimensions) for v in variants}
    keys = [(k, j, i) for k in range(parts) for j in impulses for i in range(pushes)]
    jobs = [(dims[v], params, str(folder), j, trial_seed(seed, i), target_phase(seed, k, i, parts), startup, after)
            for v in variants for k, j, i in keys]
    t0 = time.monotonic()
    with Pool(max(1, min(workers, 2))) as pool:
        results = pool.map(episode, jobs, chunksize=4)
    by_variant = {v: dict(zip(keys, results[n * len(keys):(n + 1) * len(keys)])) for n, v in enumerate(variants)}
    base = {key: r["fell"] for key, r in by_variant[BASELINE].items() if r["pushed"]}
    out = {}
    for v, rs in by_variant.items():
        done = {key: r for key, r in rs.items() if r["pushed"]}
        fell = {key: r["fell"] for key, r in done.items()}
        paired = paired_falls(base, fell)
        out[v] = {"outputs": list(dims[v]) if dims[v] is not None else [],
                  "falls": sum(fell.values()), "pushes": len(done), "not_pushed": len(rs) - len(done),
                  "by_part": [count_falls(fell, lambda key, k=k: key[0] == k) for k in range(parts)],
                  "by_impulse": {j: count_falls(fell, lambda key, j=j: key[1] == j) for j in impulses},
                  "only_analytic": paired.only_first, "only_this": paired.only_second,
                  "p_value": round(paired.p_value, 4),
                  "mean_max_step_offset_m": round(float(np.mean([r["max_dx"] for r in done.values()])), 4)
                  if done else None,
                  "mean_min_time_offset_s": round(float(np.mean([r["min_dt"] for r in done.values()])), 4)
                  if done else None,
                  "mean_offsets_by_part": [_mean_offsets([r for key, r in done.items() if key[0] == k])
                                           for k in range(parts)],
                  "quiet_step_m": _mean_step(done.values())}
    return {"models": str(folder), "n_updates": int(meta["n_updates"]), "variants": out, "parts": parts,
            "impulses": impulses, "pushes_per_cell": pushes, "seed": seed, "startup_s": startup, "after_s": after,
            "wall_time_s": round(time.monotonic() - t0, 1), "params": to_builtins(params)}


def _mean_offsets(results: list[dict]) -> list[float] | None:
    """[footstep x (m), timing (s)] offsets, each episode's mean over the window, averaged over the episodes."""
    return [round(float(np.mean([r[k] for r in results])), 4) for k in ("mean_dx", "mean_dt")] if results else None


def _mean_step(results) -> list[float] | None:
    """[length, |width|] (m) of the measured steps before the pushes, averaged over the episodes."""
    steps = [(r["quiet_x"], r["quiet_width"]) for r in results if r["quiet_x"] is not None]
    return [round(float(v), 4) for v in np.mean(steps, axis=0)] if steps else None


def count_falls(fell: dict, where) -> list[int]:
    """[falls, pushes] over the keys ``where`` selects."""
    sel = [f for key, f in fell.items() if where(key)]
    return [int(sum(sel)), len(sel)]


def run(args: argparse.Namespace) -> dict:
    params = params_from_args(args, campaign_params(args.campaign))
    variants = [v.strip() for v in args.variants.split(",") if v.strip()] if args.variants else None
    return ablation(args.models, params, variants, args.impulses, args.pushes, args.parts, args.seed, args.startup,
                    args.after, args.workers)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    configure(parser)
    print(json.dumps(run(parser.parse_args())))
