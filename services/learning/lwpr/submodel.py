"""The receptive fields of one LWPR output: activation, creation and pruning, prediction.

LWPR after Vijayakumar, D'Souza and Schaal, "Incremental online learning in high dimensions",
Neural Computation 17 (2005). A field ``k`` has a centre ``c_k``, a Gaussian kernel
``w_k(x) = exp(-0.5 (x - c_k)^T D_k (x - c_k))`` with ``D_k = M_k^T M_k`` and a local linear model
fitted by incremental PLS. For a diagonal metric without meta learning (the defaults) the compiled
``kernel`` updates the fields in place; otherwise the activations are computed for all fields in one
vectorized pass, into scratch rows of the table, and only the active fields (``w > w_cutoff``) are
gathered, updated together by ``update`` and scattered back. Predictions use the compiled kernel.
"""

from __future__ import annotations

import math

import numpy as np

from services.learning.lwpr import kernel
from services.learning.lwpr.params import LWPRParams
from services.learning.lwpr.table import FIELD_NAMES, FieldViews, layout
from services.learning.lwpr.update import project, update_fields


class SubModel:
    """The receptive fields of one output dimension (inputs already normalized), all in one table
    ``T`` of shape ``(rows, capacity)`` (see ``table``); the capacity doubles up to ``max_rfs``."""

    def __init__(self, n_in: int, p: LWPRParams, init_D: np.ndarray, init_M: np.ndarray):
        d = self.n_in = n_in
        self.p = p
        self.init_D, self.init_M = init_D, init_M
        mask = np.eye(d) if p.diag_only else np.triu(np.ones((d, d)))
        self.mask = mask[:, :, None]
        self.slots = np.arange(d)[:, None]
        self.layout, self.rows = layout(d)
        self.compiled = p.diag_only and not p.meta  # the kernel's update applies
        self.offsets = kernel.offsets(self.layout, d)
        self.constants = kernel.constants(p)
        self.n = 0
        self.n_pruned = 0
        self.n_open = 0  # fields with fewer than n_in projections in use
        self.T = np.zeros((self.rows, min(16, max(1, p.max_rfs))))
        self._reset_cache()

    def _reset_cache(self) -> None:
        self._tv = None  # views of the first n columns of T
        self.xy = np.empty((self.n_in + 1, 1))  # the normalized sample (x, y) of an update
        self._x2 = self.xy[: self.n_in]
        self.xrow = self.xy[: self.n_in, 0]  # callers may write the normalized input here

    def _table_views(self) -> FieldViews:
        tv = self._tv
        if tv is None:
            tv = self._tv = FieldViews(self.T[:, : self.n], self.n_in, self.layout)
            tv.sq = np.empty((self.n_in, self.n))
            tv.m05 = np.full(self.n_in, -0.5)
        return tv

    @property
    def capacity(self) -> int:
        return self.T.shape[1]

    def _grow(self) -> None:
        T = np.zeros((self.rows, min(2 * self.capacity, self.p.max_rfs)))
        T[:, : self.n] = self.T[:, : self.n]
        self.T = T
        self._tv = None

    def field(self, name: str, n: int | None = None) -> np.ndarray:
        """View of one of ``FIELD_NAMES`` for the first ``n`` fields (all allocated columns by default)."""
        return FieldViews(self.T if n is None else self.T[:, :n], self.n_in, self.layout).named(name)

    def export(self) -> dict[str, np.ndarray]:
        """Every quantity of ``FIELD_NAMES`` for the fields in use, field axis first."""
        return {name: np.moveaxis(self.field(name, self.n), -1, 0) for name in FIELD_NAMES}

    def restore(self, n: int, n_pruned: int, values: dict[str, np.ndarray]) -> None:
        """Replace the fields by ``n`` fields given as ``export`` gives them (or flattened)."""
        if not 0 <= n <= self.p.max_rfs or set(values) != set(FIELD_NAMES):
            raise ValueError("receptive-field table does not match the model")
        self.T = np.zeros((self.rows, max(n, 1)))
        self.n, self.n_pruned = n, n_pruned
        for name, a in values.items():
            view = self.field(name, n)
            view[...] = np.moveaxis(a.reshape((n,) + view.shape[:-1]), 0, -1)
        self._reset_cache()
        self.n_open = int(np.count_nonzero(self.field("n_reg", n) < self.n_in))

    def copy(self) -> SubModel:
        new = object.__new__(SubModel)
        new.__dict__.update(self.__dict__)
        new.T = self.T.copy()
        new._reset_cache()
        return new

    def _activations(self, x2: np.ndarray):
        """``(w, dx, M dx)`` of all fields for one input ``x2 (d, 1)`` (fresh arrays)."""
        tv = self._table_views()
        dx = x2 - tv.c
        if self.p.diag_only:
            u = tv.Md * dx
        else:
            u = np.add.reduce(tv.M * dx, axis=1)
        q = np.add.reduce(u * u, axis=0)
        q *= -0.5
        return np.exp(q, out=q), dx, u

    # -- update ------------------------------------------------------------------------------
    def update(self, x: np.ndarray, y: float) -> float:
        """Learn one normalized sample; returns the prediction of the updated fields."""
        n, p = self.n, self.p
        if x is not self.xrow:
            self.xrow[...] = x
        self.xy[self.n_in, 0] = y
        if n == 0:
            self._add(x, y, -1, 0.0)
            return 0.0
        if self.compiled:
            yp, i_max, w_max, i_sec, w_sec, closed = kernel.update_diag(self.T, n, self.offsets, self.xrow, y,
                                                                        self.constants)
            self.n_open -= closed
        else:
            yp, i_max, w_max, i_sec, w_sec = self._update_general(y)
        if w_max <= p.w_gen:
            self._add(self.xrow, y, i_max, w_max)
        elif w_max > p.w_prune and n > 1 and w_sec > p.w_prune:
            D = self.field("D")
            self._remove(i_max if np.trace(D[:, :, i_max]) < np.trace(D[:, :, i_sec]) else i_sec)
        return yp

    def _update_general(self, y: float) -> tuple[float, int, float, int, float]:
        """``update.update_fields`` of the active fields, activations in the scratch rows of the table;
        returns as the kernel does (without the count of completed projections)."""
        tv = self._tv or self._table_views()
        np.subtract(self._x2, tv.c, out=tv.dx)
        if self.p.diag_only:
            np.multiply(tv.Md, tv.dx, out=tv.u)
        else:
            np.add.reduce(tv.M * tv.dx, axis=1, out=tv.u)
        np.multiply(tv.u, tv.u, out=tv.sq)
        w = tv.w
        np.dot(tv.m05, tv.sq, out=w)
        np.exp(w, out=w)
        idx = (w > self.p.w_cutoff).nonzero()[0]
        yp = update_fields(self, idx, self.xrow, y, w[idx], tv.dx[:, idx], tv.u[:, idx]) if idx.size else 0.0
        order = np.argsort(-w, kind="stable")
        i_max = int(order[0])
        i_sec = int(order[1]) if self.n > 1 else -1
        return yp, i_max, float(w[i_max]), i_sec, float(w[i_sec]) if i_sec >= 0 else -1.0

    def _add(self, x: np.ndarray, y: float, i_near: int, w_near: float) -> None:
        """Create a field at ``x`` unless the cap is reached (then nothing happens)."""
        p, d, j = self.p, self.n_in, self.n
        if j >= p.max_rfs:
            return
        if j == self.capacity:
            self._grow()
        self.T[:, j] = 0.0
        f = FieldViews(self.T, d, self.layout)
        if i_near >= 0 and w_near > 0.1 * p.w_gen and f.n_data[i_near] > 2 * d:
            for a in (f.D, f.M, f.alpha, f.beta0):
                a[..., j] = a[..., i_near]
        else:
            f.D[..., j], f.M[..., j], f.beta0[j] = self.init_D, self.init_M, y
            f.alpha[..., j] = p.init_alpha * self.mask[:, :, 0]
        f.b[..., j] = np.log(f.alpha[..., j] + 1e-10) * self.mask[:, :, 0]
        f.c[:, j] = x
        f.n_reg[j] = min(2, d)
        self.n_open += min(2, d) < d
        f.SSs2[:, j] = p.init_S2
        f.U[..., j] = f.P[..., j] = np.eye(d)
        f.sum_w[j] = f.n_data[j] = 1e-10
        f.lam[j] = p.init_lambda
        self.n += 1
        self._tv = None

    def _remove(self, i: int) -> None:
        self.n_open -= bool(self.field("n_reg")[i] < self.n_in)
        self.n -= 1
        self.T[:, i] = self.T[:, self.n]
        self.n_pruned += 1
        self._tv = None

    # -- prediction --------------------------------------------------------------------------
    def predict_conf(self, x: np.ndarray) -> tuple[float, float, float]:
        """``(y, support, std)`` in normalized output units (see ``LWPR.predict``)."""
        n, d = self.n, self.n_in
        if n == 0:
            return 0.0, 0.0, math.inf
        x2 = x[:, None]  # not the update's input buffer: predict stays read-only
        w = self._activations(x2)[0]
        idx = np.flatnonzero((w > self.p.w_cutoff) & (self.field("n_data", n) > 2 * d))
        if idx.size == 0:
            return 0.0, 0.0, math.inf
        w = w[idx]
        v = FieldViews(self.T.take(idx, axis=1), d, self.layout)
        s = project(x[:, None] - v.mean_x, v.U, v.P)[1] * (self.slots < v.n_reg)
        yl = v.beta0 + np.add.reduce(v.beta * s, axis=0)
        gamma = v.sum_e_cv2[v.n_reg.astype(np.intp) - 1, np.arange(idx.size)] / (v.sum_w - v.SSp)
        sigma2 = gamma * (1.0 + w * np.add.reduce(s * s / v.SSs2, axis=0))
        sw = w.sum()
        y = float(w @ yl / sw)
        std = math.sqrt(abs(float(w @ sigma2 + w @ (yl * yl)) - y * y * sw)) / sw
        return y, float(w.max()), std

    def predict_many(self, X: np.ndarray) -> np.ndarray:
        """Predictions at the normalized inputs ``X (N, n_in)`` (see ``kernel.predict_many``)."""
        return kernel.predict_many(self.T, self.n, self.offsets, np.ascontiguousarray(X, float), self.p.w_cutoff,
                                   self.p.diag_only)
