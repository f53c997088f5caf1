"""The LWPR update specialised to a diagonal distance metric without meta learning (the defaults).

It computes what ``update.update_fields`` computes (Vijayakumar, D'Souza and Schaal, "Incremental
online learning in high dimensions", Neural Computation 17, 2005), up to rounding, in few numpy
calls on buffers preallocated per number of active fields (``FastBuffers``): same-shape
contiguous operands keep numpy on its fast path, so constants are full arrays, and quantities
updated alike are adjacent rows of the field table (see ``table.layout``). Every buffer is read by
its name. The distance-metric step uses ``q = dx^2`` (scratch rows ``u``):
``dJ/dM_ii = w M_ii (2 pen2 D_ii - J q_i) / W`` with ``J = e_cv^2 - E/W - 2 sum(Pse H + Ps^2 r)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from services.learning.lwpr.params import LWPRParams
from services.learning.lwpr.table import FieldViews
from services.learning.lwpr.update import check_add_projection, slopes

if TYPE_CHECKING:
    from services.learning.lwpr.submodel import SubModel


def rsum(a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Sum over the first axis of a small stack (explicit adds beat ``add.reduce`` for 1-3 rows)."""
    m = a.shape[0]
    if m == 1:
        return np.positive(a[0], out=out)
    if m == 2:
        return np.add(a[0], a[1], out=out)
    if m == 3:
        out = np.add(a[0], a[1], out=out)
        return np.add(out, a[2], out=out)
    return np.add.reduce(a, 0, out=out)


def reduce_rows_fn(a: np.ndarray, ufunc: np.ufunc):
    """``f(out=...)`` reducing the first axis of the fixed array ``a`` with ``ufunc`` (np.add: the sum,
    np.maximum: the maximum; row views made once)."""
    m = a.shape[0]
    if m == 1:
        return partial(np.positive, a[0])
    if m == 2:
        return partial(ufunc, a[0], a[1])
    return partial(ufunc.reduce, a, 0)


@dataclass(slots=True, kw_only=True, eq=False)
class PLSStep:
    """Views for projection ``j`` of a PLS pass over the gathered fields: ``s = U . x``, then
    ``z_next = z - bP s`` (for the last projection only the output parts of ``z`` and ``bP``);
    ``tmp`` holds ``bP s``."""

    U: np.ndarray
    x: np.ndarray
    s: np.ndarray
    bP: np.ndarray
    z: np.ndarray
    z_next: np.ndarray
    tmp: np.ndarray


@dataclass(slots=True, kw_only=True, eq=False)
class SlopeStep:
    """Views for projection ``j`` of the slope back-propagation ``out = g + U (beta - P . g)``."""

    P: np.ndarray
    U: np.ndarray
    beta: np.ndarray
    out: np.ndarray


class FastBuffers:
    """Preallocated buffers (and views of them) for updating ``k`` gathered fields at once."""

    def __init__(self, k: int, d: int, rows: dict[str, tuple[int, int]], n_rows: int, p: LWPRParams):
        R = d
        # the gathered fields
        self.v = v = FieldViews(np.empty((n_rows, k)), d, rows)
        # PLS pass with the old projections: BB[j] = (xres_j, ytarget_j, s_j) for j < R;
        # BB[1:R+2, d] = (e_cv_0, ..., e_cv_{R-1}, e) with e the error after the update
        BB = np.zeros((R + 2, d + 2, k))
        self.BBR = BB[:R]
        self.Z = BB[0, : d + 1]  # (x - mean_x, y - beta0) after the mean update
        self.ymz = BB[0, d]
        self.xres, self.ys = BB[:R, :d], BB[:R, d:]
        self.e_cv = BB[1 : R + 1, d]
        self.EE = BB[1:, d]
        self.ecl = BB[R, d]
        self.e = BB[R + 1, d]
        # pass with the new projections: C[j] = (residual input, residual output)
        C = np.zeros((R, d + 1, k))
        self.GS = np.zeros((2, R, k))  # (g of the metric update, s after the update)
        self.G0, self.S2 = self.GS[0], self.GS[1]
        # temporaries
        self.td = np.empty((d, k))
        self.td_sum = reduce_rows_fn(self.td, np.add)
        td1 = np.empty((d + 1, k))
        self.t0, self.t1, self.t2, self.t3 = np.empty(k), np.empty(k), np.empty(k), np.empty(k)
        self.t4, self.t5, self.t6 = np.empty(k), np.empty(k), np.empty(k)
        self.live, self.trusted = np.empty(k, dtype=bool), np.empty(k, dtype=bool)
        self.WYS = np.empty((R, 2, k))  # (w ytarget_j, w s_j)
        self.wy, self.wsv, self.ws0 = self.WYS[:, 0:1], self.WYS[:, 1:2], self.WYS[:, 1]
        self.tACC = np.empty((R, d + 2, k))
        self.tSXY = np.empty((R, d, k))
        self.tSXY_sum = reduce_rows_fn(self.tSXY.transpose(1, 0, 2), np.add)
        self.nrm = np.empty((R, 1, k))
        self.nrm0 = self.nrm[:, 0]
        self.nrm_ok = np.empty((R, 1, k), dtype=bool)
        self.inv = np.empty((R, 1, k))
        self.inv0 = self.inv[:, 0]
        self.tR = np.empty((R, k))
        self.tR_sum = reduce_rows_fn(self.tR, np.add)
        self.tE = np.empty((R + 1, k))
        self.Q = np.empty((2 * R, k))
        self.Q1, self.Q2 = self.Q[:R], self.Q[R:]
        self.Q3 = self.Q.reshape(2, R, k)
        self.too_big = np.empty((d, k), dtype=bool)
        self.Gd = np.empty((d, k))
        self.Gd2 = np.empty((d, k))
        self.Gd2_max = reduce_rows_fn(self.Gd2, np.maximum)
        self.YP1 = np.ones((2, k))  # (prediction of each field, 1)
        self.YP = self.YP1[0]
        self.ERR0, self.MET0 = np.empty_like(v.ERR), np.empty_like(v.MET)
        # PLS passes
        self.pass1 = [PLSStep(U=v.U[j], x=BB[j, :d], s=BB[j, d + 1], bP=v.betaP[j], z=BB[j, : d + 1],
                              z_next=BB[j + 1, : d + 1], tmp=td1) for j in range(R - 1)]
        j = R - 1
        self.pass1.append(PLSStep(U=v.U[j], x=BB[j, :d], s=BB[j, d + 1], bP=v.beta[j], z=BB[j, d],
                                  z_next=BB[R, d], tmp=self.t2))
        z = [BB[0, : d + 1]] + [C[i] for i in range(1, R)]
        self.pass2 = [PLSStep(U=v.U[j], x=z[j][:d], s=self.S2[j], bP=v.betaP[j], z=z[j], z_next=z[j + 1], tmp=td1)
                      for j in range(R - 1)]
        self.pass2_last = PLSStep(U=v.U[j], x=z[j][:d], s=self.S2[j], bP=v.beta[j], z=z[j][d], z_next=self.e,
                                  tmp=self.t2)
        # slopes: g <- U_j (beta_j - P_j . g) + g, from the last projection to the first
        self.U_last, self.beta_last = v.U[R - 1], v.beta[R - 1]
        self.slope_steps = [SlopeStep(P=v.P[j], U=v.U[j], beta=v.beta[j], out=v.slope if j == 0 else self.Gd)
                            for j in range(R - 2, -1, -1)]
        # constants
        self.one = np.ones(k)
        self.c01, self.c09, self.c1e10 = np.full(k, 0.1), np.full(k, 0.9), np.full(k, 1e-10)
        self.c2d = np.full(k, 2.0 * d)
        self.tiny = np.full((R, 1, k), 1e-12)
        self.m2 = np.full(2 * R, -2.0)
        self.cpen = np.full((d, k), 4.0 * p.penalty / d)  # 2 * (2 penalty / n_in)
        tau = p.tau_lambda
        self.lsn_scale = np.repeat([[tau], [1.0], [1.0]], k, axis=1)
        self.lsn_shift = np.repeat([[p.final_lambda * (1.0 - tau)], [0.0], [1.0]], k, axis=1)


def update_fast(model: SubModel, buf: FastBuffers, idx: np.ndarray, y: float) -> float:
    """``update.update_fields`` of the active fields ``idx`` (``buf`` sized for them) for a
    diagonal metric without meta learning; the activation terms are in the scratch rows."""
    d = R = model.n_in
    k = idx.size
    v = buf.v
    mul, sub, add, div = np.multiply, np.subtract, np.add, np.divide
    model.T.take(idx, 1, out=v.A, mode="clip")
    # per-field flags from the state before the update
    sub(buf.one, v.lam, out=buf.t0)
    mul(buf.t0, v.n_data, out=buf.t0)  # n_data (1 - lambda)
    live = np.greater(buf.t0, buf.c01, out=buf.live)
    all_live = np.count_nonzero(live) == k
    # trusted: n_data > 2 n_in (None: all are, as live implies it for these parameters)
    trusted = None if all_live and model.live_trusted else np.greater(v.n_data, buf.c2d, out=buf.trusted)
    full = model.n_open == 0 or np.count_nonzero(v.n_reg < d) == 0
    if not all_live:  # keep error statistics and metric of these fields unchanged
        frozen = np.logical_not(live, out=live)
        np.copyto(buf.ERR0, v.ERR)
        np.copyto(buf.MET0, v.MET)
    if not full:
        grow_ok = buf.t0 > 0.5
        used = model.slots < v.n_reg
        last = v.n_reg.astype(np.intp) - 1
        cols = np.arange(k)
    # forgetting, weighted means
    mul(v.DEC, v.lam, out=v.DEC)
    add(v.sum_w, v.w, out=v.sum_w)
    keep = sub(buf.one, div(v.w, v.sum_w, out=buf.t1), out=buf.t1)
    sub(model.xy, v.MB, out=buf.Z)
    mul(buf.Z, keep, out=buf.Z)
    sub(model.xy, buf.Z, out=v.MB)
    # PLS pass with the projections before this update: s, residuals, cv errors
    td, td_sum = buf.td, buf.td_sum
    for st in buf.pass1:
        mul(st.U, st.x, out=td)
        td_sum(out=st.s)
        sub(st.z, mul(st.bP, st.s, out=st.tmp), out=st.z_next)
    # PLS statistics
    mul(v.w, buf.ys, out=buf.WYS)  # (w ytarget, w s)
    add(v.ACC, mul(buf.wsv, buf.BBR, out=buf.tACC), out=v.ACC)
    mul(v.lam, buf.c01, out=buf.t2)
    add(buf.t2, buf.c09, out=buf.t2)
    mul(v.SXY, buf.t2, out=v.SXY)
    add(v.SXY, mul(buf.wy, buf.xres, out=buf.tSXY), out=v.SXY)
    mul(v.SXY, v.SXY, out=buf.tSXY)
    buf.tSXY_sum(out=buf.nrm0)
    np.sqrt(buf.nrm0, out=buf.nrm0)
    if np.count_nonzero(np.greater(buf.nrm, buf.tiny, out=buf.nrm_ok)) == R * k:
        div(v.SXY, buf.nrm, out=v.U)
    else:
        div(v.SXY, buf.nrm, out=v.U, where=buf.nrm_ok)
    np.reciprocal(v.SSs2, out=buf.inv0)
    mul(v.ACCn, buf.inv, out=v.betaP)
    mul(buf.ws0, buf.ws0, out=buf.tR)
    mul(buf.tR, buf.inv0, out=buf.tR)
    if not full:
        mul(buf.tR, used, out=buf.tR)
    add(v.SSp, buf.tR_sum(out=buf.t3), out=v.SSp)
    # prediction with the updated projections
    for st in buf.pass2:
        mul(st.U, st.x, out=td)
        td_sum(out=st.s)
        sub(st.z, mul(st.bP, st.s, out=st.tmp), out=st.z_next)
    st = buf.pass2_last
    mul(st.U, st.x, out=td)
    td_sum(out=st.s)
    if full:
        sub(st.z, mul(st.bP, st.s, out=st.tmp), out=st.z_next)
        e_cv = buf.ecl
        E = v.E_last
    else:
        mul(buf.S2, used, out=buf.S2)
        mul(v.beta, buf.S2, out=buf.tR)
        sub(buf.ymz, buf.tR_sum(out=buf.t3), out=buf.e)
        e_cv = buf.e_cv[last, cols]
    sub(y, buf.e, out=buf.YP)
    mul(v.w, buf.EE, out=buf.tE)
    mul(buf.tE, buf.EE, out=buf.tE)
    add(v.SE, buf.tE, out=v.SE)  # sum_e_cv2, sum_e2
    if not full:
        E = v.sum_e_cv2[last, cols]  # a copy: only after the update
    if model.p.update_D:
        # gradient step on the leave-one-out cost w.r.t. the diagonal of M
        Ps = mul(buf.S2, buf.inv0, out=buf.Q2)  # only needed as Ps * Ps below
        mul(buf.S2, Ps, out=buf.tR)
        h = buf.tR_sum(out=buf.t0)
        mul(h, v.w, out=h)
        invW = np.reciprocal(v.sum_w, out=buf.t1)
        trans = add(E, buf.c1e10, out=buf.t2)
        div(v.sum_e2, trans, out=trans)
        mul(trans, trans, out=trans)
        mul(trans, trans, out=trans)
        np.minimum(trans, buf.one, out=trans)
        mul(buf.e, Ps, out=buf.Q1)
        mul(buf.Q2, Ps, out=buf.Q2)
        mul(buf.Q, v.HR, out=buf.Q)  # (Pse H, Ps^2 r) with H, r before this update
        J = mul(e_cv, e_cv, out=buf.t3)
        sub(J, mul(E, invW, out=buf.t4), out=J)
        add(J, buf.m2.dot(buf.Q, out=buf.t4), out=J)  # - 2 sum(Pse H + Ps^2 r)
        delta = mul(v.Dd, buf.cpen, out=buf.Gd)
        sub(delta, mul(v.u, J, out=buf.Gd2), out=delta)  # u holds q = dx^2
        f = mul(v.w, trans, out=buf.t5)
        mul(f, invW, out=f)
        mul(delta, f, out=delta)
        mul(delta, v.Md, out=delta)
        mul(delta, v.ad, out=delta)  # alpha trans dJ/dM
        np.abs(v.Md, out=buf.Gd2)
        mx = buf.Gd2_max(out=buf.t6)
        mul(mx, buf.c01, out=mx)
        too_big = np.greater(delta, mx, out=buf.too_big)
        if np.count_nonzero(too_big):
            mul(v.ad, 0.5, out=v.ad, where=too_big)
            sub(v.Md, delta, out=v.Md, where=~too_big)
        else:
            sub(v.Md, delta, out=v.Md)
        mul(v.Md, v.Md, out=v.Dd)
        g = sub(buf.one, h, out=buf.t0)
        div(trans, g, out=g)
        mul(buf.S2, g, out=buf.G0)
        a = mul(v.w, e_cv, out=buf.t3)
        mul(v.HR, v.lam, out=v.HR)
        mul(buf.GS, a, out=buf.Q3)  # (g a, s a)
        mul(buf.Q2, buf.Q1, out=buf.Q2)
        add(v.HR, buf.Q, out=v.HR)
    if not all_live:
        np.copyto(v.ERR, buf.ERR0, where=frozen)
        np.copyto(v.MET, buf.MET0, where=frozen)
    # slope of the local model, back-propagated through the projections
    if full:
        g = mul(buf.U_last, buf.beta_last, out=buf.Gd if R > 1 else v.slope)
        for st in buf.slope_steps:
            mul(st.P, g, out=td)
            sub(st.beta, td_sum(out=buf.t5), out=buf.t5)
            add(g, mul(st.U, buf.t5, out=buf.Gd2), out=st.out)
    else:
        check_add_projection(model, v.sum_e_cv2, v.sum_w, v.n_data, v.lam, v.SSp, v.n_reg, cols, last, grow_ok)
        slopes(v.U, v.P, v.beta * (model.slots < v.n_reg), v.slope)
    mul(v.LSN, buf.lsn_scale, out=v.LSN)
    add(v.LSN, buf.lsn_shift, out=v.LSN)
    model.T[:, idx] = v.A
    num, sw = buf.YP1.dot(v.w if trusted is None else mul(v.w, trusted, out=buf.t6)).tolist()
    return num / sw if sw > 0.0 else 0.0
