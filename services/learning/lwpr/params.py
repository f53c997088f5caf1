"""Hyperparameters of an LWPR model.

LWPR after Vijayakumar, D'Souza and Schaal, "Incremental online learning in high dimensions",
Neural Computation 17 (2005); the defaults follow the LWPR library of Klanke, Vijayakumar and
Schaal (JMLR 9, 2008). Activations ``w`` are kernel values in (0, 1]; kernel quantities refer to
normalized inputs (user inputs divided by ``norm_in``). The array-valued settings ``init_D``,
``norm_in`` and ``norm_out`` are arguments of ``LWPR`` itself.
"""

from collections.abc import Mapping

import msgspec


class LWPRParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The scalar hyperparameters of an LWPR model (one set shared by all outputs)."""

    # initial learning rate of the gradient descent on the distance metric (per element of M)
    init_alpha: float = 50.0
    # a new field is created at x when no field is activated above w_gen; it copies D from the
    # most activated field if that one is trustworthy and activated above 0.1 w_gen, else init_D
    w_gen: float = 0.1
    # when two fields are both activated above w_prune, the one with the smaller trace of D (the
    # wider one) is removed; 1.0 disables pruning
    w_prune: float = 1.0
    # weight of the smoothness penalty penalty/n_in * sum D_ij^2 in the leave-one-out cost
    penalty: float = 1e-6
    # adapt only the diagonal of M (D stays diagonal)
    diag_only: bool = True
    # adapt the distance metric at all
    update_D: bool = True
    # incremental delta-bar-delta meta learning of the learning rates alpha, and its rate
    meta: bool = False
    meta_rate: float = 250.0
    # forgetting factor schedule: after each update of a field lambda <- tau lambda + (1 - tau) final
    init_lambda: float = 0.999
    final_lambda: float = 0.99999
    tau_lambda: float = 0.9999
    # initial PLS variance accumulator (a numerical regularizer, normalized input^2)
    init_S2: float = 1e-10
    # a further PLS projection is used when the cross-validated error with the current ones is
    # below add_threshold times the error with one fewer (at most n_in; new fields use min(2, n_in))
    add_threshold: float = 0.5
    # fields activated at or below w_cutoff are neither updated nor used in a prediction
    w_cutoff: float = 0.001
    # hard cap on the number of fields per output: at the cap no field is created and the existing
    # ones keep adapting (memory O(max_rfs n_in^2) per output)
    max_rfs: int = 500


_TYPES = {f.name: f.type for f in msgspec.structs.fields(LWPRParams)}


def cast_params(values: Mapping[str, object]) -> LWPRParams:
    """``LWPRParams`` from keyword arguments or a model file's map, each value converted to its
    field's type (a file stores every value as a float). ``TypeError`` on an unknown name."""
    unknown = values.keys() - _TYPES.keys()
    if unknown:
        raise TypeError(f"unknown LWPR parameters: {sorted(unknown)}")
    return LWPRParams(**{name: _TYPES[name](value) for name, value in values.items()})
