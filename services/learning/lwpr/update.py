"""The reference LWPR update of the active fields of one output, for any parameters.

After Vijayakumar, D'Souza and Schaal, "Incremental online learning in high dimensions", Neural
Computation 17 (2005): weighted means, incremental partial least squares (PLS), the gradient step
on the penalized leave-one-out cost w.r.t. the distance metric (optionally with meta learning of
its rates) and the addition of PLS projections. All ``n_in`` projections are always accumulated;
``n_reg`` says how many are used (the LWPR library instead starts a projection from scratch when
it is added). Every field stores the slope of its local linear model, so a prediction needs no
PLS pass.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from services.learning.lwpr.table import FieldViews

if TYPE_CHECKING:
    from services.learning.lwpr.submodel import SubModel


def update_fields(model: SubModel, idx, x, y, w, dx, Mdx) -> float:
    """Update the active fields ``idx`` of ``model`` with the normalized sample ``(x, y)``, their
    activations ``w``, ``dx = x - c`` and ``M dx``; returns the prediction of the trustworthy
    ones after the update."""
    p, d = model.p, model.n_in
    v = FieldViews(model.T.take(idx, axis=1), d, model.layout)
    mean_x, beta0, U, P, beta = v.mean_x, v.beta0, v.U, v.P, v.beta
    sum_w, n_data, lam, SSp, n_reg = v.sum_w, v.n_data, v.lam, v.SSp, v.n_reg
    SXY, SSX, SSY, SSs2 = v.SXY, v.SSX, v.SSY, v.SSs2
    sum_e_cv2, sum_e2 = v.sum_e_cv2, v.sum_e2
    # weighted means
    swl = sum_w * lam
    inv = 1.0 / (swl + w)
    keep, gain = swl * inv, w * inv
    mean_x *= keep
    mean_x += gain * x[:, None]
    beta0 *= keep
    beta0 += gain * y
    xmz = x[:, None] - mean_x
    ymz = y - beta0
    # PLS statistics, using the projections before this update
    xres, s = project(xmz, U, P)
    e_cv = ymz - np.cumsum(beta * s, axis=0)
    ytarget = np.concatenate((ymz[None], e_cv[:-1]))
    sum_w *= lam
    sum_w += w
    SXY *= 0.9 + 0.1 * lam
    SXY += (w * ytarget)[:, None] * xres
    norm = np.sqrt(np.add.reduce(SXY * SXY, axis=1))[:, None]
    np.divide(SXY, norm, out=U, where=norm > 1e-12)
    ws = w * s
    SSs2 *= lam
    SSs2 += ws * s
    SSY *= lam
    SSY += ws * ytarget
    SSX *= lam
    SSX += ws[:, None] * xres
    inv_s2 = 1.0 / SSs2
    np.multiply(SSY, inv_s2, out=beta)
    np.multiply(SSX, inv_s2[:, None], out=P)
    used = model.slots < n_reg
    SSp *= lam
    SSp += np.add.reduce(ws * ws * inv_s2 * used, axis=0)
    # prediction with the updated projections
    s = project(xmz, U, P)[1] * used
    ypred = np.add.reduce(beta * s, axis=0)
    cols = np.arange(idx.size)
    last = n_reg.astype(np.intp) - 1
    e_cv_last = e_cv[last, cols]
    e = ymz - ypred
    trusted = n_data > 2 * d
    yp_fields = ypred + beta0
    live = n_data * (1.0 - lam) > 0.1
    frozen = None if live.all() else v.A[:, ~live]
    sum_e2 *= lam
    sum_e2 += w * e * e
    sum_e_cv2 *= lam
    sum_e_cv2 += w * e_cv * e_cv
    if p.update_D:
        update_metric(model, v, w, dx, Mdx, s, inv_s2, e, e_cv_last, cols, last)
    if frozen is not None:
        v.A[:, ~live] = frozen
    if d > 1:
        check_add_projection(model, sum_e_cv2, sum_w, n_data, lam, SSp, n_reg, cols, last)
        used = model.slots < n_reg
    slopes(U, P, beta * used, v.slope)
    n_data *= lam
    n_data += 1.0
    lam *= p.tau_lambda
    lam += p.final_lambda * (1.0 - p.tau_lambda)
    model.T[:, idx] = v.A
    wt = w * trusted
    sw = float(wt.sum())
    return float(wt @ yp_fields) / sw if sw > 0.0 else 0.0


def project(z: np.ndarray, U: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PLS pass of ``z (d, k)``: residual inputs ``(R, d, k)`` and projections ``(R, k)``."""
    R = U.shape[0]
    xres = np.empty(U.shape)
    s = np.empty((R, U.shape[2]))
    for j in range(R):
        xres[j] = z
        sj = s[j] = np.add.reduce(U[j] * z, axis=0)
        if j + 1 < R:
            z = z - P[j] * sj
    return xres, s


def update_metric(model: SubModel, v: FieldViews, w, dx, Mdx, s, inv_s2, e, e_cv, cols, last) -> None:
    """Gradient step on the penalized leave-one-out cost w.r.t. ``M`` of the gathered fields ``v``
    (Vijayakumar et al. 2005), with the traces ``H`` and ``r`` of its gradient."""
    p, mask = model.p, model.mask
    M, D, alpha, b, hm = v.M, v.D, v.alpha, v.b, v.hm
    H, r, W, lam, sum_e2 = v.H, v.r, v.sum_w, v.lam, v.sum_e2
    Ps = s * inv_s2
    h = w * np.add.reduce(s * Ps, axis=0)
    E = v.sum_e_cv2[last, cols]
    trans = np.minimum((sum_e2 / (E + 1e-10)) ** 4, 1.0)
    Pse = e * Ps
    dJ1dw = (e_cv * e_cv - E / W - 2.0 * np.add.reduce(Pse * H + Ps * Ps * r, axis=0)) / W
    wW = w / W
    pen2 = 2.0 * p.penalty / model.n_in
    dwdq = -0.5 * w
    dqdM = 2.0 * Mdx[:, None] * dx[None] * mask
    dwdM = dqdM * dwdq
    diag = p.diag_only
    MD = M * D if diag else np.einsum("nik,imk->nmk", M, D)
    dJdM = (2.0 * pen2 * wW) * MD * mask + dwdM * dJ1dw
    if p.meta:
        sPse = np.add.reduce(s * Pse, axis=0)
        ddJ1dwdw = (2.0 * (e * e * h / w - e_cv * e_cv / W) + E / (W * W)
                    + 4.0 * np.add.reduce((Pse / W + Ps * sPse) * H, axis=0)) / W
        ddwdMdM = (0.25 * w) * dqdM * dqdM + (2.0 * dwdq) * (dx * dx)[None] * mask
        M2 = M * M
        diag_D = np.einsum("iik->ik", D)
        ddJ2dMdM = 2.0 * pen2 * (diag_D[None] + np.add.reduce(M2, axis=1)[:, None] + M2) * mask
        ddJdMdM = wW * ddJ2dMdM + ddwdMdM * dJ1dw + dwdM * dwdM * ddJ1dwdw
        b -= np.clip(p.meta_rate * trans * dJdM * hm, -0.1, 0.1)
        np.clip(b, -10.0, 10.0, out=b)
        np.multiply(np.exp(b), mask, out=alpha)
        hm *= np.maximum(1.0 - alpha * ddJdMdM * trans, 0.0)
        hm -= alpha * trans * dJdM
    delta = alpha * trans * dJdM
    too_big = delta > 0.1 * np.abs(M).max(axis=(0, 1))
    np.multiply(alpha, 0.5, out=alpha, where=too_big)
    np.subtract(M, delta, out=M, where=~too_big)
    if diag:
        np.multiply(M, M, out=D)
    else:
        np.einsum("nik,nmk->imk", M, M, out=D)
    g = (trans / (1.0 - h)) * s
    H *= lam
    H += (w * e_cv) * g
    r *= lam
    r += (w * w * e_cv * e_cv) * g * s


def check_add_projection(model: SubModel, sum_e_cv2, sum_w, n_data, lam, SSp, n_reg, cols, last, grow_ok=None) -> None:
    """Use one more PLS projection where the cross-validated error warrants it."""
    open_ = n_reg < model.n_in
    if not open_.any():
        return
    if grow_ok is None:
        grow_ok = n_data * (1.0 - lam) > 0.5
    mse = sum_e_cv2 / sum_w + 1e-10
    grow = open_ & (mse[last, cols] < model.p.add_threshold * mse[last - 1, cols]) & grow_ok
    n_reg += grow
    SSp[grow] = 0.0
    model.n_open -= int(np.count_nonzero(grow & (n_reg >= model.n_in)))


def slopes(U, P, beta_used, slope) -> None:
    """Store d(y)/d(x) of each local PLS model (back-propagated through the projections)."""
    g = np.zeros(slope.shape)
    for j in range(U.shape[0] - 1, -1, -1):
        Uj = U[j]
        g = beta_used[j] * Uj + g - Uj * np.add.reduce(P[j] * g, axis=0)
    slope[...] = g
