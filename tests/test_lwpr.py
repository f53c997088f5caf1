"""Tests of services.learning.lwpr (fast; each well under 20 s)."""

from __future__ import annotations

import numpy as np
import pytest

from services.learning.lwpr import LWPR, LWPRFileError
from services.learning.lwpr.table import FIELD_NAMES, layout


def _sine_model(n: int = 3000, seed: int = 0) -> tuple[LWPR, np.random.Generator]:
    rng = np.random.default_rng(seed)
    model = LWPR(1, init_D=20.0, init_alpha=100.0, w_gen=0.2)
    for x in rng.uniform(-1, 1, n):
        model.update([x], [np.sin(3 * x) + rng.normal(0, 0.02)])
    return model, rng


def test_fresh_model_predicts_zero():
    model = LWPR(3, 2)
    assert model.n_rfs == [0, 0]
    np.testing.assert_array_equal(model.predict([0.1, 0.2, 0.3]), [0.0, 0.0])
    y, support, std = model.predict([0.1, 0.2, 0.3], confidence=True)
    np.testing.assert_array_equal(y, [0.0, 0.0])
    np.testing.assert_array_equal(support, [0.0, 0.0])
    np.testing.assert_array_equal(model.predict_many(np.zeros((4, 3))), np.zeros((4, 2)))


def test_learns_1d_function():
    model, _ = _sine_model()
    X = np.linspace(-0.9, 0.9, 50)[:, None]
    err = model.predict_many(X)[:, 0] - np.sin(3 * X[:, 0])
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert 1 < model.n_rfs[0] < 40
    for x in X[::7]:
        assert model.predict(x)[0] == pytest.approx(model.predict_many(x[None])[0, 0], abs=1e-12)
    y, support, std = model.predict([0.3], confidence=True)
    assert 0.0 < support[0] <= 1.0 and 0.0 < std[0] < 0.5


def test_far_from_data_is_zero_with_zero_support():
    model, _ = _sine_model(1000)
    y, support, std = model.predict([50.0], confidence=True)
    assert y[0] == 0.0 and support[0] == 0.0 and std[0] == np.inf
    assert model.predict([50.0])[0] == 0.0


def test_fields_bounded_under_long_stream():
    rng = np.random.default_rng(1)
    model = LWPR(2, init_D=400.0, w_gen=0.3, max_rfs=12, update_D=False)
    X = rng.uniform(-1, 1, (100_000, 2))
    # a cheap stream of 1e5 samples: every 50th is learned (2000 updates, >> max_rfs)
    for i, x in enumerate(X):
        if i % 50 == 0:
            model.update(x, [x[0] * x[1]])
    assert model.n_rfs == [12]
    assert model.subs[0].capacity <= 12


def test_save_load_round_trip_bit_identical(tmp_path):
    model, rng = _sine_model(1500)
    path = tmp_path / "m.lwpr"
    model.save(path)
    loaded = LWPR.load(path)
    X = rng.uniform(-1.2, 1.2, (200, 1))
    np.testing.assert_array_equal(loaded.predict_many(X), model.predict_many(X))
    for x in X[:20]:
        np.testing.assert_array_equal(loaded.predict(x), model.predict(x))
    # both continue identically
    for x in X[:100]:
        model.update(x, [np.cos(x[0])])
        loaded.update(x, [np.cos(x[0])])
    np.testing.assert_array_equal(loaded.predict_many(X), model.predict_many(X))


def test_bad_files_raise_clear_error(tmp_path):
    model, _ = _sine_model(500)
    good = tmp_path / "good.lwpr"
    model.save(good)
    data = good.read_bytes()
    cases = {
        "truncated.lwpr": data[: len(data) // 2],
        "corrupt.lwpr": data[:-40] + bytes([data[-40] ^ 0xFF]) + data[-39:],
        "foreign.lwpr": b'{"format": "something else"}',
        "empty.lwpr": b"",
    }
    for name, content in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(LWPRFileError, match=name):
            LWPR.load(path)
    with pytest.raises(LWPRFileError, match="missing.lwpr"):
        LWPR.load(tmp_path / "missing.lwpr")


def test_deterministic_for_same_data_order():
    a, _ = _sine_model(800, seed=3)
    b, _ = _sine_model(800, seed=3)
    X = np.linspace(-1, 1, 101)[:, None]
    np.testing.assert_array_equal(a.predict_many(X), b.predict_many(X))


def test_multi_output_and_copy():
    rng = np.random.default_rng(2)
    model = LWPR(2, 2, init_D=10.0, w_gen=0.2, diag_only=False, meta=True, norm_out=[1.0, 10.0])
    for x in rng.uniform(-1, 1, (3000, 2)):
        model.update(x, [x[0] + x[1] ** 2, 10 * np.sin(2 * x[0])])
    X = rng.uniform(-0.8, 0.8, (200, 2))
    pred = model.predict_many(X)
    assert np.sqrt(np.mean((pred[:, 0] - X[:, 0] - X[:, 1] ** 2) ** 2)) < 0.05
    assert np.sqrt(np.mean((pred[:, 1] - 10 * np.sin(2 * X[:, 0])) ** 2)) < 0.5
    twin = model.copy()
    twin.update([0.1, 0.1], [5.0, 5.0])
    np.testing.assert_array_equal(model.predict_many(X), pred)
    assert not np.array_equal(twin.predict_many(X), pred)


def _assert_same_fields(compiled: LWPR, ref: LWPR) -> None:
    """Every stored quantity of every field agrees: each of the file format's field state by
    name, then the whole table but its scratch rows (so that no row is left out)."""
    a, b = compiled.subs[0], ref.subs[0]
    assert (a.n, a.n_pruned, a.n_open) == (b.n, b.n_pruned, b.n_open)
    for name in FIELD_NAMES:
        np.testing.assert_allclose(a.field(name, a.n), b.field(name, b.n), rtol=1e-7, atol=1e-9, err_msg=name)
    rows, n_rows = layout(a.n_in)
    state = np.ones(n_rows, dtype=bool)
    for name in ("dx", "u", "w"):  # activation terms of the last update, computed differently
        state[slice(*rows[name])] = False
    np.testing.assert_allclose(a.T[state, : a.n], b.T[state, : b.n], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("n_in", [2, 5])
def test_compiled_update_matches_reference_update(n_in):
    """The compiled diagonal update (default parameters) and the general numpy update agree, field by field."""
    rng = np.random.default_rng(4)
    fast = LWPR(n_in, init_D=3.0, init_alpha=100.0, w_gen=0.2)
    ref = LWPR(n_in, init_D=3.0, init_alpha=100.0, w_gen=0.2)
    ref.subs[0].compiled = False
    X = rng.uniform(-1, 1, (1500, n_in))
    Y = np.sin(2 * X[:, 0]) + X[:, 1] ** 2 + rng.normal(0, 0.02, len(X))
    for i, (x, y) in enumerate(zip(X, Y)):
        np.testing.assert_allclose(fast.update(x, [y]), ref.update(x, [y]), rtol=1e-7, atol=1e-9)
        if i % 100 == 0:
            _assert_same_fields(fast, ref)
    _assert_same_fields(fast, ref)
    assert fast.n_rfs == ref.n_rfs
    Xt = rng.uniform(-1, 1, (200, n_in))
    np.testing.assert_allclose(fast.predict_many(Xt), ref.predict_many(Xt), rtol=1e-7, atol=1e-9)
    y, support, std = fast.predict(Xt[0], confidence=True)
    y_ref, support_ref, std_ref = ref.predict(Xt[0], confidence=True)
    np.testing.assert_allclose([y, support, std], [y_ref, support_ref, std_ref], rtol=1e-6, atol=1e-9)


def _predict_from_fields(model: LWPR, X: np.ndarray) -> np.ndarray:
    """The LWPR prediction written out in numpy from the exported field state (normalization 1)."""
    f = model.subs[0].export()
    d = model.n_in
    dx = X[:, None, :] - f["c"][None]  # (N, K, d)
    u = np.einsum("kij,nkj->nki", f["M"], dx)
    w = np.exp(-0.5 * np.sum(u * u, axis=2))
    w *= (w > model.params.w_cutoff) & (f["n_data"] > 2 * d)[None]
    yl = f["beta0"][None] + np.sum((X[:, None, :] - f["mean_x"][None]) * f["slope"][None], axis=2)
    sw = w.sum(axis=1)
    return np.divide((w * yl).sum(axis=1), sw, out=np.zeros(len(X)), where=sw > 0)


@pytest.mark.parametrize("diag_only", [True, False])
def test_compiled_prediction_matches_the_field_formula(diag_only):
    """The compiled prediction is the activation-weighted mean of the local linear models, for a
    diagonal and for a full distance metric, also far from the data (exactly 0)."""
    rng = np.random.default_rng(9)
    model = LWPR(3, init_D=4.0, init_alpha=50.0, w_gen=0.2, diag_only=diag_only)
    X = rng.uniform(-1, 1, (800, 3))
    for x in X:
        model.update(x, [np.sin(2 * x[0]) + x[1] * x[2]])
    if not diag_only:
        M = model.subs[0].export()["M"]
        assert np.abs(M[:, 0, 1:]).max() > 0.0  # a full metric was learned
    Xt = np.vstack([rng.uniform(-1, 1, (300, 3)), [[9.0, 9.0, 9.0]]])
    pred = model.predict_many(Xt)[:, 0]
    np.testing.assert_allclose(pred, _predict_from_fields(model, Xt), rtol=1e-10, atol=1e-12)
    assert pred[-1] == 0.0
    assert model.predict(Xt[0])[0] == pred[0]
