"""Compiled LWPR kernels (numba): the update of one output for a diagonal metric without meta
learning (the defaults), and the prediction for any metric.

They compute what ``update.update_fields`` and ``SubModel.predict`` compute (Vijayakumar,
D'Souza and Schaal, "Incremental online learning in high dimensions", Neural Computation 17,
2005), up to rounding, field by field in loops over the table ``T (rows, capacity)`` in place:
no gather, no scatter, no temporaries per field. ``Offsets`` names the table rows they read
(``table.layout``). The per-field steps of the update:

1. forgetting with the old ``lambda``; weighted means of ``x`` and ``y``;
2. PLS pass with the old projections: residuals, projections ``s_j``, cross-validated errors;
3. PLS statistics, new directions ``U_j``, regressions ``P_j``, ``beta_j``;
4. PLS pass with the new projections over the ``n_reg`` used: the error ``e`` after the update;
5. (live fields) error statistics, and the gradient step on the penalized leave-one-out cost
   w.r.t. the diagonal of ``M``: ``dJ/dM_ii = w M_ii (4 penalty / n_in D_ii - J dx_i^2) / W`` with
   ``J = e_cv^2 - E/W - 2 sum(Ps e H + Ps^2 r)``, step scaled by ``alpha`` and halved where too big;
6. one more projection where the cross-validated error warrants it; the local slope; ``lambda``.

Compiled on first use and cached on disk (numba's ``cache``; ``NUMBA_CACHE_DIR`` moves the cache).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from services.learning.lwpr.params import LWPRParams

# Indices into the offsets array (row numbers in the field table)
C, MX, B0, SLOPE, MD, DD, AD, U, SXY, BP, LAM, SW, ND, SSP, ACC, SE, SE2, HR, NREG = range(19)


def offsets(rows: dict[str, tuple[int, int]], d: int) -> np.ndarray:
    """The table rows the kernels read, from ``table.layout``: vector and matrix starts, diagonals of
    ``M``, ``D`` and ``alpha`` (stored diagonal first, see ``table.matrix``)."""
    diag = (d - 1) ** 2
    o = [rows["c"][0], rows["MB"][0], rows["MB"][0] + d, rows["slope"][0], rows["M"][0] + diag,
         rows["D"][0] + diag, rows["alpha"][0] + diag, rows["U"][0], rows["SXY"][0], rows["betaP"][0],
         rows["lam"][0], rows["sum_w"][0], rows["n_data"][0], rows["SSp"][0], rows["ACC"][0],
         rows["sum_e_cv2"][0], rows["sum_e2"][0], rows["HR"][0], rows["n_reg"][0]]
    return np.array(o, dtype=np.int64)


def constants(p: LWPRParams) -> np.ndarray:
    """The parameters the update kernel reads, in its order."""
    return np.array([p.w_cutoff, 4.0 * p.penalty, p.tau_lambda, p.final_lambda, p.add_threshold,
                     float(p.update_D)])


@numba.njit(cache=True, nogil=True)
def update_diag(T, n, o, x, y, k):  # pragma: no cover (compiled)
    """Update the ``n`` fields of ``T`` with the normalized sample ``(x, y)``; ``o`` from ``offsets``,
    ``k`` from ``constants``. Returns ``(prediction of the updated trustworthy fields, index and
    activation of the most and of the second most activated field, fields whose projections
    became complete)``."""
    d = x.shape[0]
    w_cutoff, pen4, tau, final, add_thr, update_D = k[0], k[1] / d, k[2], k[3], k[4], k[5] > 0.0
    i_max, w_max, i_sec, w_sec = -1, -1.0, -1, -1.0
    z = np.empty(d)
    xres = np.empty((d, d))
    yt = np.empty(d)
    s1 = np.empty(d)
    s2 = np.empty(d)
    ecv = np.empty(d)
    g = np.empty(d)
    num, den, closed = 0.0, 0.0, 0
    for f in range(n):
        q = 0.0
        for i in range(d):
            dx = x[i] - T[o[C] + i, f]
            q += T[o[DD] + i, f] * (dx * dx)
        w = math.exp(-0.5 * q)
        if w > w_max:
            i_sec, w_sec, i_max, w_max = i_max, w_max, f, w
        elif w > w_sec:
            i_sec, w_sec = f, w
        if w <= w_cutoff:
            continue
        # 1. flags from the state before the update; forgetting; weighted means
        lam, nd, nreg = T[o[LAM], f], T[o[ND], f], int(T[o[NREG], f])
        age = (1.0 - lam) * nd
        live, grow_ok, trusted = age > 0.1, age > 0.5, nd > 2.0 * d
        last = nreg - 1
        sum_w = T[o[SW], f] * lam + w
        T[o[SW], f] = sum_w
        T[o[ND], f] = nd * lam + 1.0
        T[o[SSP], f] *= lam
        for r in range(d * (d + 2)):
            T[o[ACC] + r, f] *= lam
        keep = 1.0 - w / sum_w
        for i in range(d):
            z[i] = (x[i] - T[o[MX] + i, f]) * keep
            T[o[MX] + i, f] = x[i] - z[i]
        zy = (y - T[o[B0], f]) * keep
        T[o[B0], f] = y - zy
        # 2. PLS pass with the old projections
        yr = zy
        for i in range(d):
            xres[0, i] = z[i]
        for j in range(d):
            yt[j] = yr
            s = 0.0
            for i in range(d):
                s += T[o[U] + j * d + i, f] * xres[j, i]
            s1[j] = s
            if j + 1 < d:
                for i in range(d):
                    xres[j + 1, i] = xres[j, i] - T[o[BP] + j * (d + 1) + i, f] * s
            yr -= T[o[BP] + j * (d + 1) + d, f] * s
            ecv[j] = yr
        # 3. PLS statistics, directions and regressions
        lam_sxy = 0.9 + 0.1 * lam
        ssp = 0.0
        for j in range(d):
            wy, ws = w * yt[j], w * s1[j]
            a = o[ACC] + j * (d + 2)
            for i in range(d):
                T[a + i, f] += ws * xres[j, i]
            T[a + d, f] += ws * yt[j]
            T[a + d + 1, f] += ws * s1[j]
            nrm = 0.0
            for i in range(d):
                v = T[o[SXY] + j * d + i, f] * lam_sxy + wy * xres[j, i]
                T[o[SXY] + j * d + i, f] = v
                nrm += v * v
            nrm = math.sqrt(nrm)
            if nrm > 1e-12:
                for i in range(d):
                    T[o[U] + j * d + i, f] = T[o[SXY] + j * d + i, f] / nrm
            inv = 1.0 / T[a + d + 1, f]
            for i in range(d + 1):
                T[o[BP] + j * (d + 1) + i, f] = T[a + i, f] * inv
            if j < nreg:
                ssp += ws * ws * inv
        T[o[SSP], f] += ssp
        # 4. PLS pass with the new projections, over those used
        for i in range(d):
            g[i] = z[i]
        e = zy
        for j in range(d):
            if j >= nreg:
                s2[j] = 0.0
                continue
            s = 0.0
            for i in range(d):
                s += T[o[U] + j * d + i, f] * g[i]
            s2[j] = s
            for i in range(d):
                g[i] -= T[o[BP] + j * (d + 1) + i, f] * s
            e -= T[o[BP] + j * (d + 1) + d, f] * s
        if trusted:
            num += w * (y - e)
            den += w
        # 5. error statistics and the metric (live fields only)
        if live:
            for j in range(d):
                T[o[SE] + j, f] = T[o[SE] + j, f] * lam + w * ecv[j] * ecv[j]
            sum_e2 = T[o[SE2], f] * lam + w * e * e
            T[o[SE2], f] = sum_e2
            if update_D:
                E = T[o[SE] + last, f]
                e_cv = ecv[last]
                h, hr = 0.0, 0.0
                for j in range(d):
                    ps = s2[j] / T[o[ACC] + j * (d + 2) + d + 1, f]
                    h += s2[j] * ps
                    hr += e * ps * T[o[HR] + j, f] + ps * ps * T[o[HR] + d + j, f]
                h *= w
                inv_w = 1.0 / sum_w
                trans = sum_e2 / (E + 1e-10)
                trans *= trans
                trans = min(trans * trans, 1.0)
                J = e_cv * e_cv - E * inv_w - 2.0 * hr
                step = w * trans * inv_w
                big = 0.0
                for i in range(d):
                    big = max(big, abs(T[o[MD] + i, f]))
                big *= 0.1
                for i in range(d):
                    dx = x[i] - T[o[C] + i, f]
                    md = T[o[MD] + i, f]
                    delta = (T[o[DD] + i, f] * pen4 - dx * dx * J) * step * md * T[o[AD] + i, f]
                    if delta > big:
                        T[o[AD] + i, f] *= 0.5
                    else:
                        md -= delta
                        T[o[MD] + i, f] = md
                    T[o[DD] + i, f] = md * md
                gain = trans / (1.0 - h)
                a = w * e_cv
                for j in range(d):
                    gs = s2[j] * gain * a
                    T[o[HR] + j, f] = T[o[HR] + j, f] * lam + gs
                    T[o[HR] + d + j, f] = T[o[HR] + d + j, f] * lam + s2[j] * a * gs
        # 6. one more projection; slope; lambda
        if nreg < d and grow_ok:
            sw = T[o[SW], f]
            mse_last = T[o[SE] + last, f] / sw + 1e-10
            mse_prev = T[o[SE] + last - 1, f] / sw + 1e-10
            if mse_last < add_thr * mse_prev:
                nreg += 1
                T[o[NREG], f] = nreg
                T[o[SSP], f] = 0.0
                closed += nreg >= d
        for i in range(d):
            g[i] = 0.0
        for j in range(d - 1, -1, -1):
            beta = T[o[BP] + j * (d + 1) + d, f] if j < nreg else 0.0
            pg = 0.0
            for i in range(d):
                pg += T[o[BP] + j * (d + 1) + i, f] * g[i]
            for i in range(d):
                uji = T[o[U] + j * d + i, f]
                g[i] += uji * (beta - pg)
        for i in range(d):
            T[o[SLOPE] + i, f] = g[i]
        T[o[LAM], f] = lam * tau + final * (1.0 - tau)
    yp = num / den if den > 0.0 else 0.0
    return yp, i_max, w_max, i_sec, w_sec, closed


@numba.njit(cache=True, nogil=True)
def predict_many(T, n, o, X, w_cutoff, diag):  # pragma: no cover (compiled)
    """Predictions at the normalized inputs ``X (N, d)``: ``sum_k w_k y_k(x) / sum_k w_k`` over the
    trustworthy fields (more than ``2 d`` effective data) with ``w_k > w_cutoff``, 0 where none is."""
    N, d = X.shape
    out = np.zeros(N)
    for m in range(N):
        num, den = 0.0, 0.0
        for f in range(n):
            if T[o[ND], f] <= 2.0 * d:
                continue
            q = 0.0
            for i in range(d):
                if diag:
                    u = T[o[MD] + i, f] * (X[m, i] - T[o[C] + i, f])
                else:  # M upper triangular, entry (i, j) at row MD + i + d (j - i) (table.matrix)
                    u = 0.0
                    for j in range(i, d):
                        u += T[o[MD] + i + d * (j - i), f] * (X[m, j] - T[o[C] + j, f])
                q += u * u
            w = math.exp(-0.5 * q)
            if w <= w_cutoff:
                continue
            yl = T[o[B0], f]
            for i in range(d):
                yl += (X[m, i] - T[o[MX] + i, f]) * T[o[SLOPE] + i, f]
            num += w * yl
            den += w
        if den > 0.0:
            out[m] = num / den
    return out


def compile_now() -> None:
    """Compile both kernels now, or load them from the cache (about 7 s, or 0.5 s cached), so that a
    process that learns does not pause at its first update or prediction."""
    from services.learning.lwpr.model import LWPR

    model = LWPR(1)
    model.update([0.0], [0.0])
    model.update([0.1], [0.0])
    model.predict([0.0])
