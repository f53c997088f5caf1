"""Statistics of a push campaign: binned fall probability with Wilson intervals, the Firth logistic fit and
J50, the paired McNemar test, step profiles after the push, their paired step errors and return steps, and
learning curves. Pure functions, no I/O."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.special import expit
from scipy.stats import binomtest, norm, wilcoxon
from scipy.stats import t as t_dist

Z95 = float(norm.ppf(0.975))
MAX_UNIQUE_BINS = 12  # at most this many distinct impulses: one bin per value
EQUAL_WIDTH_BINS = 10
SURVIVAL_LEVEL = 0.9  # "survived in >= 90 %" column of the summary table
SETTLED_ERROR = 0.01  # m: a step-size error below 1 cm counts as back on reference
SETTLED_MIN_SHARE = 0.5  # the steps "settled" looks at: those at least half of the pushes reach
STEP_ERROR_SPANS = ((1, 3), (4, 9))  # steps after the push compared push by push: the capture steps, the return
RETURN_STEPS = 9  # a push's return step is read over steps 1..RETURN_STEPS after it
NOISE_STEPS = (6, 9)  # the steps whose errors set the return band: the walk's own step noise, long after the push
NOISE_QUANTILE = 0.99  # the return band: this quantile of |step-size error| over NOISE_STEPS
STEP_PHASE_BINS = 4  # J50 by where in the step the push came: quarters of the step


def wilson_interval(falls: int, n: int) -> tuple[float, float]:
    """Wilson score 95 % interval of the proportion ``falls / n``; (nan, nan) if n = 0."""
    if n == 0:
        return float("nan"), float("nan")
    ci = binomtest(falls, n).proportion_ci(method="wilson")
    return float(ci.low), float(ci.high)


PER_BIN = 12  # pushes (all modes together) an equal-width bin holds at least, on average


def choose_bins(impulses) -> np.ndarray:
    """Bin edges (N·s) over the tested impulses: one bin per distinct impulse if there are at most 12 and
    each was tested twice on average, otherwise 10 equal-width bins (fewer if a bin would hold < ``PER_BIN``
    pushes: a small campaign's bins stay readable, its intervals not all 0..1)."""
    all_j = np.asarray(impulses, dtype=float)
    j = np.unique(all_j)
    if j.size == 0:
        return np.array([0.0, 1.0])
    if j.size == 1:
        return np.array([j[0] - 0.5, j[0] + 0.5])
    if j.size <= MAX_UNIQUE_BINS and all_j.size >= 2 * j.size:
        mid = (j[1:] + j[:-1]) / 2
        return np.concatenate([[j[0] - (mid[0] - j[0])], mid, [j[-1] + (j[-1] - mid[-1])]])
    n_bins = int(np.clip(all_j.size // PER_BIN, 2, EQUAL_WIDTH_BINS))
    return np.linspace(j[0], j[-1], n_bins + 1)


@dataclass(frozen=True)
class FallCurve:
    """Binned fall probability, one entry per bin (impulses in N·s). ``centre``: mean impulse of the bin's
    pushes (edge midpoint if empty); ``p`` and its Wilson 95 % interval are nan for empty bins."""

    lo: np.ndarray
    hi: np.ndarray
    centre: np.ndarray
    n: np.ndarray
    falls: np.ndarray
    p: np.ndarray
    ci_lo: np.ndarray
    ci_hi: np.ndarray


def fall_curve(impulses, fell, bins) -> FallCurve:
    """Fall probability per bin. ``bins``: a number of equal-width bins over the impulse range, or increasing
    edges (N·s); the last bin includes its upper edge, impulses outside the edges are dropped."""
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


def largest_survived_bin(curve: FallCurve, level: float = SURVIVAL_LEVEL) -> tuple[float, float] | None:
    """Edges (N·s) of the highest non-empty bin survived in at least ``level`` of its pushes, or None."""
    ok = np.flatnonzero((curve.n > 0) & (curve.n - curve.falls >= level * curve.n))
    return (float(curve.lo[ok[-1]]), float(curve.hi[ok[-1]])) if ok.size else None


@dataclass(frozen=True)
class LogisticFit:
    """p(J) = 1 / (1 + exp(-(a + b J))), J in N·s, b in 1/(N·s).

    ``j50`` = -a/b (N·s) with its 95 % delta-method interval ``j50_ci``; both None when not estimable, and
    ``note`` says why: "> max tested" (no falls), "< min tested" (only falls), "no pushes" or "single impulse".
    Otherwise ``note`` is "extrapolated" if J50 lies outside the tested range ``j_min``..``j_max``, else ""."""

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
        """J50 and its interval as text, e.g. '1.02 [0.95, 1.09] N·s'; a J50 outside the tested impulses only
        as the bound it passes ('> 4.00 N·s (beyond the tested range)')."""
        if self.j50 is None:
            if self.note == "> max tested":
                return f"> {self.j_max:.2f} N·s (max tested)"
            if self.note == "< min tested":
                return f"< {self.j_min:.2f} N·s (min tested)"
            return f"n/a ({self.note})"
        if self.note == "extrapolated":  # the fit's J50 and interval say nothing the data hold
            return (f"> {self.j_max:.2f} N·s (beyond the tested range)" if self.j50 > self.j_max
                    else f"< {self.j_min:.2f} N·s (below the tested range)")
        lo, hi = self.j50_ci
        return f"{self.j50:.2f} [{lo:.2f}, {hi:.2f}] N·s"


def _firth_objective(beta: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """Negative Firth-penalised log-likelihood of the logistic regression on [1, x], and its gradient."""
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
    """Logistic regression of ``fell`` on the impulse (N·s) by Firth-penalised maximum likelihood
    (penalty 0.5·log det I, Firth 1993: less small-sample bias, finite under separation). cov(a, b) is the
    inverse Fisher information at the estimate; the J50 interval follows by the delta method."""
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
    T = np.array([[1.0, -m / s], [0.0, 1.0 / s]])  # to impulse units: a = a_s - b_s m / s, b = b_s / s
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


@dataclass(frozen=True)
class PhaseBin:
    """The pushes that came in one part of the step: ``lo`` <= u < ``hi``, u the step fraction since the CPG's
    support exchange (0..1), and the logistic fit over them."""

    lo: float
    hi: float
    fit: LogisticFit


def step_fraction(phase) -> np.ndarray:
    """CPG gait phase (rad; one step per pi, the support exchange at multiples of pi) -> fraction of the step
    since the exchange, in [0, 1); NaN stays NaN."""
    return np.mod(np.asarray(phase, dtype=float), np.pi) / np.pi


def fits_by_step_phase(phase, impulses, fell, bins: int = STEP_PHASE_BINS) -> list[PhaseBin]:
    """``fit_logistic`` over the pushes of each of ``bins`` equal parts of the step (pushes with an unknown
    phase left out); [] if no push has a phase."""
    u = step_fraction(phase)
    known = np.isfinite(u)
    if not known.any():
        return []
    j, y, u = np.asarray(impulses, dtype=float)[known], np.asarray(fell, dtype=bool)[known], u[known]
    which = np.minimum((u * bins).astype(int), bins - 1)  # the part of the step each push came in
    return [PhaseBin(k / bins, (k + 1) / bins, fit_logistic(j[which == k], y[which == k])) for k in range(bins)]


@dataclass(frozen=True)
class PairedFalls:
    """Two modes on the same pushes: how often only one of them fell."""

    pairs: int  # pushes valid in both modes
    only_first: int  # the first mode fell, the second survived
    only_second: int
    p_value: float  # exact two-sided McNemar test of only_first == only_second


def paired_falls(first: dict, second: dict) -> PairedFalls:
    """Exact McNemar test on the pushes both have; ``first``/``second``: {push key: fell}."""
    keys = first.keys() & second.keys()
    b = sum(1 for k in keys if first[k] and not second[k])
    c = sum(1 for k in keys if second[k] and not first[k])
    p = 1.0 if b + c == 0 else float(binomtest(min(b, c), b + c).pvalue)
    return PairedFalls(len(keys), b, c, p)


@dataclass(frozen=True)
class StepProfile:
    """Per step k = 1, 2, ... after the push: number of pushes with a k-th step, mean and sample std of the
    sagittal step-size error (m) and of the trunk pitch at the step's end (rad), and the mean |error| (m)."""

    k: np.ndarray
    n: np.ndarray
    err_mean: np.ndarray
    err_std: np.ndarray
    abs_err_mean: np.ndarray
    pitch_mean: np.ndarray
    pitch_std: np.ndarray


def step_profile(per_push: list[np.ndarray]) -> StepProfile:
    """Steps synchronised at the push. ``per_push``: one (steps, 2) array per push of
    [size_x - commanded_x (m), theta_pitch_e (rad)] in step order."""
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
    (``per_push`` as for :func:`step_profile`); nan without pushes."""
    first = [a[:n, 0] for a in per_push]
    return float(np.mean(np.concatenate(first))) if first else float("nan")


def steps_to_settle(profile: StepProfile, tol: float = SETTLED_ERROR,
                    min_share: float = SETTLED_MIN_SHARE) -> int | None:
    """First step k from which the mean |step-size error| stays below ``tol`` (m), or None. Only steps that at
    least ``min_share`` of the pushes reach count (the window ends mid-step for some pushes)."""
    reached = profile.n >= min_share * (profile.n[0] if profile.n.size else 0)
    k, err = profile.k[reached], profile.abs_err_mean[reached]
    back = return_step(err, tol)
    return int(k[back - 1]) if back <= k.size else None


@dataclass(frozen=True)
class PairedStepError:
    """Two modes' sagittal step-size errors after the same pushes, over the pushes both survived with a step in
    steps ``first_step`` .. ``last_step``: the mean over those pushes of each push's mean |error| (m) in the
    span, and the difference second - first with its 95 % paired t interval and the two-sided Wilcoxon
    signed-rank p (nan with fewer than two pushes)."""

    first_step: int
    last_step: int
    pushes: int
    first: float
    second: float
    difference: float
    ci: tuple[float, float]
    p_value: float


def paired_step_error(first: dict, second: dict, spans=STEP_ERROR_SPANS) -> list[PairedStepError]:
    """Per span of ``spans`` ((first step, last step), 1-based), :class:`PairedStepError`; ``first``/``second``:
    {push key: (steps, 2) array as for :func:`step_profile`}."""
    out = []
    for lo, hi in spans:
        keys = sorted(k for k in first.keys() & second.keys() if len(first[k]) >= lo and len(second[k]) >= lo)
        a = np.array([np.mean(np.abs(first[k][lo - 1:hi, 0])) for k in keys])
        b = np.array([np.mean(np.abs(second[k][lo - 1:hi, 0])) for k in keys])
        d = b - a
        ci, p = _paired_test(d)
        out.append(PairedStepError(lo, hi, int(d.size), _mean(a), _mean(b), _mean(d), ci, p))
    return out


@dataclass(frozen=True)
class PairedReturn:
    """Two modes' return to the reference after the same pushes (the pushes both survived with RETURN_STEPS
    steps): a push's return step is the first step from which every step up to RETURN_STEPS has a |step-size
    error| inside ``band`` (m; NOISE_QUANTILE of the first mode's |errors| over NOISE_STEPS: its walk's own
    step noise, against which the second mode is measured too), 1 if all are. Means over the pushes, the
    difference second - first (steps) with its 95 % paired t interval, how many pushes each mode returned
    from sooner, and the two-sided Wilcoxon signed-rank p (nan with fewer than two pushes)."""

    band: float
    pushes: int
    first: float
    second: float
    difference: float
    ci: tuple[float, float]
    sooner_first: int
    sooner_second: int
    p_value: float


def return_step(errors: np.ndarray, band: float) -> int:
    """First step (1-based) from which every |error| of ``errors`` (m) is inside ``band`` (m); len + 1 if the
    last is not."""
    outside = np.flatnonzero(~(np.abs(errors) < band))
    return 1 if outside.size == 0 else int(outside[-1]) + 2


def paired_return(first: dict, second: dict) -> PairedReturn:
    """:class:`PairedReturn` of two modes' steps (``first``/``second`` as for :func:`paired_step_error`)."""
    keys = sorted(k for k in first.keys() & second.keys()
                  if len(first[k]) >= RETURN_STEPS and len(second[k]) >= RETURN_STEPS)
    lo, hi = NOISE_STEPS
    noise = np.abs([e for k in keys for e in first[k][lo - 1:hi, 0]])
    band = float(np.quantile(noise, NOISE_QUANTILE)) if noise.size else float("nan")
    a = np.array([return_step(first[k][:RETURN_STEPS, 0], band) for k in keys])
    b = np.array([return_step(second[k][:RETURN_STEPS, 0], band) for k in keys])
    d = b - a
    ci, p = _paired_test(d)
    return PairedReturn(band, int(d.size), _mean(a), _mean(b), _mean(d), ci, int(np.sum(a < b)), int(np.sum(b < a)), p)


def _paired_test(d: np.ndarray) -> tuple[tuple[float, float], float]:
    """Paired differences ``d``: their mean's 95 % t interval and the two-sided Wilcoxon signed-rank p (nan with
    fewer than two; p = 1 if all are 0)."""
    if d.size < 2:
        return (float("nan"), float("nan")), float("nan")
    half = float(t_dist.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size))
    p = float(wilcoxon(d).pvalue) if np.any(d != 0) else 1.0
    return (float(d.mean()) - half, float(d.mean()) + half), p


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


def falls_by_repeat(fell: dict[tuple[int, int], bool]) -> dict[int, list[bool]]:
    """repeat -> fell per push in push-index order; ``fell``: {(repeat, push_index): fell}."""
    out: dict[int, list[bool]] = {}
    for (repeat, _), f in sorted(fell.items()):
        out.setdefault(repeat, []).append(bool(f))
    return out


def learning_curve(fell_by_repeat: dict[int, list[bool]], follows_by_repeat: dict[int, list[bool]] | None = None,
                   from_index: int = 4) -> dict:
    """Falls per push index over independent learning runs (repeats): push_index (1-based), fall_rate and n
    per index, falls_before_first_survival per run (None if it never survived), their median (None unless
    every run survived once), later_fall_rate over the later_pushes after each run's first survival, and
    fall_rate_from (over the pushes_from of index >= ``from_index``). With ``follows_by_repeat`` (per push:
    it came in the trial of a survived push) the later pushes are also split into those in a new trial
    (later_new_trial: [falls, pushes]) and those that followed a survived push (later_following)."""
    runs = [np.array(v, dtype=bool) for _, v in sorted(fell_by_repeat.items())]
    follows = [np.array(v, dtype=bool) for _, v in sorted((follows_by_repeat or {}).items())]
    n_max = max((len(r) for r in runs), default=0)
    rate, n = [], []
    for i in range(n_max):
        col = [r[i] for r in runs if len(r) > i]
        rate.append(float(np.mean(col)))
        n.append(len(col))
    before, later, split = [], [], {True: [0, 0], False: [0, 0]}
    for k, r in enumerate(runs):
        survived = np.flatnonzero(~r)
        before.append(int(survived[0]) if survived.size else None)
        if survived.size:
            later.extend(r[survived[0] + 1:].tolist())
        if survived.size and follows:
            for i in range(survived[0] + 1, len(r)):
                split[bool(follows[k][i])][0] += int(r[i])
                split[bool(follows[k][i])][1] += 1
    known = [b for b in before if b is not None]
    tail = [f for r in runs for f in r[from_index - 1:].tolist()]
    return {"push_index": list(range(1, n_max + 1)), "fall_rate": rate, "n": n,
            "falls_before_first_survival": before,
            "median_falls_before_first_survival": float(np.median(known)) if len(known) == len(before) and known
            else None,
            "later_fall_rate": float(np.mean(later)) if later else None, "later_pushes": len(later),
            "from_index": from_index, "fall_rate_from": float(np.mean(tail)) if tail else None,
            "pushes_from": len(tail),
            **({"later_new_trial": split[False], "later_following": split[True]} if follows else {})}
