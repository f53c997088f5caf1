"""Campaign report: fall probability vs push impulse (paper Fig. 4) and the
step-size error / trunk pitch after the push (paper Fig. 5).

Reads the ``results.sqlite`` of one campaign folder (schema in
:mod:`orchestrator.results`; only pushes with ``valid = 1`` count) and writes
``fig4_fall_probability.png``, ``fig5_after_push.png`` (only if the ``steps``
table has rows of valid pushes that did not fall) and ``report.md`` next to it. Impulses are in N·s, step sizes
in m (plotted in cm), trunk angles in rad (plotted in degrees). Figures are
drawn with matplotlib's Agg canvas directly (no pyplot, no display). Modes of
one campaign get the same pushes, so each mode is also compared with the one
before it push by push (exact McNemar test).
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from dataclasses import dataclass
from math import comb
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from scipy.optimize import minimize
from scipy.special import expit
from scipy.stats import norm

from orchestrator.results import DB_NAME

Z95 = float(norm.ppf(0.975))
MODE_ORDER = ("open_loop", "analytic", "learned", "learned_only")
MODE_COLOURS = {"open_loop": "0.25", "analytic": "tab:blue", "learned": "tab:red", "learned_only": "tab:green"}
OTHER_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
MAX_UNIQUE_BINS = 12  # at most this many distinct impulses: one bin per value
EQUAL_WIDTH_BINS = 10
SURVIVAL_LEVEL = 0.9  # "survived in >= 90 %" column of the summary table
SETTLED_ERROR = 0.01  # m: a step-size error below 1 cm counts as back on reference
SETTLED_MIN_SHARE = 0.5  # the steps "settled" looks at: those at least half of the pushes reach
FIG4_NAME = "fig4_fall_probability.png"
FIG5_NAME = "fig5_after_push.png"
FIG6_NAME = "fig6_learning_from_scratch.png"
REPORT_NAME = "report.md"


# ---------------------------------------------------------------- statistics

def wilson_interval(falls: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (Wilson 1927, JASA 22:209) for a binomial
    proportion ``falls / n``; ``z`` = 1.96 gives 95 %. (nan, nan) if n = 0."""
    if n == 0:
        return float("nan"), float("nan")
    p = falls / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if falls == 0 else max(0.0, centre - half)  # exact at the ends, no rounding residue
    hi = 1.0 if falls == n else min(1.0, centre + half)
    return float(lo), float(hi)


def choose_bins(impulses) -> np.ndarray:
    """Bin edges (N·s) over the tested impulse range: one bin per distinct
    impulse if there are at most 12 and each was tested at least twice on
    average (a fixed list of impulses), otherwise equal-width bins from the
    smallest to the largest impulse: 10, or fewer so that a bin holds about 3
    pushes or more."""
    all_j = np.asarray(impulses, dtype=float)
    j = np.unique(all_j)
    if j.size == 0:
        return np.array([0.0, 1.0])
    if j.size == 1:
        return np.array([j[0] - 0.5, j[0] + 0.5])
    if j.size <= MAX_UNIQUE_BINS and all_j.size >= 2 * j.size:
        mid = (j[1:] + j[:-1]) / 2
        return np.concatenate([[j[0] - (mid[0] - j[0])], mid, [j[-1] + (j[-1] - mid[-1])]])
    n_bins = int(np.clip(all_j.size // 3, 2, EQUAL_WIDTH_BINS))
    return np.linspace(j[0], j[-1], n_bins + 1)


@dataclass(frozen=True)
class FallCurve:
    """Binned fall probability; one entry per bin, impulses in N·s.

    ``centre`` is the mean impulse of the pushes in the bin (the midpoint of
    the bin edges if it is empty); ``p`` and the Wilson 95 % interval
    ``ci_lo``/``ci_hi`` are nan for empty bins."""

    lo: np.ndarray
    hi: np.ndarray
    centre: np.ndarray
    n: np.ndarray
    falls: np.ndarray
    p: np.ndarray
    ci_lo: np.ndarray
    ci_hi: np.ndarray


def fall_curve(impulses, fell, bins) -> FallCurve:
    """Fall probability per impulse bin. ``bins``: number of equal-width bins
    over the impulse range, or an increasing sequence of edges (N·s); the last
    bin includes its upper edge, impulses outside the edges are dropped."""
    j = np.asarray(impulses, dtype=float)
    y = np.asarray(fell, dtype=bool)
    if np.ndim(bins) == 0:
        edges = np.linspace(j.min(), j.max(), int(bins) + 1) if j.size else np.linspace(0.0, 1.0, int(bins) + 1)
    else:
        edges = np.asarray(bins, dtype=float)
    nb = edges.size - 1
    idx = np.searchsorted(edges, j, side="right") - 1
    idx[j == edges[-1]] = nb - 1
    inside = (idx >= 0) & (idx < nb)
    idx, j, y = idx[inside], j[inside], y[inside]
    n = np.bincount(idx, minlength=nb)
    falls = np.bincount(idx, weights=y, minlength=nb).astype(int)
    jsum = np.bincount(idx, weights=j, minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        centre = np.where(n > 0, jsum / n, (edges[1:] + edges[:-1]) / 2)
        p = np.where(n > 0, falls / n, np.nan)
    ci = np.array([wilson_interval(int(f), int(k)) for f, k in zip(falls, n)]).reshape(nb, 2)
    return FallCurve(edges[:-1], edges[1:], centre, n, falls, p, ci[:, 0], ci[:, 1])


@dataclass(frozen=True)
class LogisticFit:
    """p(J) = 1 / (1 + exp(-(a + b J))), J in N·s, b in 1/(N·s).

    ``j50`` = -a/b (N·s) with its 95 % delta-method interval ``j50_ci``;
    both None when not estimable, and then ``note`` says why: "> max tested"
    (no falls), "< min tested" (only falls), "no pushes" or "single impulse".
    ``note`` is "extrapolated" when the fitted J50 lies outside the tested
    range, "" otherwise. ``j_min``/``j_max``: tested impulse range."""

    a: float
    b: float
    cov: np.ndarray  # 2x2 covariance of (a, b)
    j50: float | None
    j50_ci: tuple[float, float] | None
    n: int
    falls: int
    j_min: float
    j_max: float
    note: str

    def label(self) -> str:
        """J50 and its interval as text, e.g. '1.02 [0.95, 1.09] N·s'."""
        if self.j50 is None:
            if self.note == "> max tested":
                return f"> {self.j_max:.2f} N·s (max tested)"
            if self.note == "< min tested":
                return f"< {self.j_min:.2f} N·s (min tested)"
            return f"n/a ({self.note})"
        lo, hi = self.j50_ci
        text = f"{self.j50:.2f} [{lo:.2f}, {hi:.2f}] N·s"
        return f"{text} (extrapolated)" if self.note == "extrapolated" else text


def _firth_objective(beta: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """Negative Firth-penalised log-likelihood of logistic regression on the
    design [1, x], and its gradient."""
    eta = beta[0] + beta[1] * x
    p = expit(eta)
    w = p * (1 - p)
    X = np.column_stack([np.ones_like(x), x])
    info = X.T @ (w[:, None] * X)
    sign, logdet = np.linalg.slogdet(info)
    if sign <= 0:
        return float("inf"), np.zeros(2)
    loglik = float(np.sum(y * eta - np.logaddexp(0.0, eta)))
    h = w * np.einsum("ij,jk,ik->i", X, np.linalg.inv(info), X)  # hat-matrix diagonal
    grad = X.T @ (y - p + h * (0.5 - p))
    return -(loglik + 0.5 * logdet), -grad


def fit_logistic(impulses, fell) -> LogisticFit:
    """Logistic regression of ``fell`` on the impulse (N·s).

    Maximises the log-likelihood with Firth's penalty 0.5·log det I(a, b)
    (Jeffreys prior; Firth 1993): it reduces the small-sample bias of the
    ML estimate and keeps it finite under perfect separation. The covariance
    of (a, b) is the inverse of the Fisher information X'WX at the estimate
    (the Hessian of the unpenalised negative log-likelihood), and the 95 %
    interval of J50 = -a/b follows from it by the delta method. J50 is None
    when the mode has no falls or only falls (see :class:`LogisticFit`)."""
    j = np.asarray(impulses, dtype=float)
    y = np.asarray(fell, dtype=float)
    n, falls = int(j.size), int(y.sum())
    nan2 = np.full((2, 2), np.nan)
    if n == 0:
        return LogisticFit(np.nan, np.nan, nan2, None, None, 0, 0, np.nan, np.nan, "no pushes")
    j_min, j_max = float(j.min()), float(j.max())
    if falls == 0 or falls == n:
        note = "> max tested" if falls == 0 else "< min tested"
        return LogisticFit(np.nan, np.nan, nan2, None, None, n, falls, j_min, j_max, note)
    if j_min == j_max:
        return LogisticFit(np.nan, np.nan, nan2, None, None, n, falls, j_min, j_max, "single impulse")
    m, s = float(j.mean()), float(j.std())
    x = (j - m) / s  # standardised impulse: well-conditioned optimisation
    res = minimize(_firth_objective, np.zeros(2), args=(x, y), jac=True, method="BFGS",
                   options={"gtol": 1e-9, "maxiter": 500})
    a_s, b_s = res.x
    # back to impulse units: a = a_s - b_s m / s, b = b_s / s
    T = np.array([[1.0, -m / s], [0.0, 1.0 / s]])
    a, b = T @ res.x
    w = expit(a_s + b_s * x) * (1 - expit(a_s + b_s * x))
    X = np.column_stack([np.ones_like(x), x])
    cov = T @ np.linalg.inv(X.T @ (w[:, None] * X)) @ T.T
    j50 = -a / b
    g = np.array([-1.0 / b, a / b**2])  # d(-a/b)/d(a, b)
    se = float(np.sqrt(g @ cov @ g))
    note = "extrapolated" if not j_min <= j50 <= j_max else ""
    return LogisticFit(float(a), float(b), cov, float(j50), (float(j50 - Z95 * se), float(j50 + Z95 * se)),
                       n, falls, j_min, j_max, note)


def largest_survived_bin(curve: FallCurve, level: float = SURVIVAL_LEVEL) -> tuple[float, float] | None:
    """Edges (N·s) of the highest non-empty bin survived in at least
    ``level`` of its pushes, or None if there is none."""
    ok = np.flatnonzero((curve.n > 0) & (curve.n - curve.falls >= level * curve.n))
    return (float(curve.lo[ok[-1]]), float(curve.hi[ok[-1]])) if ok.size else None


@dataclass(frozen=True)
class StepProfile:
    """Per step k = 1, 2, ... after the push: number of pushes with a k-th
    step, mean and sample std of the sagittal step-size error (m) and of the
    trunk pitch at the end of the step (rad), and the mean |error| (m)."""

    k: np.ndarray
    n: np.ndarray
    err_mean: np.ndarray
    err_std: np.ndarray
    abs_err_mean: np.ndarray
    pitch_mean: np.ndarray
    pitch_std: np.ndarray


def step_profile(per_push: list[np.ndarray]) -> StepProfile:
    """Synchronise the steps at the push. ``per_push``: one (steps, 2) array
    per push of [size_x - commanded_x (m), theta_pitch_e (rad)] in step order."""
    kmax = max((len(a) for a in per_push), default=0)
    if kmax == 0:
        e = np.empty(0)
        return StepProfile(np.arange(1, 1), np.zeros(0, dtype=int), e, e, e, e, e)
    grid = np.full((len(per_push), kmax, 2), np.nan)
    for i, a in enumerate(per_push):
        grid[i, :len(a)] = a
    n = np.sum(~np.isnan(grid[:, :, 0]), axis=0)
    mean = np.nanmean(grid, axis=0)
    ss = np.nansum((grid - mean) ** 2, axis=0)
    std = np.sqrt(ss / np.maximum(n - 1, 1)[:, None])
    std[n < 2] = np.nan
    abs_err = np.nanmean(np.abs(grid[:, :, 0]), axis=0)
    return StepProfile(np.arange(1, kmax + 1), n, mean[:, 0], std[:, 0], abs_err, mean[:, 1], std[:, 1])


def mean_error_first_steps(per_push: list[np.ndarray], n: int = 3) -> float:
    """Mean sagittal step-size error (m) over the first ``n`` steps after the push, pooled over the pushes
    (``per_push`` as for ``step_profile``); NaN without steps."""
    first = [a[:n, 0] for a in per_push]
    return float(np.mean(np.concatenate(first))) if first else float("nan")


def steps_to_settle(profile: StepProfile, tol: float = SETTLED_ERROR, min_share: float = SETTLED_MIN_SHARE) -> int | None:
    """First step k after which the mean |step-size error| stays below
    ``tol`` (m) for the rest of the window, or None if it never does. Only the
    steps that at least ``min_share`` of the pushes reach count: the window ends
    mid-step for some pushes, and a last step reached by one or two of them
    (those pushed at one phase) is no mean of the return."""
    reached = profile.n >= min_share * (profile.n[0] if profile.n.size else 0)
    k, err = profile.k[reached], profile.abs_err_mean[reached]
    above = np.flatnonzero(~(err < tol))
    if above.size == 0:
        return 1 if k.size else None
    last = int(above[-1])
    return int(k[last + 1]) if last + 1 < k.size else None


# ---------------------------------------------------------------- database

@dataclass(frozen=True)
class PairedFalls:
    """Two modes on the same pushes (a paired design): how often only one of them fell."""

    pairs: int  # pushes valid in both modes
    only_first: int  # the first mode fell, the second survived
    only_second: int
    p_value: float  # exact two-sided McNemar (binomial) test of only_first == only_second


def paired_falls(first: dict, second: dict) -> PairedFalls:
    """``first``/``second``: {push key: fell}; the exact McNemar test on the pushes both have."""
    keys = first.keys() & second.keys()
    b = sum(1 for k in keys if first[k] and not second[k])
    c = sum(1 for k in keys if second[k] and not first[k])
    n = b + c
    p = 1.0 if n == 0 else min(1.0, 2.0 * sum(comb(n, k) for k in range(min(b, c) + 1)) / 2.0 ** n)
    return PairedFalls(len(keys), b, c, p)


def _ordered_modes(modes) -> list[str]:
    known = [m for m in MODE_ORDER if m in modes]
    return known + sorted(m for m in modes if m not in MODE_ORDER)


def _colours(modes: list[str]) -> dict[str, str]:
    others = iter(OTHER_COLOURS * (1 + len(modes) // len(OTHER_COLOURS)))
    return {m: MODE_COLOURS.get(m) or next(others) for m in modes}


def _read(db: sqlite3.Connection) -> tuple[dict, dict, dict]:
    """Campaign row, valid pushes per mode and invalid-push counts per mode."""
    row = db.execute("SELECT name, file, file_hash, code_version FROM campaign WHERE id = 1").fetchone()
    campaign = dict(zip(("name", "file", "file_hash", "code_version"), row or ("unknown",) * 4))
    invalid = dict(db.execute("SELECT mode, COUNT(*) FROM pushes WHERE valid != 1 OR valid IS NULL GROUP BY mode"))
    pushes: dict[str, list[tuple]] = {m: [] for m in invalid}
    for mode, impulse, fell, rec, sizes in db.execute(
            "SELECT mode, impulse, fell, recovery_steps, step_sizes FROM pushes WHERE valid = 1 ORDER BY id"):
        pushes.setdefault(mode, []).append((impulse, bool(fell), rec, json.loads(sizes) if sizes else []))
    return campaign, pushes, invalid


def _read_falls(db: sqlite3.Connection) -> dict[str, dict[tuple[int, int], bool]]:
    """mode -> (repeat, push_index) -> fell, valid pushes only (the same key is the same push in every mode)."""
    out: dict[str, dict[tuple[int, int], bool]] = {}
    for mode, repeat, index, fell in db.execute("SELECT mode, repeat, push_index, fell FROM pushes WHERE valid = 1"):
        out.setdefault(mode, {})[(repeat, index)] = bool(fell)
    return out


def _by_repeat(falls: dict[str, dict[tuple[int, int], bool]]) -> dict[str, dict[int, list[bool]]]:
    """mode -> repeat -> fell per valid push in push order, for modes run with more than one repeat."""
    out: dict[str, dict[int, list[bool]]] = {}
    for mode, per_push in falls.items():
        for (repeat, _), fell in sorted(per_push.items()):
            out.setdefault(mode, {}).setdefault(repeat, []).append(fell)
    return {m: v for m, v in out.items() if len(v) > 1}


def _read_steps(db: sqlite3.Connection) -> dict[str, list[np.ndarray]]:
    """Per mode, one [error, pitch] array per valid, not fallen push, with its
    steps ordered by time after the push."""
    out: dict[str, dict[int, list]] = {}
    for mode, push_id, sx, cx, pitch in db.execute(
            "SELECT p.mode, s.push_id, s.size_x, s.commanded_x, s.theta_pitch_e FROM steps s "
            "JOIN pushes p ON p.id = s.push_id WHERE p.valid = 1 AND p.fell = 0 "
            "ORDER BY s.push_id, s.t_after_push, s.step_index"):
        out.setdefault(mode, {}).setdefault(push_id, []).append((sx - cx, pitch))
    return {m: [np.array(v, dtype=float) for v in d.values()] for m, d in out.items()}


# ---------------------------------------------------------------- figures

def _plot_fig4(path: Path, title: str, modes: list[str], curves: dict, fits: dict, colours: dict) -> None:
    fig = Figure(figsize=(7.5, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for mode in modes:
        c, f, col = curves[mode], fits[mode], colours[mode]
        ok = c.n > 0
        yerr = np.clip(np.vstack([c.p[ok] - c.ci_lo[ok], c.ci_hi[ok] - c.p[ok]]), 0.0, None)
        ax.errorbar(c.centre[ok], c.p[ok], yerr=yerr, fmt="o", color=col, capsize=3, ms=5,
                    label=f"{mode}: J50 {f.label()}")
        if np.isfinite(f.a):
            jj = np.linspace(f.j_min, f.j_max, 200)
            ax.plot(jj, expit(f.a + f.b * jj), "-", color=col, lw=1.5)
        if f.j50 is not None:
            lo, hi = f.j50_ci
            ax.errorbar([f.j50], [0.5], xerr=[[f.j50 - lo], [hi - f.j50]], fmt="D", color=col,
                        ms=7, capsize=5, elinewidth=2.5)
    ax.axhline(0.5, color="0.7", lw=0.8, ls=":")
    ax.set_xlabel("push impulse J (N·s)")
    ax.set_ylabel("probability to fall")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(f"Probability to fall vs push impulse — {title}")
    if modes:
        ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _plot_fig5(path: Path, title: str, profiles: dict, colours: dict) -> None:
    fig = Figure(figsize=(7.0, 6.0))
    FigureCanvasAgg(fig)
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
    fig.savefig(path, dpi=120)


def learning_curve(fell_by_repeat: dict[int, list[bool]]) -> dict:
    """Fig. 6: falls per push index over independent learning runs (repeats).

    Returns push_index (1-based), fall_rate per index, n per index,
    falls_before_first_survival per repeat (None if a run never survived),
    their median, and the fall rate over the pushes after each run's first
    survived push."""
    runs = [np.array(v, dtype=bool) for _, v in sorted(fell_by_repeat.items())]
    n_max = max((len(r) for r in runs), default=0)
    rate, n = [], []
    for i in range(n_max):
        col = [r[i] for r in runs if len(r) > i]
        rate.append(float(np.mean(col)))
        n.append(len(col))
    before, later = [], []
    for r in runs:
        survived = np.flatnonzero(~r)
        before.append(int(survived[0]) if survived.size else None)
        if survived.size:
            later.extend(r[survived[0] + 1:].tolist())
    known = [b for b in before if b is not None]
    return {"push_index": list(range(1, n_max + 1)), "fall_rate": rate, "n": n,
            "falls_before_first_survival": before,
            "median_falls_before_first_survival": float(np.median(known)) if len(known) == len(before) and known
            else None,
            "later_fall_rate": float(np.mean(later)) if later else None, "later_pushes": len(later)}


def _plot_fig6(path: Path, title: str, curves: dict, colours: dict) -> None:
    fig = Figure(figsize=(7.0, 4.0))
    FigureCanvasAgg(fig)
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
    fig.savefig(path, dpi=120)


# ---------------------------------------------------------------- entry point

def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "–" if v is None or not np.isfinite(v) else format(v, spec)


def write_report(out_dir: Path) -> dict:
    """Read ``out_dir/results.sqlite``; write Fig. 4 (and Fig. 5 if steps
    were recorded) and ``report.md`` into ``out_dir``. Returns per mode
    pushes, invalid, falls, fall_rate, j50 / j50_ci (N·s, None if not
    estimable), j50_label, a, b, survived_90 (bin edges, N·s),
    recovery_steps_mean, step_size_mean (m), plus the paths "figure",
    "report" and "fig5" (None without steps)."""
    out_dir = Path(out_dir)
    db_path = out_dir / DB_NAME
    if not db_path.exists():
        raise FileNotFoundError(db_path)
    db = sqlite3.connect(db_path)
    try:
        campaign, pushes, invalid = _read(db)
        steps = _read_steps(db)
        paired = _read_falls(db)
    finally:
        db.close()
    by_repeat = _by_repeat(paired)
    modes = _ordered_modes(set(pushes) | set(invalid))
    colours = _colours(modes)
    edges = choose_bins([p[0] for m in modes for p in pushes[m]])
    curves, fits, summary = {}, {}, {}
    for mode in modes:
        rows = pushes[mode]
        j = np.array([r[0] for r in rows], dtype=float)
        y = np.array([r[1] for r in rows], dtype=bool)
        curves[mode], fits[mode] = fall_curve(j, y, edges), fit_logistic(j, y)
        survived = [r for r in rows if not r[1]]
        sizes = [np.hypot(*s) for r in survived for s in r[3]]
        rec = [r[2] for r in survived if r[2] is not None]
        f = fits[mode]
        summary[mode] = {
            "pushes": len(rows), "invalid": int(invalid.get(mode, 0)), "falls": int(y.sum()),
            "fall_rate": float(y.mean()) if len(rows) else None,
            "j50": f.j50, "j50_ci": list(f.j50_ci) if f.j50_ci else [None, None], "j50_label": f.label(),
            "a": f.a if np.isfinite(f.a) else None, "b": f.b if np.isfinite(f.b) else None,
            "survived_90": largest_survived_bin(curves[mode]),
            "recovery_steps_mean": float(np.mean(rec)) if rec else None,
            "step_size_mean": float(np.mean(sizes)) if sizes else None,
        }
    title = campaign["name"]
    fig4 = out_dir / FIG4_NAME
    fitted = [m for m in modes if pushes[m]]
    _plot_fig4(fig4, title, fitted, curves, fits, colours)
    fig5 = None
    lines = [
        f"# Push campaign report: {title}", "",
        f"- campaign file: `{campaign['file']}`",
        f"- file hash (sha256): `{campaign['file_hash']}`",
        f"- code version: `{campaign['code_version']}`",
        f"- database: `{db_path.name}` (only pushes with valid = 1 count)", "",
        "## Pushes", "",
        "| mode | valid | invalid |", "|---|---:|---:|",
        *[f"| {m} | {summary[m]['pushes']} | {summary[m]['invalid']} |" for m in modes], "",
        "## Probability to fall (Fig. 4)", "",
        "| mode | pushes | falls | fall rate | J50 [95 % CI] | largest bin survived ≥ 90 % | "
        "mean recovery steps | mean \\|step size\\| (m) |",
        "|---|---:|---:|---:|---|---|---:|---:|",
    ]
    for m in fitted:
        s = summary[m]
        surv = "none" if s["survived_90"] is None else "[{:.2f}, {:.2f}] N·s".format(*s["survived_90"])
        lines.append(f"| {m} | {s['pushes']} | {s['falls']} | {_fmt(s['fall_rate'], '.1%')} | {s['j50_label']} | "
                     f"{surv} | {_fmt(s['recovery_steps_mean'])} | {_fmt(s['step_size_mean'], '.3f')} |")
    lines += [
        "",
        "Fall rates per impulse bin with Wilson 95 % intervals; logistic fit p(J) = 1/(1+exp(-(a+bJ))) by "
        "Firth-penalised maximum likelihood, J50 = -a/b with a delta-method 95 % interval. "
        "Recovery steps and |step size| (Euclidean, of the steps within the outcome window) are over the "
        "pushes survived.", "",
        f"![Probability to fall vs push impulse]({FIG4_NAME})", "",
    ]
    pairs = [(a, b) for a, b in zip(fitted, fitted[1:]) if a in paired and b in paired]
    if pairs:
        lines += ["## Paired comparison", "",
                  "The modes get the same pushes (impulse, time); per pair of modes, the pushes valid in both "
                  "where only one of them fell, and the exact two-sided McNemar test of equal fall rates.", "",
                  "| modes (A vs B) | paired pushes | only A fell | only B fell | p |", "|---|---:|---:|---:|---:|"]
        for a, b in pairs:
            pf = paired_falls(paired[a], paired[b])
            lines.append(f"| {a} vs {b} | {pf.pairs} | {pf.only_first} | {pf.only_second} | {pf.p_value:.3g} |")
            summary[b][f"paired_vs_{a}"] = dataclasses.asdict(pf)
        lines.append("")
    if steps:
        profiles = {m: step_profile(steps[m]) for m in modes if m in steps}
        fig5 = out_dir / FIG5_NAME
        _plot_fig5(fig5, title, profiles, colours)
        lines += ["## After the push (Fig. 5)", "",
                  "Steps synchronised at the push (step 1 = first step ending after it), over the valid pushes "
                  "survived. Error = measured sagittal step size − commanded (size_x − commanded_x). "
                  "'Settled from step' = first step from which the mean |error| stays below 1 cm for the "
                  "rest of the window (over the steps at least half of the pushes reach).", "",
                  "| mode | pushes | mean error steps 1–3 (cm) | steps 1, 2, 3 (cm) | settled from step |",
                  "|---|---:|---:|---|---:|"]
        for m, pr in profiles.items():
            mean3 = mean_error_first_steps(steps[m])
            per_step = ", ".join(_fmt(v * 100) for v in pr.err_mean[:3])
            k = steps_to_settle(pr)
            settled = str(k) if k is not None else f"not within {pr.k.size} steps"
            lines.append(f"| {m} | {len(steps[m])} | {_fmt(mean3 * 100)} | {per_step} | {settled} |")
            summary[m]["error_first3_mean"] = mean3
            summary[m]["steps_to_1cm"] = k
        lines += ["", f"![Step-size error and trunk pitch after the push]({FIG5_NAME})", ""]
    fig6 = None
    if by_repeat:
        curves6 = {m: learning_curve(v) for m, v in by_repeat.items()}
        fig6 = out_dir / FIG6_NAME
        _plot_fig6(fig6, title, curves6, colours)
        lines += ["## Learning from scratch (Fig. 6)", "",
                  "Each run (repeat) learns from zero; falls per push number over the runs.", "",
                  "| mode | runs | falls before the first survived push (per run) | median | "
                  "fall rate after it |", "|---|---:|---|---:|---:|"]
        for m, c in curves6.items():
            per_run = ", ".join("never" if b is None else str(b) for b in c["falls_before_first_survival"])
            lines.append(f"| {m} | {len(c['falls_before_first_survival'])} | {per_run} | "
                         f"{_fmt(c['median_falls_before_first_survival'], '.1f')} | "
                         f"{_fmt(c['later_fall_rate'], '.1%')} ({c['later_pushes']} pushes) |")
            summary[m]["learning_curve"] = c
        lines += ["", f"![Falls per push while learning from scratch]({FIG6_NAME})", ""]
    report = out_dir / REPORT_NAME
    report.write_text("\n".join(lines), encoding="utf-8")
    summary.update(figure=str(fig4), report=str(report), fig5=str(fig5) if fig5 else None,
                   fig6=str(fig6) if fig6 else None)
    return summary
