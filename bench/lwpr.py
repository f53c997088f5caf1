"""`biped bench lwpr`: LWPR accuracy, model size and per-call latency.

Cross problem (Vijayakumar et al. 2005; the LWPR library's ``cross`` example):
``f = max(exp(-10 x1^2), exp(-50 x2^2), 1.25 exp(-5 (x1^2 + x2^2)))``, x uniform on [-1, 1]^2,
uniform noise +-0.05, one pass, ``init_D = 50 I``, ``init_alpha = 250``, ``w_gen = 0.2`` and the
library defaults otherwise (``diag_only``, ``update_D``, no meta learning, ``penalty = 1e-6``).
nMSE = MSE / variance of the targets on the noise-free 41 x 41 grid.

Five-input, two-output problem ("five_d"): a plausible step-adjustment law
(inputs: trunk pitch +-0.2 rad, pitch rate +-1 rad/s, roll +-0.1 rad, roll rate +-1 rad/s,
commanded step 0..0.08 m; outputs: step-size offset in m and timing offset in s), Gaussian noise
of 2 mm and 2 ms. ``nmse`` is on held-out noise-free targets; ``nmse_noisy`` on the same inputs
with fresh noise, next to ``noise_floor_nmse`` (noise variance / noisy-target variance), the best
``nmse_noisy`` any model can reach.

``--reference SRC`` (a checkout of the C library, github.com/ipab-slmc/lwpr) builds it outside the repository
(bench/lwpr_reference.py) and runs it on the same data with the same settings in the same run, called from
Python one sample at a time as ours is; ``vs_reference`` gives ours / C for nMSE, number of fields and the
median update and predict times.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from orchestrator.arguments import non_negative_int, positive_int
from services.learning.lwpr import LWPR

CROSS_PARAMS = {"init_D": 50.0, "init_alpha": 250.0, "w_gen": 0.2}
FIVE_D_RANGES = np.array([0.2, 1.0, 0.1, 1.0, 0.08])
FIVE_D_NOISE = np.array([0.002, 0.002])


def cross(X: np.ndarray) -> np.ndarray:
    x1, x2 = X[..., 0], X[..., 1]
    return np.maximum.reduce([np.exp(-10 * x1**2), np.exp(-50 * x2**2), 1.25 * np.exp(-5 * (x1**2 + x2**2))])


def five_d(X: np.ndarray) -> np.ndarray:
    """Step-size offset (m) and timing offset (s) from (pitch, pitch rate, roll, roll rate, step)."""
    pitch, dpitch, roll, droll, step = (X[:, i] / FIVE_D_RANGES[i] for i in range(5))
    capture = pitch + 0.5 * dpitch
    lateral = roll + 0.4 * droll
    d_step = 0.04 * np.tanh(capture) * (0.6 + 0.4 * step) + 0.01 * lateral**2
    d_time = -0.03 * np.tanh(0.8 * lateral) * (1.0 - 0.3 * step) + 0.01 * np.exp(-capture**2) - 0.005
    return np.stack([d_step, d_time], axis=1)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=positive_int, default=20_000, help="training samples (one pass)")
    parser.add_argument("--stream", type=positive_int, default=100_000, help="length of the update-latency stream")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed of the data")
    parser.add_argument("--reference", type=Path, default=os.environ.get("BIPED_LWPR_REFERENCE"), metavar="SRC",
                        help="a checkout of the C LWPR (github.com/ipab-slmc/lwpr): build it outside the repository "
                             "and compare on the same data in this run (default BIPED_LWPR_REFERENCE)")


def _nmse(pred: np.ndarray, target: np.ndarray) -> float:
    return float(np.mean((pred - target) ** 2) / np.var(target))


def _timed_updates(model, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    ns = np.empty(len(X), dtype=np.int64)
    clock = time.perf_counter_ns
    for i, (x, y) in enumerate(zip(X, Y)):
        t0 = clock()
        model.update(x, y)
        ns[i] = clock() - t0
    return ns


def _timed_predictions(model, X: np.ndarray) -> np.ndarray:
    ns = np.empty(len(X), dtype=np.int64)
    clock = time.perf_counter_ns
    for i, x in enumerate(X):
        t0 = clock()
        model.predict(x)
        ns[i] = clock() - t0
    return ns


def _us(ns: np.ndarray) -> float:
    return round(float(np.median(ns)) / 1e3, 2)


def cross_data(n: int, rng) -> dict:
    """The cross problem's training set (one pass), its noise-free test grid and prediction probes."""
    X = rng.uniform(-1, 1, (n, 2))
    g = np.linspace(-1, 1, 41)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    return {"X": X, "Y": (cross(X) + rng.uniform(-0.05, 0.05, n))[:, None], "grid": grid,
            "probes": rng.uniform(-1, 1, (10_000, 2))}


def five_d_data(n: int, rng) -> dict:
    """The five-input problem's training set, held-out inputs, their noise-free and noisy targets."""
    def sample(k):
        X = rng.uniform(-1, 1, (k, 5)) * FIVE_D_RANGES
        X[:, 4] = rng.uniform(0, 0.08, k)
        return X

    X = sample(n)
    Xt = sample(5_000)
    Yt = five_d(Xt)
    return {"X": X, "Y": five_d(X) + rng.normal(0, 1, (n, 2)) * FIVE_D_NOISE, "Xt": Xt, "Yt": Yt,
            "Yt_noisy": Yt + rng.normal(0, 1, Yt.shape) * FIVE_D_NOISE}


#: the models' settings: the library's defaults otherwise
CROSS_MODEL = dict(n_in=2, n_out=1, **CROSS_PARAMS)
FIVE_D_MODEL = dict(n_in=5, n_out=2, norm_in=[0.2, 1.0, 0.1, 1.0, 0.08], norm_out=[0.04, 0.03], init_D=2.0,
                    init_alpha=100.0, w_gen=0.2)


def ours(n_in: int, n_out: int, **settings) -> LWPR:
    return LWPR(n_in, n_out, **settings)


def _cross_result(data: dict, make) -> dict:
    model = make(**CROSS_MODEL)
    update_ns = _timed_updates(model, data["X"], data["Y"])
    nmse = _nmse(model.predict_many(data["grid"])[:, 0], cross(data["grid"]))
    return {"nmse": round(nmse, 5), "n_rf": model.n_rfs[0], "predict_us_p50": _us(_timed_predictions(model, data["probes"])),
            "update_us_p50": _us(update_ns), "model": model}


def _stream_result(args, rng) -> dict:
    """Median update time around the 1e4-th and the ``stream``-th update of one long stream."""
    n = args.stream
    X = rng.uniform(-1, 1, (n, 2))
    Y = cross(X) + rng.uniform(-0.05, 0.05, n)
    model = LWPR(2, **CROSS_PARAMS)
    ns = _timed_updates(model, X, Y[:, None])
    early = min(10_000, n // 2)
    return {
        "update_us_at_1e4": round(float(np.median(ns[early - 1000 : early + 1000])) / 1e3, 2),
        "update_us_at_1e5": round(float(np.median(ns[n - 2000 :])) / 1e3, 2),
        "n_rf_at_end_of_stream": model.n_rfs[0],
    }


def _five_d_result(data: dict, make) -> dict:
    model = make(**FIVE_D_MODEL)
    update_ns = _timed_updates(model, data["X"], data["Y"])
    pred = model.predict_many(data["Xt"])
    Yt, noisy = data["Yt"], data["Yt_noisy"]
    return {
        "nmse": [round(_nmse(pred[:, i], Yt[:, i]), 5) for i in range(2)],
        "nmse_noisy": [round(_nmse(pred[:, i], noisy[:, i]), 5) for i in range(2)],
        "noise_floor_nmse": [round(float(FIVE_D_NOISE[i] ** 2 / np.var(noisy[:, i])), 5) for i in range(2)],
        "n_rf": model.n_rfs,
        "update_us_p50": _us(update_ns),
        "predict_us_p50": _us(_timed_predictions(model, data["Xt"])),
    }


def _ratios(mine: dict, ref: dict) -> dict:
    """ours / reference for the errors, the number of fields and the median call times."""
    def ratio(a, b):
        return [round(x / y, 3) for x, y in zip(a, b)] if isinstance(a, list) else round(a / b, 3)

    return {k: ratio(mine[k], ref[k]) for k in ("nmse", "n_rf", "update_us_p50", "predict_us_p50")}


def run(args) -> dict:
    rng = np.random.default_rng(args.seed)
    cross_set, five_set = cross_data(args.samples, rng), five_d_data(args.samples, rng)
    result = _cross_result(cross_set, ours)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "cross.lwpr")
        result.pop("model").save(path)
        result["bytes"] = os.path.getsize(path)
    result.update(_stream_result(args, rng))
    result["five_d"] = _five_d_result(five_set, ours)
    if args.reference is not None:
        from bench.lwpr_reference import ReferenceLWPR, build

        lib = build(args.reference)

        def reference(n_in: int, n_out: int, **settings) -> ReferenceLWPR:
            return ReferenceLWPR(lib, n_in, n_out, **settings)

        ref_cross = _cross_result(cross_set, reference)
        ref_cross.pop("model")
        ref = {"cross": ref_cross, "five_d": _five_d_result(five_set, reference)}
        result["reference"] = {"library": str(lib), **ref}
        result["vs_reference"] = {"cross": _ratios(result, ref["cross"]), "five_d": _ratios(result["five_d"], ref["five_d"])}
    return result
