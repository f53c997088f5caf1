"""The receptive-field table of one LWPR output: its row layout and named views of it.

LWPR after Vijayakumar, D'Souza and Schaal, "Incremental online learning in high dimensions",
Neural Computation 17 (2005). All parameters of the fields of one output live in one float
table ``T (rows, capacity)``, one column per field, so that an update gathers the active fields
with one ``take`` and scatters them back with one assignment. Views keep the field axis last:
matrices ``(n_in, n_in, k)``, vectors ``(n_in, k)``, scalars ``(k,)``; PLS quantities are indexed
by projection first (``U[j]`` is the j-th direction).
"""

import numpy as np
from numpy.lib.stride_tricks import as_strided

# The model state of a field, by the names of the file format and in its order (``h``, the
# meta-learning trace, is the view ``hm``). Matrices, then vectors, then scalars.
FIELD_NAMES = ("M", "D", "alpha", "b", "h", "U", "P", "SXY", "SSX",
               "c", "mean_x", "slope", "SSs2", "SSY", "beta", "sum_e_cv2", "H", "r",
               "beta0", "sum_w", "n_data", "lam", "sum_e2", "SSp", "n_reg")


def layout(d: int) -> tuple[dict[str, tuple[int, int]], int]:
    """Row ranges of the table and its row count. Related quantities are adjacent:
    ``MB = (mean_x, beta0)``, ``betaP[j] = (P_j, beta_j)``, ``ACC[j] = (SSX_j, SSY_j, SSs2_j)`` and
    ``HR = (H, r)``. ``M``, ``D`` and ``alpha`` are stored diagonal first (see ``matrix``). ``dx``,
    ``u`` and ``w`` are scratch rows (not model state) holding the activation terms of the current
    general update, so they are gathered together with the fields."""
    R = d
    span = (d - 1) * (2 * d - 1) + 1
    sizes = [("c", d), ("MB", d + 1), ("slope", d), ("M", span), ("D", span), ("alpha", span),
             ("b", d * d), ("hm", d * d), ("U", R * d), ("SXY", R * d), ("betaP", R * (d + 1)),
             ("lam", 1), ("sum_w", 1), ("n_data", 1), ("SSp", 1), ("ACC", R * (d + 2)),
             ("sum_e_cv2", R), ("sum_e2", 1), ("HR", 2 * R), ("n_reg", 1),
             ("dx", d), ("u", d), ("w", 1)]
    rows, o = {}, 0
    for name, size in sizes:
        rows[name] = (o, o + size)
        o += size
    return rows, o


def matrix(A: np.ndarray, a: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """``(d, d, k)`` view and contiguous ``(d, k)`` diagonal of a matrix stored diagonal first:
    entry ``(i, j)`` is row ``a + (d-1)^2 + i + d (j - i)``, so the diagonal is ``d`` adjacent rows."""
    base = a + (d - 1) ** 2
    rs, cs = A.strides
    mat = as_strided(A[base:], shape=(d, d, A.shape[1]), strides=((1 - d) * rs, d * rs, cs))
    return mat, A[base : base + d]


class FieldViews:
    """Named views of a table or of a block of gathered columns (field axis last)."""

    def __init__(self, A: np.ndarray, d: int, rows: dict[str, tuple[int, int]]):
        k, R = A.shape[1], d
        blk = {name: A[a:b] for name, (a, b) in rows.items()}
        self.A = A
        self.c, self.MB, self.slope = blk["c"], blk["MB"], blk["slope"]
        self.mean_x, self.beta0 = self.MB[:d], self.MB[d]
        self.M, self.Md = matrix(A, rows["M"][0], d)
        self.D = matrix(A, rows["D"][0], d)[0]
        self.alpha = matrix(A, rows["alpha"][0], d)[0]
        self.b, self.hm = blk["b"].reshape(d, d, k), blk["hm"].reshape(d, d, k)
        self.U = blk["U"].reshape(R, d, k)
        self.SXY = blk["SXY"].reshape(R, d, k)
        self.betaP = blk["betaP"].reshape(R, d + 1, k)
        self.P, self.beta = self.betaP[:, :d], self.betaP[:, d]
        self.lam, self.sum_w, self.n_data = blk["lam"][0], blk["sum_w"][0], blk["n_data"][0]
        self.SSp = blk["SSp"][0]
        self.ACC = blk["ACC"].reshape(R, d + 2, k)
        self.SSX, self.SSY, self.SSs2 = self.ACC[:, :d], self.ACC[:, d], self.ACC[:, d + 1]
        self.sum_e_cv2, self.sum_e2 = blk["sum_e_cv2"], blk["sum_e2"][0]
        self.HR = blk["HR"]
        self.H, self.r = self.HR[:R], self.HR[R:]
        self.n_reg = blk["n_reg"][0]
        self.dx, self.u, self.w = blk["dx"], blk["u"], blk["w"][0]

    def named(self, name: str) -> np.ndarray:
        """The view of one of ``FIELD_NAMES``."""
        return getattr(self, "hm" if name == "h" else name)
