"""Campaign report: fall probability vs push impulse (paper Fig. 4), step-size error and trunk pitch after
the push (Fig. 5), falls while learning from scratch (Fig. 6) and ``report.md``, from one campaign folder's
``results.sqlite`` (valid pushes only). Modes of one campaign get the same pushes, so each mode is also
compared push by push with the one before it (exact McNemar test), and J50 is also fitted per quarter of the
step the pushes came in (the CPG phase at the push)."""

from __future__ import annotations

import dataclasses
from itertools import pairwise
from pathlib import Path

import numpy as np

from orchestrator.report import figures
from orchestrator.report.data import ModePushes, read_campaign
from orchestrator.report.figures import FIG4_NAME, FIG5_NAME, FIG6_NAME
from orchestrator.report.markdown import REPORT_NAME, document
from orchestrator.report.stats import (FallCurve, LogisticFit, PairedFalls, PairedReturn, PairedStepError, StepProfile,
                                       choose_bins, fall_curve, falls_by_repeat, fit_logistic, fits_by_step_phase,
                                       largest_survived_bin, learning_curve, mean_error_first_steps, paired_falls,
                                       paired_return, paired_step_error, step_profile, steps_to_settle,
                                       wilson_interval)
from orchestrator.results import DB_NAME

__all__ = ["FallCurve", "LogisticFit", "PairedFalls", "PairedReturn", "PairedStepError", "StepProfile", "choose_bins",
           "fall_curve", "fit_logistic", "fits_by_step_phase", "largest_survived_bin", "learning_curve",
           "mean_error_first_steps", "paired_falls", "paired_return", "paired_step_error", "step_profile",
           "steps_to_settle", "wilson_interval", "write_report"]

MODE_ORDER = ("open_loop", "analytic", "learned", "learned_only")  # report order; other modes follow by name


def _j50_fields(fit: LogisticFit) -> dict:
    """The summary's J50 keys of one fit: j50 and j50_ci (N·s, None where not estimable) and j50_label."""
    return {"j50": fit.j50, "j50_ci": list(fit.j50_ci) if fit.j50_ci else [None, None], "j50_label": fit.label()}


def _mode_summary(p: ModePushes, curve: FallCurve, fit: LogisticFit) -> dict:
    survived = np.flatnonzero(~p.fell)
    sizes = [np.hypot(*s) for i in survived for s in p.step_sizes[i]]
    rec = [p.recovery_steps[i] for i in survived if p.recovery_steps[i] is not None]
    return {"pushes": int(p.fell.size), "invalid": p.invalid, "falls": int(p.fell.sum()),
            "walking_falls": p.walking_falls,
            "fall_rate": float(p.fell.mean()) if p.fell.size else None,
            **_j50_fields(fit),
            "a": fit.a if np.isfinite(fit.a) else None, "b": fit.b if np.isfinite(fit.b) else None,
            "survived_90": largest_survived_bin(curve),
            "recovery_steps_mean": float(np.mean(rec)) if rec else None,
            "step_size_mean": float(np.mean(sizes)) if sizes else None}


def _rounded(values: np.ndarray, digits: int) -> list[float | None]:
    return [round(float(v), digits) if np.isfinite(v) else None for v in values]


def write_report(out_dir: Path) -> dict:
    """Read ``out_dir/results.sqlite``; write Fig. 4, Fig. 5 (if steps were recorded), Fig. 6 (if a mode ran
    several repeats) and ``report.md`` into ``out_dir``. Returns per mode pushes, invalid, falls, fall_rate,
    j50 / j50_ci (N·s, None if not estimable), j50_label, a, b, survived_90 (bin edges, N·s),
    recovery_steps_mean, step_size_mean (m), walking_falls, paired_vs_<previous mode>, by_step_phase (J50 over the
    pushes of each quarter of the step, if the pushes have phases and more than one impulse), error_first3_mean (m),
    steps_to_1cm, per_step (n, mean and mean |step-size error| in m, trunk pitch at step end in deg, per step
    after the push), step_error_vs_<previous mode with steps> (PairedStepError per span of steps, m),
    return_vs_<previous mode with steps> (PairedReturn: the step each push is back inside the walk's own noise),
    learning_curve where they apply, and the paths "figure", "report", "fig5" and "fig6"
    (None if not drawn)."""
    out_dir = Path(out_dir)
    campaign, pushes = read_campaign(out_dir / DB_NAME)
    modes = [m for m in MODE_ORDER if m in pushes] + sorted(m for m in pushes if m not in MODE_ORDER)
    fitted = [m for m in modes if pushes[m].fell.size]
    edges = choose_bins([j for m in modes for j in pushes[m].impulse])
    curves = {m: fall_curve(pushes[m].impulse, pushes[m].fell, edges) for m in modes}
    fits = {m: fit_logistic(pushes[m].impulse, pushes[m].fell) for m in modes}
    summary = {m: _mode_summary(pushes[m], curves[m], fits[m]) for m in modes}
    paired = {(a, b): paired_falls(pushes[a].fell_by_key(), pushes[b].fell_by_key())
              for a, b in pairwise(fitted)}
    for (a, b), pf in paired.items():
        summary[b][f"paired_vs_{a}"] = dataclasses.asdict(pf)
    by_phase = {m: bins for m in fitted if fits[m].note != "single impulse"  # no curve to split (Fig. 5, 6)
                and (bins := fits_by_step_phase(pushes[m].phase, pushes[m].impulse, pushes[m].fell))}
    for m, bins in by_phase.items():
        summary[m]["by_step_phase"] = [{"from": b.lo, "to": b.hi, "pushes": b.fit.n, "falls": b.fit.falls,
                                        **_j50_fields(b.fit)} for b in bins]
    per_push = {m: list(pushes[m].steps.values()) for m in modes if pushes[m].steps}
    profiles = {m: step_profile(steps) for m, steps in per_push.items()}
    for m, pr in profiles.items():
        summary[m]["error_first3_mean"] = mean_error_first_steps(per_push[m])
        summary[m]["steps_to_1cm"] = steps_to_settle(pr)
        summary[m]["per_step"] = {"n": pr.n.tolist(), "error_mean_m": _rounded(pr.err_mean, 4),
                                  "abs_error_m": _rounded(pr.abs_err_mean, 4),
                                  "pitch_deg": _rounded(np.degrees(pr.pitch_mean), 2)}
    step_errors = {(a, b): paired_step_error(pushes[a].steps, pushes[b].steps) for a, b in pairwise(profiles)}
    for (a, b), spans in step_errors.items():
        summary[b][f"step_error_vs_{a}"] = [dataclasses.asdict(span) for span in spans]
    returns = {(a, b): paired_return(pushes[a].steps, pushes[b].steps) for a, b in pairwise(profiles)}
    for (a, b), back in returns.items():
        summary[b][f"return_vs_{a}"] = dataclasses.asdict(back)
    runs = {m: falls_by_repeat(pushes[m].fell_by_key()) for m in modes}
    learning = {m: learning_curve(r, falls_by_repeat(pushes[m].follows_by_key())) for m, r in runs.items()
                if len(r) > 1}
    for m, c in learning.items():
        summary[m]["learning_curve"] = c

    colours = figures.mode_colours(modes)
    fig4 = out_dir / FIG4_NAME
    fig5 = out_dir / FIG5_NAME if profiles else None
    fig6 = out_dir / FIG6_NAME if learning else None
    figures.fall_probability(fig4, campaign.name, {m: curves[m] for m in fitted}, fits, colours)
    if fig5:
        figures.after_push(fig5, campaign.name, profiles, colours)
    if fig6:
        figures.learning_from_scratch(fig6, campaign.name, learning, colours)
    report = out_dir / REPORT_NAME
    report.write_text(document(campaign, DB_NAME, summary, paired, by_phase, profiles, learning, step_errors,
                                returns),
                      encoding="utf-8")
    summary.update(figure=str(fig4), report=str(report), fig5=str(fig5) if fig5 else None,
                   fig6=str(fig6) if fig6 else None)
    return summary
