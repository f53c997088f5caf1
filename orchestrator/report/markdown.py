"""The text of ``report.md``: campaign provenance, push counts and one section per figure."""

from __future__ import annotations

import numpy as np

from orchestrator.report.data import Campaign
from orchestrator.report.figures import FIG4_NAME, FIG5_NAME, FIG6_NAME
from orchestrator.report.stats import (NOISE_QUANTILE, NOISE_STEPS, RETURN_STEPS, PairedFalls, PairedReturn,
                                       PairedStepError, PhaseBin, StepProfile)

REPORT_NAME = "report.md"


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "–" if v is None or not np.isfinite(v) else format(v, spec)


def _header(campaign: Campaign, db_name: str, summary: dict[str, dict]) -> list[str]:
    whose = "" if campaign.backend == "in-process" else " of the orchestrator (the services may run in another)"
    return [f"# Push campaign report: {campaign.name}", "",
            f"- campaign file: `{campaign.file}`",
            f"- file hash (sha256): `{campaign.file_hash}`",
            f"- code version: `{campaign.code_version}`{_other_versions(campaign)}, backend: {campaign.backend}",
            f"- environment{whose}: {campaign.environment}{_other_environments(campaign)}",
            "- parameters: the resolved tree is stored in the database (`SELECT params FROM campaign`); "
            "`biped params --campaign FILE` prints it for the file",
            f"- database: `{db_name}` (only pushes with valid = 1 count)", "",
            "## Pushes", "",
            "| mode | valid | invalid | falls while walking, before the push (retried) |", "|---|---:|---:|---:|",
            *[f"| {m} | {s['pushes']} | {s['invalid']} | {s['walking_falls']} |" for m, s in summary.items()], ""]


def _fall_probability(summary: dict[str, dict]) -> list[str]:
    lines = ["## Probability to fall (Fig. 4)", "",
             "| mode | pushes | falls | fall rate | J50 [95 % CI] | largest bin survived ≥ 90 % | "
             "mean recovery steps | mean \\|step size\\| (m) |",
             "|---|---:|---:|---:|---|---|---:|---:|"]
    for m, s in summary.items():
        if not s["pushes"]:
            continue
        surv = "none" if s["survived_90"] is None else "[{:.2f}, {:.2f}] N·s".format(*s["survived_90"])
        lines.append(f"| {m} | {s['pushes']} | {s['falls']} | {_fmt(s['fall_rate'], '.1%')} | {s['j50_label']} | "
                     f"{surv} | {_fmt(s['recovery_steps_mean'])} | {_fmt(s['step_size_mean'], '.3f')} |")
    return lines + [
        "",
        "Fall rates per impulse bin with Wilson 95 % intervals; logistic fit p(J) = 1/(1+exp(-(a+bJ))) by "
        "Firth-penalised maximum likelihood, J50 = -a/b with a delta-method 95 % interval. "
        "Recovery steps and |step size| (Euclidean, of the steps within the outcome window) are over the "
        "pushes survived.", "",
        f"![Probability to fall vs push impulse]({FIG4_NAME})", ""]


def _paired(paired: dict[tuple[str, str], PairedFalls]) -> list[str]:
    return ["## Paired comparison", "",
            "The modes get the same pushes (impulse, time); per pair of modes, the pushes valid in both "
            "where only one of them fell, and the exact two-sided McNemar test of equal fall rates.", "",
            "| modes (A vs B) | paired pushes | only A fell | only B fell | p |", "|---|---:|---:|---:|---:|",
            *[f"| {a} vs {b} | {pf.pairs} | {pf.only_first} | {pf.only_second} | {pf.p_value:.3g} |"
              for (a, b), pf in paired.items()], ""]


def _by_step_phase(by_phase: dict[str, list[PhaseBin]]) -> list[str]:
    bins = next(iter(by_phase.values()))
    head = " | ".join(f"{b.lo:.0%}–{b.hi:.0%}" for b in bins)
    return ["## By where in the step the push came", "",
            "J50 [95 % CI] and falls / pushes over the pushes of each part of the step (step fraction since the "
            "CPG's support exchange at the push; the same logistic fit as above).", "",
            f"| mode | {head} |", "|---|" + "---|" * len(bins),
            *[f"| {m} | " + " | ".join(f"{b.fit.label()} ({b.fit.falls} / {b.fit.n})" for b in row) + " |"
              for m, row in by_phase.items()], ""]


def _after_push(profiles: dict[str, StepProfile], summary: dict[str, dict]) -> list[str]:
    lines = ["## After the push (Fig. 5)", "",
             "Steps synchronised at the push (step 1 = first step ending after it), over the valid pushes "
             "survived. Error = measured sagittal step size − commanded (size_x − commanded_x). "
             "'Settled from step' = first step from which the mean |error| stays below 1 cm for the "
             "rest of the window (over the steps at least half of the pushes reach).", "",
             "| mode | pushes | mean error steps 1–3 (cm) | steps 1, 2, 3 (cm) | settled from step |",
             "|---|---:|---:|---|---:|"]
    for m, pr in profiles.items():
        per_step = ", ".join(_fmt(v * 100) for v in pr.err_mean[:3])
        k = summary[m]["steps_to_1cm"]
        settled = str(k) if k is not None else f"not within {pr.k.size} steps"
        lines.append(f"| {m} | {pr.n[0]} | {_fmt(summary[m]['error_first3_mean'] * 100)} | {per_step} | {settled} |")
    return lines + ["", f"![Step-size error and trunk pitch after the push]({FIG5_NAME})", ""]


def _paired_step_error(step_errors: dict[tuple[str, str], list[PairedStepError]]) -> list[str]:
    spans = next(iter(step_errors.values()))
    head = " | ".join(f"steps {s.first_step}–{s.last_step}: A, B | B − A [95 % CI] | p" for s in spans)
    lines = ["### Step error push by push", "",
             "Over the pushes both modes survived (the same push): each push's mean |step-size error| over a span "
             "of steps after it (cm), its mean over the pushes, the difference B − A with its 95 % interval "
             "(paired t) and the two-sided Wilcoxon signed-rank p. The first span holds the capture steps, the "
             "second the return to the reference.", "",
             f"| modes (A vs B) | pushes | {head} |", "|---|---:|" + "---:|---|---:|" * len(spans)]
    for (a, b), row in step_errors.items():
        cells = " | ".join(f"{_fmt(s.first * 100)}, {_fmt(s.second * 100)} | {_fmt(s.difference * 100)} "
                           f"[{_fmt(s.ci[0] * 100)}, {_fmt(s.ci[1] * 100)}] | {_fmt(s.p_value, '.2g')}" for s in row)
        lines.append(f"| {a} vs {b} | {row[0].pushes} | {cells} |")
    return lines + [""]


def _paired_return(returns: dict[tuple[str, str], PairedReturn]) -> list[str]:
    lines = ["Back on the reference, push by push: a push's return step is the first step after it from which "
             f"every step up to step {RETURN_STEPS} has a |step-size error| inside the walk's own step noise (the "
             f"band: the {NOISE_QUANTILE * 100:.0f} % quantile of mode A's |errors| over steps "
             f"{NOISE_STEPS[0]}–{NOISE_STEPS[1]}, against which B is measured too), 1 if all are; over the pushes "
             "both survived with that many steps: the mean return step, the difference B − A with its 95 % "
             "interval (paired t), the pushes each mode was back from sooner and the Wilcoxon p.", "",
             "| modes (A vs B) | band (cm) | pushes | return step: A, B | B − A [95 % CI] | A sooner | B sooner | p |",
             "|---|---:|---:|---:|---|---:|---:|---:|"]
    for (a, b), r in returns.items():
        lines.append(f"| {a} vs {b} | {_fmt(r.band * 100)} | {r.pushes} | {_fmt(r.first)}, {_fmt(r.second)} | "
                     f"{_fmt(r.difference)} [{_fmt(r.ci[0])}, {_fmt(r.ci[1])}] | {r.sooner_first} | "
                     f"{r.sooner_second} | {_fmt(r.p_value, '.2g')} |")
    return lines + [""]


def _learning(curves: dict[str, dict]) -> list[str]:
    lines = ["## Learning from scratch (Fig. 6)", "",
             "Each run (repeat) learns from zero; falls per push number over the runs. After the first survived "
             "push, a push either starts a new trial (the previous one fell: reset, then `walk.startup` s of walking) "
             "or follows a survived push in its trial (`push.settle` s later: the robot may still be recovering).", "",
             "| mode | runs | falls before the first survived push (per run) | median | "
             "fall rate after it | in a new trial | after a survived push | fall rate from push 4 |",
             "|---|---:|---|---:|---:|---:|---:|---:|"]
    for m, c in curves.items():
        per_run = ", ".join("never" if b is None else str(b) for b in c["falls_before_first_survival"])
        split = [f"{_fmt(f / n if n else None, '.0%')} ({f} of {n})" for f, n in
                 (c.get("later_new_trial", (0, 0)), c.get("later_following", (0, 0)))]
        lines.append(f"| {m} | {len(c['falls_before_first_survival'])} | {per_run} | "
                     f"{_fmt(c['median_falls_before_first_survival'], '.1f')} | "
                     f"{_fmt(c['later_fall_rate'], '.1%')} ({c['later_pushes']} pushes) | {split[0]} | {split[1]} | "
                     f"{_fmt(c['fall_rate_from'], '.1%')} ({c['pushes_from']} pushes) |")
    return lines + ["", f"![Falls per push while learning from scratch]({FIG6_NAME})", ""]


def _exploration(campaign: Campaign) -> list[str]:
    during = "frozen (they measure only what exploring taught)" if not campaign.learn_from_pushes else "learning"
    return ["## Self-exploration before the first push", "",
            "Each learning run first walked without pushes, learning while it disturbed its own steps "
            f"(`[params.learner.explore]`); during the measured pushes the learner was {during}.", "",
            "| mode | runs | trials | walked (min, all runs) | falls | falls per run |", "|---|---:|---:|---:|---:|---:|",
            *[f"| {m} | {e.runs} | {e.trials} | {e.walked / 60:.1f} | {e.falls} | {e.falls / e.runs:.1f} |"
              for m, e in campaign.exploration.items()], ""]


def _training(campaign: Campaign) -> list[str]:
    during = "frozen (they measure what training taught)" if not campaign.learn_from_pushes else "learning on"
    return ["## Training pushes before the measured ones", "",
            "Each learning run first learned from its training pushes (`[train]`: drawn as the measured ones, "
            f"from their own seeds and trials); during the measured pushes the learner was {during}.", "",
            "| mode | runs | training pushes | invalid | falls | fall rate, first quarter | last quarter |",
            "|---|---:|---:|---:|---:|---:|---:|",
            *[f"| {m} | {t.runs} | {t.pushes} | {t.invalid} | {t.falls} | {_rate(*t.first_quarter)} | "
              f"{_rate(*t.last_quarter)} |" for m, t in campaign.training.items()], ""]


def _rate(falls: int, pushes: int) -> str:
    return f"{falls / pushes:.1%} ({falls} of {pushes})" if pushes else "n/a"


def document(campaign: Campaign, db_name: str, summary: dict[str, dict], paired: dict[tuple[str, str], PairedFalls],
             by_phase: dict[str, list[PhaseBin]], profiles: dict[str, StepProfile], learning: dict[str, dict],
             step_errors: dict[tuple[str, str], list[PairedStepError]],
             returns: dict[tuple[str, str], PairedReturn]) -> str:
    """report.md. ``summary``: per mode in report order, as returned by ``write_report``; ``paired``,
    ``by_phase`` (fits per part of the step), ``profiles``, ``step_errors`` and ``returns`` (paired per pair of
    modes) and ``learning`` (learning curves): the sections after Fig. 4, each left out if empty."""
    lines = _header(campaign, db_name, summary)
    if campaign.exploration:
        lines += _exploration(campaign)
    if campaign.training:
        lines += _training(campaign)
    lines += _fall_probability(summary)
    if paired:
        lines += _paired(paired)
    if by_phase:
        lines += _by_step_phase(by_phase)
    if profiles:
        lines += _after_push(profiles, summary)
    if step_errors:
        lines += _paired_step_error(step_errors)
    if returns:
        lines += _paired_return(returns)
    if learning:
        lines += _learning(learning)
    return "\n".join(lines)


def _other_environments(campaign) -> str:
    """Other numerical environments that measured trials (a --resume elsewhere), with their trial counts."""
    others = {e: n for e, n in campaign.trial_environments.items() if e != campaign.environment}
    if not others:
        return ""
    return " (trials also measured in " + "; ".join(f"{e}: {n}" for e, n in sorted(others.items())) + ")"


def _other_versions(campaign) -> str:
    """Other code versions that measured trials (a --resume on newer code), with their trial counts."""
    others = {v: n for v, n in campaign.trial_code_versions.items() if v != campaign.code_version}
    if not others:
        return ""
    return " (trials also measured with " + ", ".join(f"`{v}`: {n}" for v, n in sorted(others.items())) + ")"
