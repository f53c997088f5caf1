"""`biped bench NAME [--json]`: benchmarks of the control path, the simulator and the learner.

Each benchmark module exposes ``configure(parser)`` and ``run(args) -> dict``;
the result is printed as JSON (``--json``) or as ``key: value`` lines, with the code version
it was made with (and, for the benchmarks that build a stack, the resolved parameters).
"""

from __future__ import annotations

import argparse
import importlib

#: benchmark name -> (module, one-line help)
BENCHES: dict[str, tuple[str, str]] = {
    "bus": ("bench.bus", "middleware cost: 4-service lockstep chain over the router vs in-process"),
    "sim": ("bench.sim", "real-time factor of DART alone and of the lockstep service loop"),
    "realtime": ("bench.realtime", "the analytic stack on the wall clock under pushes: late ticks, sensors->targets latency"),
    "stall": ("bench.stall", "walking in place through controller stalls: the plant holding its targets vs their preview"),
    "gateway": ("bench.gateway", "the robot gateway: SensorFrame -> JointTargets latency, watchdog reaction times"),
    "lwpr": ("bench.lwpr", "LWPR accuracy, size and speed on the 'cross' problem"),
    "estimation": ("bench.estimation", "state-estimation accuracy against ground truth"),
    "learning": ("bench.learning", "learning-service query latency while idle / updating"),
    "push_sweep": ("bench.push_sweep", "push-recovery survival rate per impulse from behind (in-process stack)"),
    "walk_check": ("bench.walk_check", "walking acceptance: survival in place (60 s x 10 seeds), forward step-size error"),
    "ablation": ("bench.ablation", "a saved learner frozen, with all or some of its outputs, against analytic per part of the step"),
    "headroom": ("bench.headroom", "the analytic falls any held step-size / timing offset could save: the ceiling of the learner's outputs"),
    "learn-probe": ("bench.learn_probe", "Fig. 6: learned_only from scratch, falls over repeated pushes per seed"),
    "replay": ("bench.replay", "recordings: their cost to a trial, read-back and GIF / MP4 render speed"),
    "mode_switch": ("bench.mode_switch", "a walk command switched on a walking robot: where it goes (in-process stack)"),
    "chaos": ("bench.chaos", "a small service campaign while each stack process and the router is killed, stopped"),
}


def configure(parser: argparse.ArgumentParser) -> None:
    from orchestrator.cli import add_lazy_subcommands

    sub = parser.add_subparsers(dest="bench", metavar="NAME", required=True)
    for p in add_lazy_subcommands(sub, BENCHES, "_bench_module").values():
        p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def main(args: argparse.Namespace) -> int:
    from orchestrator.cli import print_result

    from orchestrator.provenance import code_version, environment

    made_with = {"code_version": code_version(), "environment": environment()}  # before the run: a long one
    # may outlive a checkout of other code
    result = importlib.import_module(args._bench_module).run(args)
    print_result({**result, **made_with}, args.json)
    return 0
