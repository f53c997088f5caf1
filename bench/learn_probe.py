"""`biped bench learn-probe`: the Fig. 6 experiment of Missura & Behnke, in process.

Per seed a fresh learner (``learned_only`` mode, from scratch) walks in place
and is pushed from behind once per episode (``--pushes`` episodes, push at a
random time in [6, 6 + --spread] s, i.e. at a random step phase after the CPG
start-up; the episode runs 3 s past the push). The learner persists over the
episodes of one seed. Every push comes in a fresh episode, never to a robot still
recovering from the last one, unlike the Fig. 6 campaign (campaigns/fig6.toml),
whose next push follows a survived one 4 s later in the same trial; so the probe's
later fall rate is lower (16 % vs 42 % on one learner, docs/experiments/learning.md). Reported per seed: the falls (1/0 per push), the number of
falls before the first survived push, the fall rate over the pushes after it,
and the largest learned offsets queried. ``--mode learned`` learns alongside the
analytic controller (the Fig. 4 / Fig. 5 mode); ``--mode open_loop`` or
``analytic`` runs the same pushes without any learning (the baselines).
``--quiet S`` then walks S seconds without pushes with the trained model
(learning on; ``--frozen``: off) and reports whether it fell. ``--params`` overrides
parameters as for every stack (the learning rate: ``--params '{"learner": {"eta": 0.8}}'``).

Example::

    biped bench learn-probe --impulse 2.0 --seeds 10 --jobs 2
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics

from orchestrator.arguments import non_negative_int, positive_int


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--impulse", type=float, default=2.0, help="push impulse, N s (from behind, 0.1 s)")
    parser.add_argument("--pushes", type=positive_int, default=10, help="pushes (episodes) per seed")
    parser.add_argument("--seeds", type=positive_int, default=10, help="independent learners")
    parser.add_argument("--first-seed", type=non_negative_int, default=0, help="seed of the first run")
    parser.add_argument("--spread", type=float, default=0.9, help="push time range after 6 s, s")
    parser.add_argument("--mode", default="learned_only", choices=("learned_only", "learned", "open_loop", "analytic"),
                        help="controller mode")
    parser.add_argument("--quiet", type=float, default=0.0, help="then walk this long unpushed, s")
    parser.add_argument("--frozen", action="store_true", help="no learning during the quiet walk")
    parser.add_argument("--jobs", type=positive_int, default=1, help="processes (seeds in parallel)")
    from orchestrator.params import add_params_argument

    add_params_argument(parser)


def one_seed(job: tuple) -> dict:
    import numpy as np

    from orchestrator.inproc import InProcessStack
    from orchestrator.trial import PushSpec

    seed, a = job
    stack = InProcessStack(mode=a["mode"], params=a["params"], learning=True)
    peak = [0.0, 0.0, 0.0]
    node_tick = stack.learning_node.tick

    def tick(e, command):
        out = node_tick(e, command)
        peak[0] = max(peak[0], abs(out.d_step[0]))
        peak[1] = max(peak[1], abs(out.d_step[1]))
        peak[2] = max(peak[2], abs(out.d_time))
        return out

    stack.learning_node.tick = tick
    rng = np.random.default_rng(seed)
    falls = []
    for k in range(a["pushes"]):
        at = 6.0 + rng.uniform(0.0, a["spread"])
        rec = stack.episode(seed * 1000 + k, at + 3.0, [PushSpec(a["impulse"], at)])
        falls.append(int(rec.fall is not None))
    first = falls.index(0) if 0 in falls else len(falls)
    later = falls[first + 1:]
    out = {"seed": seed, "falls": falls, "falls_before_first_survival": first,
           "later_fall_rate": (sum(later) / len(later)) if later else None,
           "peak_offsets": [round(v, 4) for v in peak], "n_updates": stack.learner.n_updates}
    if a["quiet"] > 0:
        peak[:] = [0.0, 0.0, 0.0]
        if a["frozen"]:
            import msgspec

            stack.command = msgspec.structs.replace(stack.command, learning=False)
        rec = stack.episode(seed * 1000 + 999, a["quiet"], [])
        out["quiet_fall"] = None if rec.fall is None else rec.fall.t
        out["quiet_peak_offsets"] = [round(v, 4) for v in peak]
    return out


def run(args: argparse.Namespace) -> dict:
    from orchestrator.params import params_from_args, to_builtins

    a = {k: getattr(args, k) for k in ("impulse", "pushes", "spread", "mode", "quiet", "frozen")}
    a["params"] = params_from_args(args)
    jobs = [(s, a) for s in range(args.first_seed, args.first_seed + args.seeds)]
    if args.jobs > 1:
        with mp.get_context("spawn").Pool(args.jobs) as pool:
            per_seed = pool.map(one_seed, jobs)
    else:
        per_seed = [one_seed(j) for j in jobs]
    firsts = [r["falls_before_first_survival"] for r in per_seed]
    later = [f for r in per_seed for f in r["falls"][r["falls_before_first_survival"] + 1:]]
    all_falls = [f for r in per_seed for f in r["falls"]]
    result = {"impulse": args.impulse, "mode": args.mode, "params": to_builtins(a["params"]),
              "median_falls_before_first_survival": statistics.median(firsts),
              "falls_before_first_survival": firsts,
              "later_fall_rate": round(sum(later) / len(later), 3) if later else None,
              "fall_rate": round(sum(all_falls) / len(all_falls), 3),
              "per_seed": per_seed}
    if args.quiet > 0:
        result["quiet_falls"] = sum(r["quiet_fall"] is not None for r in per_seed)
    return result
