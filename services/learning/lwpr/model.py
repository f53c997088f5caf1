"""``LWPR``: the multi-output model, one independent ``SubModel`` per output.

LWPR after Vijayakumar, D'Souza and Schaal, "Incremental online learning in high dimensions",
Neural Computation 17 (2005). Inputs and outputs are in user units and divided by ``norm_in`` /
``norm_out`` internally.
"""

from __future__ import annotations

import numpy as np

from services.learning.lwpr import files
from services.learning.lwpr.params import LWPRParams, cast_params
from services.learning.lwpr.submodel import SubModel


def init_metric(init_D, n_in: int) -> tuple[np.ndarray, np.ndarray]:
    """``(D, M)`` from a scalar, diagonal vector or SPD matrix; ``M`` upper-triangular."""
    D = np.asarray(init_D, dtype=float)
    if D.ndim == 0:
        D = np.eye(n_in) * float(D)
    elif D.ndim == 1:
        D = np.diag(D)
    if D.shape != (n_in, n_in):
        raise ValueError(f"init_D must be scalar, ({n_in},) or ({n_in},{n_in}), got {D.shape}")
    M = np.linalg.cholesky(D).T
    return M.T @ M, M


class LWPR:
    """Multi-output LWPR model.

    ``LWPR(n_in, n_out=1, *, init_D=25.0, norm_in=1.0, norm_out=1.0, **params)``: ``init_D`` is
    the initial distance metric of a new field, a scalar (times identity), a vector (diagonal) or
    an ``n_in x n_in`` SPD matrix, in 1/normalized-input^2; ``norm_in`` / ``norm_out`` are the
    input / output scales (scalar or per dimension); ``params`` are fields of ``LWPRParams``.
    """

    def __init__(self, n_in: int, n_out: int = 1, *, init_D=25.0, norm_in=1.0, norm_out=1.0, **params):
        p = cast_params(params)
        if n_in < 1 or n_out < 1:
            raise ValueError("n_in and n_out must be >= 1")
        self.n_in, self.n_out = int(n_in), int(n_out)
        D, M = init_metric(init_D, self.n_in)
        self._setup(p, D, M, norm_in, norm_out)
        self.n_data = 0

    def _setup(self, p: LWPRParams, init_D: np.ndarray, init_M: np.ndarray, norm_in, norm_out) -> None:
        self.params = p
        self.init_D, self.init_M = init_D, init_M
        self.norm_in = np.broadcast_to(np.asarray(norm_in, float), (self.n_in,)).copy()
        self.norm_out = np.broadcast_to(np.asarray(norm_out, float), (self.n_out,)).copy()
        self._inv_norm_in = 1.0 / self.norm_in
        self._norm_out_list = [float(v) for v in self.norm_out]
        self.subs = [SubModel(self.n_in, p, init_D, init_M) for _ in range(self.n_out)]

    @property
    def n_rfs(self) -> list[int]:
        """Number of receptive fields per output."""
        return [s.n for s in self.subs]

    def update(self, x, y) -> np.ndarray:
        """Learn one sample; returns the prediction (output units) at ``x`` of the fields it just
        updated, after the update (as the library's ``lwpr_update``): 0 while no trustworthy
        field covers ``x``."""
        subs = self.subs
        xn = np.multiply(x, self._inv_norm_in, out=subs[0].xrow)  # the sub-model's input buffer
        self.n_data += 1
        no = self._norm_out_list
        if self.n_out == 1:
            if type(y) is np.ndarray and y.shape == (1,) or type(y) in (list, tuple) and len(y) == 1:
                y = float(y[0])
            else:
                y = float(np.asarray(y, float).reshape(1)[0])
            return np.array([subs[0].update(xn, y / no[0]) * no[0]])
        y = np.asarray(y, float).reshape(self.n_out)
        return np.array([sub.update(xn, float(y[i]) / no[i]) * no[i] for i, sub in enumerate(subs)])

    def predict(self, x, confidence: bool = False):
        """Prediction ``(n_out,)``: ``sum_k w_k y_k(x) / sum_k w_k`` over trustworthy fields (more
        than ``2 n_in`` effective data) with ``w_k > w_cutoff``, exactly 0 when none qualifies.
        With ``confidence`` also per output the *support*, the largest activation of a trustworthy
        field (in [0, 1]; 0 means no data nearby), and the library's one-sigma confidence bound
        ``std`` in output units (``inf`` at zero support)."""
        xn = np.asarray(x, float) * self._inv_norm_in
        no = self._norm_out_list
        if not confidence:
            xrow = xn.reshape(1, self.n_in)
            return np.array([sub.predict_many(xrow)[0] * no[i] for i, sub in enumerate(self.subs)])
        res = [sub.predict_conf(xn) for sub in self.subs]
        y = np.array([r[0] * no[i] for i, r in enumerate(res)])
        support = np.array([r[1] for r in res])
        std = np.array([r[2] * no[i] for i, r in enumerate(res)])
        return y, support, std

    def predict_many(self, X) -> np.ndarray:
        """Predictions ``(N, n_out)`` for inputs ``(N, n_in)``."""
        Xn = np.asarray(X, float).reshape(-1, self.n_in) * self._inv_norm_in
        return np.stack([sub.predict_many(Xn) for sub in self.subs], axis=1) * self.norm_out

    def copy(self) -> LWPR:
        """Independent deep copy (e.g. to update in another thread)."""
        new = object.__new__(LWPR)
        new.__dict__.update(self.__dict__)
        new.subs = [s.copy() for s in self.subs]
        return new

    # -- files -------------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the model atomically (see ``files``)."""
        p = {name: float(getattr(self.params, name)) for name in self.params.__struct_fields__}
        subs = [files.FileSub(s.n, s.n_pruned, {k: a.astype("<f8").tobytes() for k, a in s.export().items()})
                for s in self.subs]
        files.write(path, files.FilePayload(
            self.n_in, self.n_out, self.n_data, p, self.init_D.ravel().tolist(), self.init_M.ravel().tolist(),
            self.norm_in.tolist(), self.norm_out.tolist(), subs))

    @classmethod
    def load(cls, path) -> LWPR:
        """Read a model written by ``save`` (bit-identical); raises ``LWPRFileError`` on any problem."""
        return files.read(path, cls._from_payload)

    @classmethod
    def _from_payload(cls, pl: files.FilePayload) -> LWPR:
        model = object.__new__(cls)
        model.n_in, model.n_out, model.n_data = pl.n_in, pl.n_out, pl.n_data
        if set(pl.params) != set(LWPRParams.__struct_fields__) or len(pl.subs) != pl.n_out:
            raise ValueError("parameter set or output count does not match")
        shape = (pl.n_in, pl.n_in)
        init_D = np.array(pl.init_D, float).reshape(shape)
        init_M = np.array(pl.init_M, float).reshape(shape)
        model._setup(cast_params(pl.params), init_D, init_M, pl.norm_in, pl.norm_out)
        for sub, fs in zip(model.subs, pl.subs):
            sub.restore(fs.n_rf, fs.n_pruned, {k: np.frombuffer(raw, "<f8") for k, raw in fs.fields.items()})
        return model
