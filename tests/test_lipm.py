"""Tests of model.lipm against the LIPM mathematics x'' = C (x - z)."""

import numpy as np
import pytest

from model import lipm

C = 21.8
W = np.sqrt(C)
RNG = np.random.default_rng(0)
X0, V0, Z = RNG.uniform(-0.1, 0.1, 200), RNG.uniform(-0.6, 0.6, 200), RNG.uniform(-0.05, 0.05, 200)


def test_propagate_solves_the_ode():
    t, h = 0.3, 1e-5
    x, v = lipm.propagate(X0, V0, t, C, Z)
    xp, vp = lipm.propagate(X0, V0, t + h, C, Z)
    xm, vm = lipm.propagate(X0, V0, t - h, C, Z)
    np.testing.assert_allclose((xp - xm) / (2 * h), v, atol=1e-8)
    np.testing.assert_allclose((vp - vm) / (2 * h), C * (x - Z), atol=1e-5)
    x0, v0 = lipm.propagate(X0, V0, 0.0, C, Z)
    np.testing.assert_allclose(x0, X0)
    np.testing.assert_allclose(v0, V0)


def test_propagate_backward_inverts_forward():
    x, v = lipm.propagate(X0, V0, 0.4, C, Z)
    xb, vb = lipm.propagate(x, v, -0.4, C, Z)
    np.testing.assert_allclose(xb, X0, atol=1e-12)
    np.testing.assert_allclose(vb, V0, atol=1e-12)


@pytest.mark.parametrize("t", [0.05, 0.2, 0.5, 1.0])
def test_orbital_energy_conserved(t):
    e0 = lipm.orbital_energy(X0, V0, C, Z)
    x, v = lipm.propagate(X0, V0, t, C, Z)
    np.testing.assert_allclose(lipm.orbital_energy(x, v, C, Z), e0, atol=1e-10 * np.cosh(W * t) ** 2)


def test_time_to_position_inverts_propagation():
    t_true = RNG.uniform(0.0, 0.6, X0.shape)
    x_t, v_t = lipm.propagate(X0, V0, t_true, C, Z)
    t = lipm.time_to_position(X0, V0, x_t, C, Z)
    assert np.all(t <= t_true + 1e-9)  # the earliest visit, possibly before t_true
    x_back, _ = lipm.propagate(X0, V0, t, C, Z)
    np.testing.assert_allclose(x_back, x_t, atol=1e-9)
    # with the direction of the crossing given, the crossing at t_true is found
    t_dir = lipm.time_to_position(X0, V0, x_t, C, Z, direction=np.sign(v_t))
    assert np.all(t_dir <= t_true + 1e-9)
    _, v_back = lipm.propagate(X0, V0, t_dir, C, Z)
    assert np.all(np.sign(v_back) == np.sign(v_t))


def test_time_to_position_two_roots_and_never():
    # turning back (E < 0 about z = 0): comes in to the apex 0.03, goes out again
    x0, v0 = 0.06, -W * np.sqrt(0.06 ** 2 - 0.03 ** 2)
    t_apex = lipm.time_to_velocity(x0, v0, 0.0, C)
    assert lipm.propagate(x0, v0, t_apex, C)[0] == pytest.approx(0.03)
    t_in = lipm.time_to_position(x0, v0, 0.045, C)
    t_out = lipm.time_to_position(x0, v0, 0.045, C, direction=1)
    assert t_in < t_apex < t_out
    assert t_out == pytest.approx(2 * t_apex - t_in)
    assert lipm.time_to_position(x0, v0, 0.02, C) == np.inf  # never gets that close
    assert lipm.time_to_position(x0, v0, 0.06, C) == 0.0
    assert lipm.time_to_position(0.01, 0.0, 0.01, C, z=0.01) == 0.0  # at rest on the ZMP
    assert lipm.time_to_position(0.01, 0.0, 0.02, C, z=0.01) == np.inf


def test_time_to_velocity_inverts_propagation():
    t_true = RNG.uniform(0.0, 0.6, X0.shape)
    _, v_t = lipm.propagate(X0, V0, t_true, C, Z)
    t = lipm.time_to_velocity(X0, V0, v_t, C, Z)
    assert np.all(t <= t_true + 1e-9)
    np.testing.assert_allclose(lipm.propagate(X0, V0, t, C, Z)[1], v_t, atol=1e-9)
    assert lipm.time_to_velocity(0.0, 0.1, 0.05, C) == np.inf  # speeds up, never slows


def test_scalar_in_scalar_out():
    t = lipm.time_to_position(0.0, 0.2, 0.05, C)
    assert np.ndim(t) == 0 and np.isfinite(t)
    assert np.ndim(lipm.propagate(0.0, 0.2, 0.1, C)[0]) == 0


@pytest.mark.parametrize("T", [0.05, 0.25, 0.45, 0.8])
def test_constant_zmp_lands_on_target(T):
    x_T = RNG.uniform(-0.1, 0.1, X0.shape)
    z = lipm.constant_zmp(X0, V0, x_T, T, C)
    np.testing.assert_allclose(lipm.propagate(X0, V0, T, C, z)[0], x_T, atol=1e-10)


def test_constant_zmp_depends_on_v0_fully():
    # constant_zmp's closed form, checked against the independent linear solve in z
    x0, v0, x_T, T = 0.02, 0.3, 0.05, 0.4
    ch, sh = np.cosh(W * T), np.sinh(W * T)
    z_solve = np.linalg.solve([[1 - ch]], [x_T - x0 * ch - v0 / W * sh])[0]
    assert lipm.constant_zmp(x0, v0, x_T, T, C) == pytest.approx(z_solve)


@pytest.mark.parametrize("T", [0.05, 0.3, 0.7])
def test_capture_point_zmp_lands_on_target(T):
    xi_T = RNG.uniform(-0.1, 0.1, X0.shape)
    z = lipm.capture_point_zmp(X0, V0, xi_T, T, C)
    x, v = lipm.propagate(X0, V0, T, C, z)
    np.testing.assert_allclose(lipm.capture_point(x, v, C), xi_T, atol=1e-10)


def test_capture_point_is_captured():
    z = lipm.capture_point(X0, V0, C)
    assert np.allclose(lipm.orbital_energy(X0, V0, C, z), 0.0, atol=1e-12)
    x, v = lipm.propagate(X0, V0, 3.0, C, z)
    np.testing.assert_allclose(x, z, atol=1e-5)
    np.testing.assert_allclose(v, 0.0, atol=1e-4)


def test_time_to_capture_point():
    t = lipm.time_to_capture_point(0.0, 0.2, 0.1, C, z=-0.01)
    x, v = lipm.propagate(0.0, 0.2, t, C, -0.01)
    assert lipm.capture_point(x, v, C) == pytest.approx(0.1)
    assert lipm.time_to_capture_point(0.0, 0.2, 0.0, C) == np.inf  # moving away


def test_distance_for_energy_inverts_energy():
    d = lipm.distance_for_energy(V0, -0.5 * C * 0.03 ** 2, C)
    np.testing.assert_allclose(lipm.orbital_energy(d, V0, C), -0.5 * C * 0.03 ** 2, atol=1e-12)
    assert lipm.distance_for_energy(0.2, 0.0, C) == pytest.approx(0.2 / W)
    assert np.isnan(lipm.distance_for_energy(0.1, 0.5 * 0.2 ** 2, C))
