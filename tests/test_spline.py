"""Latent spline maths (stages.vae.splines) and the Eq. 27 filter: scipy references and identities."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

from stages.vae import spline_model, splines


@pytest.mark.parametrize("T_z,K", [(76, 2), (301, 8), (750, 20), (10, 3), (40, 7)])
def test_basis_matches_scipy_design_matrix(T_z, K):
    t = splines.knot_vector(T_z, K)
    assert len(t) == K + 6
    ref = BSpline.design_matrix(np.arange(T_z, dtype=float), t, 3).toarray()
    B = np.asarray(splines.basis_matrix(T_z, K, xp=np))
    np.testing.assert_allclose(B, ref, atol=1e-12)
    Bj = np.asarray(jax.jit(lambda: splines.basis_matrix(T_z, K))())  # the JAX version, float32
    np.testing.assert_allclose(Bj, ref, atol=1e-6)
    assert B.shape == (T_z, K + 2)
    np.testing.assert_allclose(B.sum(1), 1.0, atol=1e-12)  # partition of unity, incl. the last point


def test_knots_scale_with_duration():
    assert splines.num_knots(750) == 20  # thesis Fig. 6: 15 s, 20 knots, 22 basis functions
    assert splines.num_knots(301) == 8
    assert splines.num_knots(76) == 2
    assert splines.num_knots(3) == 2


def test_ridge_fit_is_eq25_and_recovers_spline_curves():
    rng = np.random.default_rng(0)
    B = np.asarray(splines.basis_matrix(120, 6, xp=np))
    theta = rng.normal(size=(B.shape[1], 3))
    tau = B @ theta
    np.testing.assert_allclose(np.asarray(splines.fit(jnp.asarray(B), jnp.asarray(tau), 1e-9)), theta, atol=1e-3)
    lam = 0.01
    y = rng.normal(size=(120, 3))
    ref = np.linalg.solve(B.T @ B + lam * np.eye(B.shape[1]), B.T @ y)
    np.testing.assert_allclose(np.asarray(splines.fit(jnp.asarray(B), jnp.asarray(y), lam)), ref, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.asarray(splines.reconstruct(jnp.asarray(B), jnp.asarray(ref))), B @ ref, atol=1e-5)


def test_polar_round_trip_across_pi():
    T = 200
    phase = -0.3 * np.arange(T) + 2.5  # negative phase velocity, wraps through +-pi many times
    logr = np.log(0.5 + 0.2 * np.sin(np.arange(T) / 20))
    xy = splines.polar_to_cart(jnp.asarray(phase), jnp.asarray(logr), 0.01)
    ph2, lr2 = splines.cart_to_polar(xy, 0.01)
    np.testing.assert_allclose(np.asarray(ph2), phase, atol=1e-4)  # unwrapped: continuous, same start
    np.testing.assert_allclose(np.asarray(lr2), logr, atol=1e-4)
    d = splines.phase_velocity(ph2)
    np.testing.assert_allclose(np.asarray(d), -0.3, atol=1e-4)
    np.testing.assert_allclose(np.asarray(splines.integrate_phase(ph2[0], d)), phase, atol=1e-3)
    # x = r cos(phase), y = r sin(phase) (the convention fixed in the module doc)
    r = np.exp(logr[0]) + 0.01
    np.testing.assert_allclose(np.asarray(xy[0]), [r * np.cos(2.5), r * np.sin(2.5)], atol=1e-5)


def test_latent_trajectory_fit_and_reconstruction():
    T_z, D = 151, 6
    t = np.arange(T_z)
    phase = 1.0 - 0.25 * t
    tau = np.zeros((T_z, D), np.float32)
    tau[:, :2] = np.asarray(splines.polar_to_cart(jnp.asarray(phase), jnp.full(T_z, np.log(0.8)), 0.01))
    tau[:, 2:] = np.stack([np.sin(t / 40 + k) for k in range(D - 2)], -1)
    B = jnp.asarray(splines.basis_matrix(T_z, splines.num_knots(T_z), xp=np), jnp.float32)
    p = splines.fit_latent_trajectory(B, jnp.asarray(tau), 0.01, 0.01)
    np.testing.assert_allclose(np.asarray(B @ p.dphase), -0.25, atol=2e-3)
    rec = np.asarray(splines.reconstruct_latent_trajectory(B, p, 0.01))
    assert np.sqrt(np.mean((rec - tau) ** 2)) < 0.02
    stats = (-0.25, 0.1, np.log(0.8), 0.2)
    z = splines.pack(p, *stats)
    assert z.shape == (splines.packed_dim(B.shape[1], D),)
    q = splines.unpack(z, B.shape[1], D, *stats)
    for a, b in zip(p, q, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-5)
    # differentiable end to end
    g = jax.grad(lambda zz: jnp.sum(splines.reconstruct_latent_trajectory(B, splines.unpack(zz, B.shape[1], D, *stats), 0.01) ** 2))(z)
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)


def test_overlap_filter_eq27():
    rng = np.random.default_rng(1)
    out = rng.normal(size=(6, 3, 2))
    first = np.asarray(spline_model.overlap_average(jnp.asarray(out), None))
    np.testing.assert_allclose(first, out[:, 0], atol=1e-6)
    a = 0.3
    filt = np.asarray(spline_model.overlap_average(jnp.asarray(out), a))
    w = (1 - a) ** np.arange(3)
    # t = 4: all N = 3 terms, a_norm = a / (1 - (1 - a)^N)
    expect = a / (1 - (1 - a) ** 3) * (w[0] * out[4, 0] + w[1] * out[3, 1] + w[2] * out[2, 2])
    np.testing.assert_allclose(filt[4], expect, atol=1e-6)
    # t = 1: only i = 0, 1 exist, weights renormalised
    np.testing.assert_allclose(filt[1], (out[1, 0] + w[1] * out[0, 1]) / (1 + w[1]), atol=1e-6)
    const = np.ones((5, 4, 2))
    np.testing.assert_allclose(np.asarray(spline_model.overlap_average(jnp.asarray(const), 0.05)), 1.0, atol=1e-6)
