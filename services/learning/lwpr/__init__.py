"""Locally Weighted Projection Regression (LWPR): a bounded-memory incremental function approximator.

Algorithm after S. Vijayakumar, A. D'Souza and S. Schaal, "Incremental online learning in high
dimensions", Neural Computation 17 (2005), and the LWPR library of S. Klanke, S. Vijayakumar and
S. Schaal, "A library for locally weighted projection regression", JMLR 9 (2008). This is an
independent implementation in numpy, with compiled (numba) kernels for the default update and
the prediction; defaults follow the library's.

Each output is an independent sub-model made of receptive fields, each a Gaussian kernel with its
own distance metric and a local linear model fitted by incremental partial least squares.

- ``params``: ``LWPRParams``, the hyperparameters.
- ``model``: ``LWPR``, the multi-output model (update, predict, copy, save, load).
- ``submodel``: the receptive fields of one output: activation, creation, pruning, prediction.
- ``table``: the table holding all fields of one output, and named views of it.
- ``update``: the reference update, for any parameters.
- ``kernel``: the compiled update for a diagonal metric without meta learning (the defaults), and
  the compiled prediction.
- ``files``: the versioned, checksummed file format; ``LWPRFileError``.
"""

from services.learning.lwpr.files import LWPRFileError
from services.learning.lwpr.model import LWPR
from services.learning.lwpr.params import LWPRParams

__all__ = ["LWPR", "LWPRFileError", "LWPRParams"]
