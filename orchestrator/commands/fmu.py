"""``biped fmu``: build and check the pendulum-cart FMU.

Subcommands::

    biped fmu build [--out PATH]     compile plant/fmu/src into an FMI 2.0 FMU
                                     (default dist/PendulumCart.fmu, relative to cwd)
    biped fmu check [--json] [--out PATH] [--no-build]
                                     build if needed, validate, compare CS and ME with
                                     the Python model, run the C host; exit 0 iff all pass
    biped fmu cosim [--json] [--out PATH] [--no-build] [--duration S] [--push J@T] [--seed N]
                    [--input support|hip] [--l M] [--d NMS] [--start S] [--pitch-offset RAD]
                    [--out-dir DIR]
                                     build if needed, run the FMU (Co-Simulation) in lockstep
                                     with the DART biped walking in place (open-loop CPG),
                                     compare theta with the trunk pitch (orchestrator/cosim.py)
"""

from __future__ import annotations

import argparse
import json
import sys

from orchestrator.arguments import non_negative_int, positive_float


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="fmu_command", metavar="SUBCOMMAND", required=True)
    p_build = sub.add_parser("build", help="compile the C sources into PendulumCart.fmu")
    p_build.add_argument("--out", default=None, help="FMU path (default: dist/PendulumCart.fmu)")
    p_check = sub.add_parser("check", help="validate the FMU and compare it with the Python model")
    p_check.add_argument("--json", action="store_true", help="print the report as JSON")
    p_check.add_argument("--out", default=None, help="FMU path (default: dist/PendulumCart.fmu)")
    p_check.add_argument("--no-build", action="store_true", help="do not (re)build, check the file as it is")
    _configure_cosim(sub)


def _configure_cosim(sub) -> None:
    from orchestrator.trial import PushSpec
    from orchestrator.cosim import DEFAULT_OUT_DIR, INPUTS, CosimConfig

    d = CosimConfig()
    p = sub.add_parser("cosim", help="co-simulate the FMU with the DART biped, compare theta with the trunk pitch")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--out", default=None, help="FMU path (default: dist/PendulumCart.fmu)")
    p.add_argument("--no-build", action="store_true", help="do not (re)build, use the file as it is")
    p.add_argument("--duration", type=positive_float, default=d.duration,
                   help=f"s of walking from reset (default {d.duration:g})")
    p.add_argument("--push", type=PushSpec.parse, default=None, metavar="J@T",
                   help="push of J N s from behind at T s (J@T:DX,DY for a direction; default none)")
    p.add_argument("--seed", type=non_negative_int, default=d.seed, help="seed of the simulated plant's noise")
    p.add_argument("--input", choices=INPUTS, default=d.input,
                   help="point whose horizontal acceleration drives the cart (default support)")
    p.add_argument("--l", type=positive_float, default=d.l, help=f"FMU pendulum length, m (default {d.l:g})")
    p.add_argument("--d", type=float, default=d.d, help=f"FMU hinge damping, N m s/rad (default {d.d:g})")
    p.add_argument("--start", type=float, default=d.start, help=f"s at which the FMU starts (default {d.start:g})")
    p.add_argument("--pitch-offset", type=float, default=d.pitch_offset,
                   help=f"trunk pitch of the balanced posture, rad (default CPG lean {d.pitch_offset:g})")
    p.add_argument("--out-dir", default=str(DEFAULT_OUT_DIR), help=f"figure directory (default {DEFAULT_OUT_DIR})")


def main(args: argparse.Namespace) -> int:
    from plant.fmu import build as fmu_build

    out = args.out or fmu_build.DEFAULT_OUT
    if args.fmu_command == "build":
        path = fmu_build.build_fmu(out)
        print(path)
        return 0
    if args.fmu_command == "check":
        from plant.fmu.check import run_checks

        report = run_checks(out, build=not args.no_build)
        if args.json:
            print(json.dumps(report, indent=2))
        else:
            _print_summary(report)
        return 0 if report["ok"] else 1
    if args.fmu_command == "cosim":
        from orchestrator.cosim import CosimConfig, run

        cfg = CosimConfig(duration=args.duration, push=args.push, seed=args.seed, input=args.input, l=args.l,
                          d=args.d, start=args.start, pitch_offset=args.pitch_offset)
        report = run(cfg, out, args.out_dir, build=not args.no_build)
        if args.json:
            print(json.dumps(report, indent=2))
        else:
            _print_cosim(report)
        return 0
    print(f"biped fmu: unknown subcommand {args.fmu_command!r}", file=sys.stderr)
    return 2


def _print_summary(report: dict) -> None:
    print(f"FMU                 {report['fmu']} ({'rebuilt from its sources' if report['rebuilt'] else 'up to date'})")
    print(f"validate messages   {report['validate_messages']}")
    for line in report.get("validate_problems", []):
        print(f"  - {line}")
    print(f"CS max |theta err|  {report['cs_max_err']:.3e} rad (limit {report['tolerances']['cs']:g})")
    print(f"ME max |theta err|  {report['me_max_err']:.3e} rad (limit {report['tolerances']['me']:g})")
    for name, p in report["profiles"].items():
        print(f"  {name:8s} CS {p['cs_max_err']:.2e}  ME {p['me_max_err']:.2e}  theta(1 s) {p['theta_end']:+.4f} rad")
    print(f"C defaults          max diff {report['defaults_max_diff']:g}")
    print(f"C host              {report['c_host']}")
    print(f"rebuild from src    {report['rebuild_from_sources']}")
    print("OK" if report["ok"] else "FAILED")


def _print_cosim(r: dict) -> None:
    def deg(v: float | None) -> str:
        return "  -  " if v is None else f"{v:6.2f}"

    a, s = r["anchored"], r["per_step"]
    print(f"input {r['input']}, l = {r['l']:g} m, d = {r['d']:g} N m s/rad, {r['duration']:g} s, push {r['push']}")
    print(f"free-running   RMSE {deg(r['rmse_deg'])} deg  after push {deg(r['rmse_after_push_deg'])} deg  "
          f"corr {r['corr']}  diverged after {r['diverged_after_s']} s")
    print(f"               ({r['free_running_note']})")
    print(f"anchored       RMSE {deg(a['rmse_deg'])} deg  after push {deg(a['rmse_after_push_deg'])} deg  corr {a['corr']}")
    print(f"step end ({s['n']:2d})  model {deg(s['rmse_deg'])} deg  hold {deg(s['hold_rmse_deg'])} deg")
    if "after_push" in s:
        ap = s["after_push"]
        print(f"  after push ({ap['n']})  model {deg(ap['rmse_deg'])} deg  hold {deg(ap['hold_rmse_deg'])} deg")
    print(f"fall           {r['fall']}")
    print(f"figure         {r['figure']}")
