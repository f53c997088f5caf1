"""One campaign file run on two stacks (e.g. the simulator and the robot gateway): per mode, the fall
rates with their Wilson 95 % intervals, whether the intervals overlap, and an exact McNemar test on the
pushes both measured (the same planned push, impulse and delay, on either stack)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.report.data import ModePushes, read_campaign
from orchestrator.report.stats import paired_falls, wilson_interval
from orchestrator.results import DB_NAME

MAX_IMPULSE_LEVELS = 10  # a campaign with at most this many distinct impulses is also compared per impulse


class CompareError(ValueError):
    """Two folders that do not hold the same campaign."""


def _rate(fell: np.ndarray) -> dict:
    falls, n = int(fell.sum()), int(fell.size)
    lo, hi = wilson_interval(falls, n) if n else (None, None)
    return {"pushes": n, "falls": falls, "fall_rate": falls / n if n else None, "ci95": [lo, hi]}


def _overlap(a: dict, b: dict) -> bool | None:
    if a["pushes"] == 0 or b["pushes"] == 0:
        return None
    return a["ci95"][0] <= b["ci95"][1] and b["ci95"][0] <= a["ci95"][1]


def _mode(a: ModePushes, b: ModePushes) -> dict:
    first, second = _rate(a.fell), _rate(b.fell)
    paired = paired_falls(a.fell_by_key(), b.fell_by_key())
    out = {"first": first, "second": second, "intervals_overlap": _overlap(first, second),
           "paired": {"pairs": paired.pairs, "only_first_fell": paired.only_first,
                      "only_second_fell": paired.only_second, "mcnemar_p": paired.p_value}}
    levels = np.unique(np.round(np.concatenate([a.impulse, b.impulse]), 3))
    if len(levels) <= MAX_IMPULSE_LEVELS:
        out["per_impulse"] = {f"{j:g}": {"first": _rate(a.fell[np.round(a.impulse, 3) == j]),
                                         "second": _rate(b.fell[np.round(b.impulse, 3) == j])} for j in levels}
    return out


def compare_campaigns(first: Path, second: Path) -> dict:
    """The comparison of the module docstring for two campaign folders of the same campaign file."""
    (ca, pa), (cb, pb) = read_campaign(Path(first) / DB_NAME), read_campaign(Path(second) / DB_NAME)
    if ca.file_hash != cb.file_hash:
        raise CompareError(f"{first} and {second} hold different campaigns ({ca.name} {ca.file_hash[:12]} vs "
                           f"{cb.name} {cb.file_hash[:12]})")
    modes = [m for m in pa if m in pb]
    return {"campaign": ca.name,
            "first": {"dir": str(first), "backend": ca.backend, "code_version": ca.code_version,
                      "environment": ca.environment},
            "second": {"dir": str(second), "backend": cb.backend, "code_version": cb.code_version,
                       "environment": cb.environment},
            "modes": {m: _mode(pa[m], pb[m]) for m in modes}}


def format_comparison(c: dict) -> str:
    """The comparison as a markdown table, one row per mode (and impulse)."""
    def cell(r: dict) -> str:
        if not r["pushes"]:
            return "-"
        return f"{r['falls']}/{r['pushes']} = {r['fall_rate']:.0%} [{r['ci95'][0]:.0%}, {r['ci95'][1]:.0%}]"

    lines = [f"campaign {c['campaign']}: first = {c['first']['backend']}, second = {c['second']['backend']}", "",
             *([f"environments differ: first {c['first']['environment']}; second {c['second']['environment']}", ""]
               if c["first"]["environment"] != c["second"]["environment"] else []),
             "| mode | impulse (N·s) | first: falls [95 % CI] | second: falls [95 % CI] | intervals overlap | "
             "paired: only first / only second fell, McNemar p |", "|---|---|---|---|---|---|"]
    for mode, m in c["modes"].items():
        p = m["paired"]
        lines.append(f"| {mode} | all | {cell(m['first'])} | {cell(m['second'])} | "
                     f"{'yes' if m['intervals_overlap'] else 'no'} | {p['only_first_fell']} / {p['only_second_fell']}, "
                     f"p = {p['mcnemar_p']:.2f} ({p['pairs']} pairs) |")
        for j, r in m.get("per_impulse", {}).items():
            lines.append(f"| {mode} | {j} | {cell(r['first'])} | {cell(r['second'])} | "
                         f"{'yes' if _overlap(r['first'], r['second']) else 'no'} | |")
    return "\n".join(lines)
