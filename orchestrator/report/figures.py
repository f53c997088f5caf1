"""The report's figures, drawn on matplotlib's Agg canvas (no pyplot, no display) and saved as PNG.
Impulses in N·s, step-size errors plotted in cm, trunk pitch in degrees."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from scipy.special import expit

from orchestrator.report.stats import FallCurve, LogisticFit, StepProfile, wilson_interval

FIG4_NAME = "fig4_fall_probability.png"
FIG5_NAME = "fig5_after_push.png"
FIG6_NAME = "fig6_learning_from_scratch.png"
MODE_COLOURS = {"open_loop": "0.25", "analytic": "tab:blue", "learned": "tab:red", "learned_only": "tab:green"}
OTHER_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
DPI = 120
SINGLE_IMPULSE_HALF_RANGE = 0.5  # N·s of x axis either side of a campaign's only impulse


def mode_colours(modes: list[str]) -> dict[str, str]:
    """A colour per mode: fixed for the known modes, the others in turn from OTHER_COLOURS."""
    others = iter(OTHER_COLOURS * (1 + len(modes) // len(OTHER_COLOURS)))
    return {m: MODE_COLOURS.get(m) or next(others) for m in modes}


def _figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig


def fall_probability(path: Path, title: str, curves: dict[str, FallCurve], fits: dict[str, LogisticFit],
                     colours: dict[str, str]) -> Figure:
    """Fig. 4: binned fall rates with Wilson intervals, the logistic fit and J50 with its interval, per mode.
    The x axis spans the tested impulses (a single one: +-SINGLE_IMPULSE_HALF_RANGE around it); a J50 outside
    them is drawn as an arrow at the range's edge, not as a point (the legend gives the bound)."""
    fig = _figure((7.5, 4.8))
    ax = fig.subplots()
    tested = [(f.j_min, f.j_max) for f in fits.values() if f.n and np.isfinite(f.j_min)]
    lo_all, hi_all = (min(t[0] for t in tested), max(t[1] for t in tested)) if tested else (np.nan, np.nan)
    one_impulse = not tested or hi_all - lo_all < 1e-6  # Fig. 5 and 6 campaigns push with one impulse
    span = 2 * SINGLE_IMPULSE_HALF_RANGE if one_impulse else hi_all - lo_all
    for k, (mode, c) in enumerate(curves.items()):
        f, col = fits[mode], colours[mode]
        ok = c.n > 0
        yerr = np.clip(np.vstack([c.p[ok] - c.ci_lo[ok], c.ci_hi[ok] - c.p[ok]]), 0.0, None)
        dodge = (k - (len(curves) - 1) / 2) * 0.012 * span  # the modes' bins side by side, not on top
        ax.errorbar(c.centre[ok] + dodge, c.p[ok], yerr=yerr, fmt="o", color=col, capsize=3, ms=5,
                    label=f"{mode}: J50 {f.label()}")
        if np.isfinite(f.a):
            jj = np.linspace(f.j_min, f.j_max, 200)
            ax.plot(jj, expit(f.a + f.b * jj), "-", color=col, lw=1.5)
        if f.j50 is not None and f.note != "extrapolated":
            lo, hi = f.j50_ci
            ax.errorbar([f.j50], [0.5], xerr=[[f.j50 - lo], [hi - f.j50]], fmt="D", color=col,
                        ms=7, capsize=5, elinewidth=2.5)
        elif f.note in ("extrapolated", "> max tested", "< min tested") and c.n.sum():
            beyond = f.note == "> max tested" or (f.j50 is not None and f.j50 > f.j_max)
            edge = f.j_max if beyond else f.j_min
            ax.annotate("", xy=(edge + (0.04 if beyond else -0.04) * span, 0.5), xytext=(edge, 0.5),
                        arrowprops=dict(arrowstyle="-|>", color=col, lw=2.0))
    ax.axhline(0.5, color="0.7", lw=0.8, ls=":")
    if np.isfinite(lo_all):
        margin = SINGLE_IMPULSE_HALF_RANGE if one_impulse else 0.06 * span
        ax.set_xlim(lo_all - margin, hi_all + margin)
    ax.set_xlabel("push impulse J (N·s)")
    ax.set_ylabel("probability to fall")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(f"Probability to fall vs push impulse — {title}")
    if curves:
        ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return fig


def after_push(path: Path, title: str, profiles: dict[str, StepProfile], colours: dict[str, str]) -> None:
    """Fig. 5: mean ± std of the step-size error and of the trunk pitch per step after the push, per mode."""
    fig = _figure((7.0, 6.0))
    ax_e, ax_p = fig.subplots(2, 1, sharex=True)
    for mode, pr in profiles.items():
        col = colours[mode]
        for ax, mean, std, scale in ((ax_e, pr.err_mean, pr.err_std, 100.0),
                                     (ax_p, pr.pitch_mean, pr.pitch_std, 180.0 / np.pi)):
            ax.plot(pr.k, mean * scale, "o-", color=col, label=mode, ms=4)
            ax.fill_between(pr.k, (mean - std) * scale, (mean + std) * scale, color=col, alpha=0.2, lw=0)
    ax_e.axhline(0.0, color="0.5", lw=0.8)
    ax_p.axhline(0.0, color="0.5", lw=0.8)
    ax_e.set_ylabel("step-size error $S_x - \\tilde S_x$ (cm)")
    ax_p.set_ylabel("trunk pitch at step end $\\theta_E$ (deg)")
    ax_p.set_xlabel("step after the push")
    ax_p.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax_e.set_title(f"After the push (mean ± std over pushes survived) — {title}")
    ax_e.legend(fontsize=8)
    for ax in (ax_e, ax_p):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)


def learning_from_scratch(path: Path, title: str, curves: dict[str, dict], colours: dict[str, str]) -> None:
    """Fig. 6: fraction of runs that fell per push number with Wilson intervals; ``curves`` from
    :func:`~orchestrator.report.stats.learning_curve`, per mode."""
    fig = _figure((7.0, 4.0))
    ax = fig.subplots()
    for mode, c in curves.items():
        lo, hi = zip(*(wilson_interval(round(r * k), k) for r, k in zip(c["fall_rate"], c["n"])))
        ax.errorbar(c["push_index"], c["fall_rate"], yerr=[np.subtract(c["fall_rate"], lo),
                    np.subtract(hi, c["fall_rate"])], fmt="o-", color=colours[mode], capsize=3, label=mode)
    ax.set_xlabel("push number")
    ax.set_ylabel("fraction of runs that fell")
    ax.set_ylim(-0.03, 1.03)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"Learning from scratch (Wilson 95 % intervals) — {title}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
