"""GMMVI known-answer tests (stages/plan/gmmvi.py): Gaussian targets (exact optimum), a Gaussian-mixture
target (ELBO -> log Z), a multimodal target (components find different modes), and the quirks the
reference implementations have (KL-bound schedule, eta-search drivers), diagonal and full covariance."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.tree_util import Partial

from stages.plan import gmmvi

MEAN = jnp.array([1.0, -2.0])
COV = jnp.array([[1.0, 0.8], [0.8, 2.0]])
PREC = jnp.linalg.inv(COV)
LOG_Z_GAUSS = float(np.log(2 * np.pi) + 0.5 * np.log(np.linalg.det(np.asarray(COV))))


def gauss_log_density(x):
    d = x - MEAN
    return -0.5 * d @ PREC @ d  # unnormalised: log Z = log(2 pi) + 0.5 log det COV


def test_full_covariance_single_gaussian_reaches_the_exact_optimum():
    g = gmmvi.init(jax.random.PRNGKey(0), 1, 2, diagonal=False)
    g, trace = gmmvi.fit(gauss_log_density, g, jax.random.PRNGKey(1), num_iterations=150, samples_per_component=100)
    np.testing.assert_allclose(g.means[0], MEAN, atol=1e-3)
    np.testing.assert_allclose(g.covariances()[0], COV, atol=2e-3)
    assert abs(float(trace["elbo"][-1]) - LOG_Z_GAUSS) < 1e-3
    assert bool(jnp.all(trace["update_success"]))


def test_diagonal_single_gaussian_matches_the_mean_field_optimum():
    # KL(q||p) over diagonal Gaussians is minimised by mu = m and sigma_d^2 = 1 / (Sigma^-1)_dd
    g = gmmvi.init(jax.random.PRNGKey(0), 1, 2, diagonal=True)
    g, trace = gmmvi.fit(gauss_log_density, g, jax.random.PRNGKey(1), num_iterations=300, samples_per_component=200)
    np.testing.assert_allclose(g.means[0], MEAN, atol=0.15)
    np.testing.assert_allclose(g.chols[0] ** 2, 1.0 / np.diag(np.asarray(PREC)), rtol=0.1)
    # the mean-field ELBO is below log Z by exactly 0.5 * log(det(diag(P)) * det(Sigma)), here 0.38
    gap = 0.5 * np.log(np.prod(np.diag(np.asarray(PREC))) * np.linalg.det(np.asarray(COV)))
    assert abs(float(jnp.mean(trace["elbo"][-50:])) - (LOG_Z_GAUSS - gap)) < 0.05


MIX_MEANS = jnp.array([[-4.0, 0.0], [4.0, 0.0], [0.0, 5.0]])
MIX_STDS = jnp.array([0.7, 1.0, 0.5])
MIX_WEIGHTS = jnp.array([0.2, 0.3, 0.5])
MIX_LOG_Z = float(np.log(3.0))


def mixture_log_density(x):
    lp = -0.5 * jnp.sum(((x - MIX_MEANS) / MIX_STDS[:, None]) ** 2, -1) - 2 * jnp.log(MIX_STDS) - jnp.log(2 * jnp.pi)
    return jax.nn.logsumexp(lp + jnp.log(MIX_WEIGHTS)) + MIX_LOG_Z  # a normalised mixture times Z = 3


@pytest.mark.parametrize("diagonal", [True, False])
def test_mixture_target_elbo_approaches_log_z(diagonal):
    # VI is mode-seeking: with too few or badly placed components a mode can be missed (then the ELBO
    # stays below log Z by -log of the covered mass); 6 components from these seeds cover all three.
    for seed in (1, 2):
        g = gmmvi.init(jax.random.PRNGKey(seed), 6, 2, prior_scale=3.0, init_std=3.0, diagonal=diagonal)
        g, trace = gmmvi.fit(mixture_log_density, g, jax.random.PRNGKey(seed + 10), num_iterations=300,
                             samples_per_component=100)
        assert abs(float(jnp.mean(trace["elbo"][-20:])) - MIX_LOG_Z) < 0.02
        # the weight a GMM puts near each target mode equals that mode's weight
        near = np.linalg.norm(np.asarray(g.means)[:, None] - np.asarray(MIX_MEANS)[None], axis=-1).argmin(1)
        mass = np.bincount(near, weights=np.asarray(g.weights), minlength=3)
        np.testing.assert_allclose(mass, MIX_WEIGHTS, atol=0.02)


CORNERS = jnp.array([[-3.0, -3.0], [3.0, -3.0], [-3.0, 3.0], [3.0, 3.0]])


def corners_log_density(x):
    return jax.nn.logsumexp(-0.5 * jnp.sum(((x - CORNERS) / 0.5) ** 2, -1))


@pytest.mark.parametrize("diagonal", [True, False])
def test_multimodal_target_components_find_different_modes(diagonal):
    g = gmmvi.init(jax.random.PRNGKey(0), 6, 2, prior_scale=3.0, init_std=3.0, diagonal=diagonal)
    g, _ = gmmvi.fit(corners_log_density, g, jax.random.PRNGKey(10), num_iterations=200, samples_per_component=50)
    means = np.asarray(g.means)
    dist = np.linalg.norm(means[:, None] - np.asarray(CORNERS)[None], axis=-1)
    assert (dist.min(axis=0) < 0.3).all(), f"every mode needs a component: {np.round(means, 2)}"
    mass = np.bincount(dist.argmin(1), weights=np.asarray(g.weights), minlength=4)
    np.testing.assert_allclose(mass, 0.25, atol=0.05)


def test_kl_bound_schedule_quirk_first_decrease_then_increase():
    g = gmmvi.init(jax.random.PRNGKey(0), 2, 2)
    _, trace = gmmvi.fit(gauss_log_density, g, jax.random.PRNGKey(1), num_iterations=3, samples_per_component=20)
    # history starts at float32.min twice -> "no improvement" -> 0.85 * eps0, then improvement -> * 1.15
    np.testing.assert_allclose(trace["kl_bounds"][0], 0.85, rtol=1e-6)
    np.testing.assert_allclose(trace["kl_bounds"][1], min(0.85 * 1.15, 1.0), rtol=1e-6)


def _random_component_problems(rng, B, D, diagonal):
    """Random trust-region problems: cold and warm starts, tiny to huge curvature, some non-PD."""
    mean = rng.normal(size=(B, D))
    scale = 10 ** rng.uniform(-2, 4, size=(B, 1))
    sign = np.where(rng.uniform(size=(B, 1)) < 0.2, -1.0, 1.0)
    if diagonal:
        chol = np.exp(0.3 * rng.normal(size=(B, D)))
        hess_neg = sign * np.abs(rng.normal(size=(B, D))) * scale
    else:
        chol = np.tril(0.2 * rng.normal(size=(B, D, D)), -1) + np.eye(D) * np.exp(0.3 * rng.normal(size=(B, D, 1)))
        A = rng.normal(size=(B, D, D))
        hess_neg = sign[..., None] * (A @ np.swapaxes(A, -1, -2) / D) * scale[..., None]
    grad_neg = rng.normal(size=(B, D)) * scale
    eps = 10 ** rng.uniform(-3, 0, size=B)
    last = np.where(rng.uniform(size=B) < 0.5, -1.0, np.exp(rng.uniform(0, 10, size=B)))
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    return tuple(map(f32, (mean, chol, eps, last, hess_neg, grad_neg)))


@pytest.mark.parametrize("diagonal", [True, False])
def test_eta_search_drivers_agree(diagonal):
    # the three drivers must visit the same midpoints (run eagerly: compiling the unrolled forms is slow)
    args = _random_component_problems(np.random.default_rng(0), 48 if diagonal else 16, 5 if diagonal else 3, diagonal)
    out = {}
    with jax.disable_jit():
        for mode in ("while", "unrolled", "parallel"):
            f = jax.vmap(partial(gmmvi._update_component, diagonal=diagonal, config=gmmvi.Config(eta_search=mode)))
            out[mode] = f(*args)
    ok = np.asarray(out["while"][3])
    assert 0.3 < ok.mean() < 1.0  # both successful and failed updates occur
    for mode in ("unrolled", "parallel"):
        np.testing.assert_array_equal(out[mode][3], ok)
        np.testing.assert_allclose(out[mode][0], out["while"][0], rtol=1e-4, atol=1e-5)  # means
        np.testing.assert_allclose(out[mode][1], out["while"][1], rtol=1e-4, atol=1e-6)  # chols
        np.testing.assert_allclose(out[mode][2], out["while"][2], rtol=1e-4)  # etas (-1 where failed)


def test_trust_region_step_respects_the_kl_bound():
    args = _random_component_problems(np.random.default_rng(1), 32, 4, True)
    mean, chol, eps, last, hn, gn = args
    new_mean, new_chol, eta, ok, kl = jax.jit(jax.vmap(partial(gmmvi._update_component, diagonal=True,
                                                               config=gmmvi.Config())))(*args)
    ok = np.asarray(ok)
    # KL(new || old) for diagonal Gaussians, by hand
    r = (np.asarray(new_chol) / np.asarray(chol)) ** 2
    kl_hand = 0.5 * np.sum(r - 1 - np.log(r) + (np.asarray(new_mean) - np.asarray(mean)) ** 2 / np.asarray(chol) ** 2, -1)
    np.testing.assert_allclose(kl_hand[ok], np.asarray(kl)[ok], rtol=1e-3, atol=1e-6)
    assert (kl_hand[ok] <= 1.1 * np.asarray(eps)[ok] + 1e-6).all()
    assert (np.asarray(eta)[ok] >= 1.0).all()  # eta >= temperature
    np.testing.assert_array_equal(np.asarray(new_mean)[~ok], np.asarray(mean)[~ok])  # failed: unchanged


def test_sample_and_log_prob():
    key = jax.random.PRNGKey(3)
    g = gmmvi.init(key, 3, 4, prior_scale=2.0, init_std=0.5)
    x = gmmvi.sample(g, jax.random.PRNGKey(4), 20000)
    assert x.shape == (20000, 4)
    np.testing.assert_allclose(jnp.mean(x, 0), jnp.mean(g.means, 0), atol=0.05)  # uniform weights
    lp = gmmvi.log_prob(g, x[:7])
    # by hand: log sum_o pi_o N(x; mu_o, 0.25 I)
    d2 = np.sum((np.asarray(x[:7])[:, None] - np.asarray(g.means)[None]) ** 2, -1)
    by_hand = np.log(np.mean(np.exp(-0.5 * d2 / 0.25) / (2 * np.pi * 0.25) ** 2, axis=1))
    np.testing.assert_allclose(lp, by_hand, rtol=1e-5)
    # the same mixture with full covariances gives the same density
    full = g.replace(chols=jax.vmap(jnp.diag)(g.chols), diagonal=False)
    np.testing.assert_allclose(gmmvi.log_prob(full, x[:7]), lp, rtol=1e-5)
    assert gmmvi.sample_components(g, key, 5).shape == (3, 5, 4)
    assert gmmvi.log_prob(g, x[0]).shape == ()


def test_runtime_arguments_do_not_recompile():
    def shifted(shift, x):
        return -0.5 * jnp.sum((x - shift) ** 2)

    g = gmmvi.init(jax.random.PRNGKey(0), 2, 3)
    before = gmmvi._fit_jit._cache_size()
    outs = []
    for s in (0.0, 1.5, -2.0):
        g2, _ = gmmvi.fit(Partial(shifted, jnp.full(3, s)), g, jax.random.PRNGKey(1), num_iterations=60,
                          samples_per_component=30)
        outs.append(float(jnp.sum(g2.weights[:, None] * g2.means) / 3))
    assert gmmvi._fit_jit._cache_size() == before + 1
    np.testing.assert_allclose(outs, [0.0, 1.5, -2.0], atol=0.3)


def test_aux_trace_and_bad_config():
    def ld(x):
        v = -jnp.sum(x**2)
        return v, {"twice": 2 * v}

    g = gmmvi.init(jax.random.PRNGKey(0), 2, 3)
    _, trace = gmmvi.fit(ld, g, jax.random.PRNGKey(1), num_iterations=5, samples_per_component=10, has_aux=True)
    np.testing.assert_allclose(trace["best_aux"]["twice"], 2 * trace["max_log_density"], rtol=1e-6)
    assert trace["best_sample"].shape == (5, 3) and trace["log_weights"].shape == (5, 2)
    with pytest.raises(ValueError, match="eta_search"):
        gmmvi.Config(eta_search="golden")


def test_runtime_iteration_count_matches_the_static_scan():
    """run(..., iterations=n) in a loop of capacity N gives what a scan of n iterations gives (iteration i
    draws with split(key, N)[i], and the split is prefix-stable), with the trace rows past n zero."""
    cfg = gmmvi.as_config(None)
    g = gmmvi.init(jax.random.PRNGKey(0), 2, 3)
    key = jax.random.PRNGKey(5)
    static = jax.jit(lambda g, k: gmmvi.run(gauss3, g, k, 9, 12, cfg))
    runtime = jax.jit(lambda g, k, n: gmmvi.run(gauss3, g, k, 64, 12, cfg, iterations=n))
    g_s, tr_s = static(g, key)
    g_r, tr_r = runtime(g, key, 9)
    np.testing.assert_allclose(g_r.means, g_s.means, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(g_r.chols, g_s.chols, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(tr_r["elbo"][:9], tr_s["elbo"], rtol=1e-5, atol=1e-6)
    assert tr_r["elbo"].shape == (64,) and not np.any(np.asarray(tr_r["elbo"][9:]))
    g_3, _ = runtime(g, key, 3)  # the same compiled loop, fewer iterations: a different (earlier) state
    assert not np.allclose(g_3.means, g_r.means)
    assert runtime._cache_size() == 1


def gauss3(x):
    return -0.5 * jnp.sum((x - jnp.array([1.0, -1.0, 0.5])) ** 2)
