"""GMM variational inference (Arenz et al. 2023), the fixed-K variant the thesis uses (3.4, Alg. 1).

What this implements (``../shared/reference/gmmvi-spec.md``; "SEQTRUX" in the JAX port's letters):
a fixed number K of components, exactly S samples drawn from *each* component per iteration (no sample
database), the Stein natural-gradient estimate with self-normalised importance weights over all K*S
samples, a KL trust-region update per component (bisection on log eta), an improvement-based KL bound
per component, and the direct weight update with a fixed step size. Quirks kept on purpose:

- the reward history starts at float32.min, so the first iteration *decreases* every KL bound (to
  0.85 eps0) and the second increases it;
- the background density is the uniform mixture of the K sampling components, not the GMM weights;
- eta = max(e^lower, temperature), so no step is larger than the "full" natural-gradient step;
- a failed component update (no feasible eta, or a non-PD result) keeps the old component and
  cold-starts the next eta search (stored eta = -1).

Public API::

    gmm = init(key, num_components, dim, *, prior_mean=0.0, prior_scale=1.0, init_std=2.0, diagonal=True)
    gmm, trace = fit(log_density, gmm, key, *, num_iterations, samples_per_component, config=None)
    x = sample(gmm, key, n)          # [n, dim]
    lp = log_prob(gmm, x)            # [n]

``log_density`` maps one sample ``[dim]`` to a scalar and must be differentiable. ``fit`` is one
jit-compiled ``lax.scan``. To pass runtime inputs (reward weights, goals, a start state) without
recompiling, give ``jax.tree_util.Partial(fn, *args)``: its args are traced leaves and ``fn`` is called
as ``fn(*args, x)``; only ``fn`` itself (its identity) is part of the compilation cache key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.scipy.linalg import cho_solve, solve_triangular
from jax.tree_util import Partial

F32_MIN = float(np.finfo(np.float32).min)
F32_MAX = float(np.finfo(np.float32).max)
LOG_2PI = float(np.log(2.0 * np.pi))
LOG_WEIGHT_FLOOR = -69.07  # weights >= 1e-30


@dataclasses.dataclass(frozen=True)
class Config:
    """GMMVI settings (defaults: the module defaults of both reference implementations, spec section 5).

    eta_search: how the bisection on log eta is driven (same midpoints, same result): "while" is the
    reference ``lax.while_loop`` (at most ``eta_search_max_iterations`` steps); "unrolled" runs
    ``eta_search_steps`` masked steps as straight-line code; "parallel" runs ``eta_search_blocks``
    blocks of ``eta_search_levels`` steps, evaluating the KL at all 2^levels - 1 candidate midpoints of
    a block at once (fewer sequential device steps, more arithmetic). In float32 the bracket collapses
    to adjacent floats within ~27 halvings, so 30-32 steps reproduce the loop.
    """

    temperature: float = 1.0
    initial_kl_bound: float = 1.0
    min_kl_bound: float = 1e-3
    max_kl_bound: float = 1.0
    kl_bound_inc: float = 1.15
    kl_bound_dec: float = 0.85
    weight_stepsize: float = 1.0
    eta_search: str = "while"
    eta_search_steps: int = 32
    eta_search_max_iterations: int = 1000
    eta_search_levels: int = 5
    eta_search_blocks: int = 6

    def __post_init__(self) -> None:
        if self.eta_search not in ("while", "unrolled", "parallel"):
            raise ValueError(f"eta_search must be 'while', 'unrolled' or 'parallel', got {self.eta_search!r}")
        if not (0 < self.min_kl_bound <= self.initial_kl_bound <= self.max_kl_bound):
            raise ValueError("need 0 < min_kl_bound <= initial_kl_bound <= max_kl_bound")
        if self.temperature <= 0:
            raise ValueError("temperature must be > 0")


def as_config(config: Config | Mapping[str, Any] | None) -> Config:
    if config is None:
        return Config()
    if isinstance(config, Config):
        return config
    return Config(**dict(config))


@struct.dataclass
class GMM:
    """A Gaussian mixture plus the per-component algorithm state (a frozen pytree).

    log_weights: [K]; means: [K, D]; chols: [K, D] standard deviations (diagonal) or [K, D, D] lower
    Cholesky factors of the covariances (full). kl_bounds [K], last_etas [K] (-1: cold start),
    reward_history [K, 2] (older, newer), num_updates [] int32 (0: fresh, bounds set from the config).
    """

    log_weights: jax.Array
    means: jax.Array
    chols: jax.Array
    kl_bounds: jax.Array
    last_etas: jax.Array
    reward_history: jax.Array
    num_updates: jax.Array
    diagonal: bool = struct.field(pytree_node=False, default=True)

    @property
    def num_components(self) -> int:
        return self.means.shape[0]

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    @property
    def weights(self) -> jax.Array:
        return jnp.exp(self.log_weights)

    def covariances(self) -> jax.Array:
        """[K, D, D] covariance matrices."""
        if self.diagonal:
            return jax.vmap(jnp.diag)(self.chols**2)
        return self.chols @ jnp.swapaxes(self.chols, -1, -2)


# ----------------------------------------------------------------------------------------------
# Construction, sampling, densities
# ----------------------------------------------------------------------------------------------


def init(key, num_components: int, dim: int, *, prior_mean=0.0, prior_scale=1.0, init_std=2.0,
         diagonal: bool = True) -> GMM:
    """Uniform weights; means ~ N(prior_mean, prior_scale^2 I) (one component: at prior_mean);
    every covariance init_std^2 I (Table A.13: init std 2.0, prior mean 0, prior scale 1)."""
    K, D = int(num_components), int(dim)
    if K < 1 or D < 1:
        raise ValueError(f"need num_components >= 1 and dim >= 1, got {K}, {D}")
    prior_mean = jnp.broadcast_to(jnp.asarray(prior_mean, jnp.float32), (D,))
    if K == 1:
        means = prior_mean[None]
    else:
        means = prior_mean + jnp.asarray(prior_scale, jnp.float32) * jax.random.normal(key, (K, D))
    std = jnp.asarray(init_std, jnp.float32)
    chols = jnp.full((K, D), std) if diagonal else jnp.broadcast_to(std * jnp.eye(D), (K, D, D))
    return GMM(
        log_weights=jnp.full((K,), -np.log(K), jnp.float32),
        means=means.astype(jnp.float32),
        chols=chols.astype(jnp.float32),
        kl_bounds=jnp.ones((K,), jnp.float32),
        last_etas=-jnp.ones((K,), jnp.float32),
        reward_history=jnp.full((K, 2), F32_MIN, jnp.float32),
        num_updates=jnp.zeros((), jnp.int32),
        diagonal=bool(diagonal),
    )


def sample_components(gmm: GMM, key, samples_per_component: int) -> jax.Array:
    """Exactly ``samples_per_component`` samples from every component: [K, S, D]."""
    eps = jax.random.normal(key, (gmm.num_components, samples_per_component, gmm.dim), gmm.means.dtype)
    if gmm.diagonal:
        return gmm.means[:, None] + gmm.chols[:, None] * eps
    return gmm.means[:, None] + jnp.einsum("kij,ksj->ksi", gmm.chols, eps)


def sample(gmm: GMM, key, n: int) -> jax.Array:
    """n samples from the mixture: [n, D]."""
    k1, k2 = jax.random.split(key)
    comp = jax.random.categorical(k1, gmm.log_weights, shape=(n,))
    eps = jax.random.normal(k2, (n, gmm.dim), gmm.means.dtype)
    if gmm.diagonal:
        return gmm.means[comp] + gmm.chols[comp] * eps
    return gmm.means[comp] + jnp.einsum("nij,nj->ni", gmm.chols[comp], eps)


def component_log_densities(gmm: GMM, x: jax.Array) -> jax.Array:
    """log N(x_n; mu_o, Sigma_o) for all components and samples: x [N, D] -> [K, N]."""
    diff = x[None] - gmm.means[:, None]  # [K, N, D]
    if gmm.diagonal:
        maha = jnp.sum((diff / gmm.chols[:, None]) ** 2, -1)
        logdet = 2.0 * jnp.sum(jnp.log(gmm.chols), -1)
    else:
        y = jax.vmap(lambda L, d: solve_triangular(L, d.T, lower=True).T)(gmm.chols, diff)
        maha = jnp.sum(y**2, -1)
        logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(gmm.chols, axis1=-2, axis2=-1)), -1)
    return -0.5 * (maha + logdet[:, None] + gmm.dim * LOG_2PI)


def log_prob(gmm: GMM, x: jax.Array) -> jax.Array:
    """Mixture log density: x [n, D] -> [n] (a single [D] sample gives a scalar)."""
    x = jnp.asarray(x)
    single = x.ndim == 1
    lp = jax.nn.logsumexp(gmm.log_weights[:, None] + component_log_densities(gmm, jnp.atleast_2d(x)), axis=0)
    return lp[0] if single else lp


def _precision_times_diff(gmm: GMM, x: jax.Array) -> jax.Array:
    """Sigma_o^-1 (x_n - mu_o): [K, N, D]."""
    diff = x[None] - gmm.means[:, None]
    if gmm.diagonal:
        return diff / (gmm.chols[:, None] ** 2)
    return jax.vmap(lambda L, d: cho_solve((L, True), d.T).T)(gmm.chols, diff)


# ----------------------------------------------------------------------------------------------
# One iteration (Algorithm 1)
# ----------------------------------------------------------------------------------------------


def _stein_estimate(gmm: GMM, x, target_grads, comp_logdens, log_bg):
    """Negated expected Hessian and gradient of log p~ - log q per component (spec step 4, SNIS)."""
    log_q = jax.nn.logsumexp(gmm.log_weights[:, None] + comp_logdens, axis=0)  # [N]
    resp = jnp.exp(gmm.log_weights[:, None] + comp_logdens - log_q[None])  # [K, N]
    prec_diff = _precision_times_diff(gmm, x)  # [K, N, D]
    grad_log_q = -jnp.einsum("kn,knd->nd", resp, prec_diff)
    g = target_grads - grad_log_q  # [N, D]
    w = jax.nn.softmax(comp_logdens - log_bg[None], axis=1)  # [K, N]
    exp_grad = w @ g  # [K, D]
    if gmm.diagonal:
        exp_hess = jnp.einsum("kn,nd,knd->kd", w, g, prec_diff)
    else:
        a = jnp.einsum("kn,ni,knj->kij", w, g, prec_diff)
        exp_hess = 0.5 * (a + jnp.swapaxes(a, -1, -2))
    return -exp_hess, -exp_grad


def _diag_kl_fn(mean, chol, hess_neg, grad_neg):
    D = mean.shape[0]
    old_prec = 1.0 / chol**2
    old_lin = old_prec * mean
    reward_lin = hess_neg * mean - grad_neg

    def at(eta, with_params=False):
        new_prec = (eta * old_prec + hess_neg) / eta
        new_mean = ((eta * old_lin + reward_lin) / eta) / new_prec
        kl = 0.5 * (jnp.maximum(0.0, jnp.sum(jnp.log(new_prec / old_prec) + old_prec / new_prec) - D)
                    + jnp.sum((mean - new_mean) ** 2 * old_prec))
        return (kl, new_mean, 1.0 / jnp.sqrt(new_prec)) if with_params else kl

    return at


def _full_kl_fn(mean, chol, hess_neg, grad_neg):
    D = mean.shape[0]
    eye = jnp.eye(D, dtype=mean.dtype)
    old_inv_chol = solve_triangular(chol, eye, lower=True)
    old_prec = old_inv_chol.T @ old_inv_chol
    old_lin = old_prec @ mean
    reward_lin = hess_neg @ mean - grad_neg
    old_logdet = 2.0 * jnp.sum(jnp.log(jnp.diag(chol)))

    def at(eta, with_params=False):
        new_prec = (eta * old_prec + hess_neg) / eta
        chol_prec = jnp.linalg.cholesky(new_prec)
        bad = jnp.any(jnp.isnan(chol_prec))
        chol_prec = jnp.where(bad, eye, chol_prec)
        new_mean = cho_solve((chol_prec, True), (eta * old_lin + reward_lin) / eta)
        inv_chol_prec = solve_triangular(chol_prec, eye, lower=True)
        new_logdet = -2.0 * jnp.sum(jnp.log(jnp.diag(chol_prec)))
        trace = jnp.sum((inv_chol_prec @ old_inv_chol.T) ** 2)
        maha = jnp.sum((old_inv_chol @ (mean - new_mean)) ** 2)
        kl = 0.5 * (old_logdet - D - new_logdet + trace + maha)
        kl = jnp.where(bad, F32_MAX, kl)
        if not with_params:
            return kl
        new_cov = inv_chol_prec.T @ inv_chol_prec
        return kl, new_mean, jnp.linalg.cholesky(0.5 * (new_cov + new_cov.T))

    return at


def _eta_bracket(eps, last_eta):
    warm = last_eta > 0
    safe_log = jnp.log(jnp.where(warm, last_eta, 1.0))
    lo = jnp.where(warm, jnp.maximum(0.0, safe_log - 3.0), -20.0)
    hi = jnp.where(warm, safe_log + 3.0, 80.0)
    return lo, hi, 0.5 * (lo + hi), jnp.asarray(-1000.0, jnp.float32), jnp.asarray(False)


def _running(s, eps):
    lo, hi, mid, kl, _ = s
    diff = jnp.minimum(jnp.exp(hi) - jnp.exp(mid), jnp.exp(mid) - jnp.exp(lo))
    return (diff >= 0.1) & ((jnp.abs(eps - kl) >= 0.1 * eps) | jnp.isnan(kl))


def _bisect(s, kl, eps, mid_after=None):
    """One bisection step given KL at the current midpoint. Returns the new state."""
    lo, hi, mid, _, feasible = s
    accept = jnp.abs(eps - kl) < 0.1 * eps
    below = eps > kl  # NaN compares False: infeasible, move towards larger eta (smaller steps)
    new_lo = jnp.where(accept | ~below, mid, lo)
    new_hi = jnp.where(accept | below, mid, hi)
    nxt = 0.5 * (new_lo + new_hi) if mid_after is None else mid_after
    return new_lo, new_hi, jnp.where(accept, mid, nxt), kl, feasible | (below & ~accept)


def _freeze(go, new, old):
    return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, old)


def _eta_search(kl_at: Callable, eps, last_eta, config: Config):
    """Bisection on log eta (spec section 3). Returns (lower, upper) in log space after the fix-up
    "lower <- upper if a feasible upper bound was found"; the update succeeds iff lower == upper.

    All three drivers visit the same midpoints: "while" (reference loop), "unrolled" (fixed number of
    masked steps) and "parallel" (per block, KL at every midpoint the next L steps could visit, i.e. a
    2^L - 1 point grid, evaluated at once, then the L comparisons walked on that grid).
    """
    state = _eta_bracket(eps, last_eta)
    if config.eta_search == "while":
        def cond(c):
            return (c[0] < config.eta_search_max_iterations) & _running(c[1], eps)

        _, state = jax.lax.while_loop(cond, lambda c: (c[0] + 1, _bisect(c[1], kl_at(jnp.exp(c[1][2])), eps)),
                                      (0, state))
    elif config.eta_search == "unrolled":
        def masked(_, s):
            return _freeze(_running(s, eps), _bisect(s, kl_at(jnp.exp(s[2])), eps), s)

        state = jax.lax.fori_loop(0, config.eta_search_steps, masked, state, unroll=True)
    else:
        L = config.eta_search_levels
        G = 2**L
        for _ in range(config.eta_search_blocks):
            lo, hi = state[0], state[1]
            pts = lo + (hi - lo) * (jnp.arange(1, G, dtype=jnp.float32) / G)
            kls = jax.vmap(kl_at)(jnp.exp(pts))
            j = jnp.asarray(G // 2, jnp.int32)
            for level in range(L):
                s = (state[0], state[1], pts[j - 1], state[3], state[4])
                half = G // 2 ** (level + 2)
                below = eps > kls[j - 1]
                j_next = jnp.where(below, j - half, j + half)
                mid_after = pts[jnp.clip(j_next, 1, G - 1) - 1] if half else None
                go = _running(s, eps)
                state = _freeze(go, _bisect(s, kls[j - 1], eps, mid_after), state)
                j = jnp.where(go, j_next, j)
    lo, hi, _, _, feasible = state
    return jnp.where(feasible, hi, lo), hi


def _update_component(mean, chol, eps, last_eta, hess_neg, grad_neg, *, diagonal: bool, config: Config):
    kl_at = (_diag_kl_fn if diagonal else _full_kl_fn)(mean, chol, hess_neg, grad_neg)
    lo, hi = _eta_search(kl_at, eps, last_eta, config)
    eta = jnp.maximum(jnp.exp(lo), config.temperature)
    kl, new_mean, new_chol = kl_at(eta, with_params=True)
    ok = (lo == hi) & (kl < F32_MAX) & jnp.all(jnp.isfinite(new_chol)) & jnp.all(jnp.isfinite(new_mean))
    return (jnp.where(ok, new_mean, mean), jnp.where(ok, new_chol, chol),
            jnp.where(ok, eta, -1.0), ok, jnp.where(ok, kl, -1.0))


def _adapt_kl_bounds(gmm: GMM, config: Config) -> jax.Array:
    """Improvement-based KL bounds (spec section 2): grow if r[t-1] > r[t-2], else shrink."""
    improved = gmm.reward_history[:, 0] < gmm.reward_history[:, 1]
    return jnp.where(improved,
                     jnp.minimum(config.kl_bound_inc * gmm.kl_bounds, config.max_kl_bound),
                     jnp.maximum(config.kl_bound_dec * gmm.kl_bounds, config.min_kl_bound))


def start(gmm: GMM, config: Config) -> GMM:
    """Set the initial KL bounds of a fresh GMM (num_updates == 0) from the config; else unchanged."""
    fresh = gmm.num_updates == 0
    return gmm.replace(kl_bounds=jnp.where(fresh, jnp.full_like(gmm.kl_bounds, config.initial_kl_bound), gmm.kl_bounds))


def evaluate(log_density, x: jax.Array, has_aux: bool = False):
    """vmap(value_and_grad(log_density)) over x [N, D] -> (values [N], grads [N, D], aux or None)."""
    if has_aux:
        (val, aux), grad = jax.vmap(jax.value_and_grad(log_density, has_aux=True))(x)
    else:
        val, grad = jax.vmap(jax.value_and_grad(log_density))(x)
        aux = None
    return val, grad, aux


def update(gmm: GMM, x: jax.Array, target: jax.Array, target_grads: jax.Array, config: Config):
    """Algorithm 1 on samples x [K*S, D] drawn S per component (component-major) from ``gmm``.

    target [N] = log p~(x), target_grads [N, D]. Returns (new gmm, info dict).
    """
    K = gmm.num_components
    S = x.shape[0] // K
    T = config.temperature
    comp_logdens = component_log_densities(gmm, x)  # [K, N]
    log_bg = jax.nn.logsumexp(comp_logdens, axis=0) - jnp.log(K)  # uniform mixture of the samplers
    log_q = jax.nn.logsumexp(gmm.log_weights[:, None] + comp_logdens, axis=0)
    own = (target - log_q).reshape(K, S)
    elbo = jnp.sum(jnp.exp(gmm.log_weights) * jnp.mean(own, axis=1))

    kl_bounds = _adapt_kl_bounds(gmm, config)
    hess_neg, grad_neg = _stein_estimate(gmm, x, target_grads, comp_logdens, log_bg)
    upd = jax.vmap(partial(_update_component, diagonal=gmm.diagonal, config=config))
    means, chols, etas, ok, kls = upd(gmm.means, gmm.chols, kl_bounds, gmm.last_etas, hess_neg, grad_neg)
    new = gmm.replace(means=means, chols=chols, kl_bounds=kl_bounds, last_etas=etas)

    # direct weight update with the updated components and the old weights (spec section 4)
    new_logdens = component_log_densities(new, x)
    new_log_q = jax.nn.logsumexp(gmm.log_weights[:, None] + new_logdens, axis=0)
    v = jax.nn.softmax(new_logdens - log_bg[None], axis=1)
    ell = v @ (target - T * new_log_q)  # [K]
    rewards = T * gmm.log_weights + ell
    if K > 1:
        lw = gmm.log_weights + config.weight_stepsize / T * ell
        lw = jnp.maximum(lw - jax.nn.logsumexp(lw), LOG_WEIGHT_FLOOR)
        lw = lw - jax.nn.logsumexp(lw)
    else:
        lw = gmm.log_weights
    new = new.replace(log_weights=lw, reward_history=jnp.stack([gmm.reward_history[:, 1], rewards], 1),
                      num_updates=gmm.num_updates + 1)
    info = {"elbo": elbo, "kl_bounds": kl_bounds, "update_success": ok, "kl": kls, "eta": etas,
            "component_rewards": rewards}
    return new, info


def step(log_density, gmm: GMM, key, samples_per_component: int, config: Config, has_aux: bool = False):
    """Sample S per component, evaluate log p~ and its gradient, update. Returns (gmm, info, batch)
    where batch = (x [K, S, D], values [K, S], aux with leading [K, S] or None)."""
    K, S = gmm.num_components, samples_per_component
    xs = sample_components(gmm, key, S)
    x = xs.reshape(K * S, gmm.dim)
    val, grad, aux = evaluate(log_density, x, has_aux)
    new, info = update(gmm, x, val, grad, config)
    if aux is not None:
        aux = jax.tree.map(lambda a: a.reshape((K, S) + a.shape[1:]), aux)
    return new, info, (xs, val.reshape(K, S), aux)


def _iteration_trace(gmm_after: GMM, info: dict, batch, has_aux: bool) -> dict:
    xs, vals, aux = batch
    K, S = vals.shape
    flat = jnp.argmax(vals)
    trace = {
        "elbo": info["elbo"],
        "log_weights": gmm_after.log_weights,
        "kl_bounds": info["kl_bounds"],
        "update_success": info["update_success"],
        "mean_log_density": jnp.mean(vals),
        "max_log_density": jnp.max(vals),
        "component_mean_log_density": jnp.mean(vals, axis=1),
        "component_max_log_density": jnp.max(vals, axis=1),
        "best_sample": xs.reshape(K * S, -1)[flat],
    }
    if has_aux:
        trace["best_aux"] = jax.tree.map(lambda a: a.reshape((K * S,) + a.shape[2:])[flat], aux)
    return trace


def run(log_density, gmm: GMM, key, num_iterations: int, samples_per_component: int, config: Config,
        has_aux: bool = False, callback: Callable | None = None, callback_every: Any = 0,
        keep_last_batch: bool = False, iterations: Any = None):
    """The un-jitted core of :func:`fit` (call it inside your own jit): a ``lax.scan`` of :func:`step`.

    With ``callback`` and ``callback_every > 0``, ``callback(iteration, max_log_density)`` runs on the
    host (``jax.debug.callback``) after every ``callback_every``-th iteration (for progress bars).
    With ``keep_last_batch`` it returns (gmm, trace, last) where last = (x [K, S, D], values [K, S],
    aux [K, S, ...] or None): the samples of the final iteration (drawn before its update) and their
    log densities, as Algorithm 2 picks its result from them.

    ``iterations`` (a traced int in [1, num_iterations], optional): run only that many iterations, as a
    ``lax.while_loop``, so that one compiled planner serves every iteration budget up to
    ``num_iterations`` (the trace keeps ``num_iterations`` rows; those past ``iterations`` are zero).
    Iteration i draws with ``split(key, num_iterations)[i]`` either way, and JAX's (partitionable)
    threefry split is prefix-stable, so n iterations give the same result as ``num_iterations = n``.
    ``callback_every`` may be traced too.
    """
    gmm = start(gmm, config)
    K, S = gmm.num_components, samples_per_component
    keys = jax.random.split(key, num_iterations)

    def one(g, k, i):
        g2, info, batch = step(log_density, g, k, samples_per_component, config, has_aux)
        tr = _iteration_trace(g2, info, batch, has_aux)
        if callback is not None:
            jax.lax.cond((callback_every > 0) & ((i + 1) % jnp.maximum(callback_every, 1) == 0),
                         lambda: jax.debug.callback(callback, i + 1, tr["max_log_density"]), lambda: None)
        return g2, (batch if keep_last_batch else None), tr

    init_batch = None
    if keep_last_batch:
        shapes = jax.eval_shape(log_density, jnp.zeros((gmm.dim,), gmm.means.dtype))
        aux0 = jax.tree.map(lambda a: jnp.zeros((K, S) + a.shape, a.dtype), shapes[1]) if has_aux else None
        init_batch = (jnp.zeros((K, S, gmm.dim), gmm.means.dtype), jnp.zeros((K, S), gmm.means.dtype), aux0)
    if iterations is None:
        def body(carry, xs):
            g2, batch, tr = one(carry[0], *xs)
            return (g2, batch), tr

        (gmm, last), trace = jax.lax.scan(body, (gmm, init_batch), (keys, jnp.arange(num_iterations)))
    else:
        row = jax.eval_shape(lambda g: one(g, keys[0], 0)[2], gmm)
        trace0 = jax.tree.map(lambda a: jnp.zeros((num_iterations,) + a.shape, a.dtype), row)

        def wbody(state):
            i, g, _, tr_all = state
            g2, batch, tr = one(g, keys[i], i)
            return i + 1, g2, batch, jax.tree.map(lambda buf, v: buf.at[i].set(v), tr_all, tr)

        n = jnp.clip(jnp.asarray(iterations, jnp.int32), 1, num_iterations)
        _, gmm, last, trace = jax.lax.while_loop(lambda st: st[0] < n, wbody, (jnp.int32(0), gmm, init_batch, trace0))
    return (gmm, trace, last) if keep_last_batch else (gmm, trace)


@partial(jax.jit, static_argnames=("num_iterations", "samples_per_component", "config", "has_aux"))
def _fit_jit(log_density, gmm, key, num_iterations, samples_per_component, config, has_aux):
    return run(log_density, gmm, key, num_iterations, samples_per_component, config, has_aux)


def fit(log_density, gmm: GMM, key, *, num_iterations: int, samples_per_component: int,
        config: Config | Mapping[str, Any] | None = None, has_aux: bool = False):
    """Run ``num_iterations`` GMMVI iterations as one jitted ``lax.scan``. Returns (gmm, trace).

    trace (leading axis: iteration): elbo [I] (estimate before each update), log_weights [I, K] (after),
    kl_bounds [I, K], update_success [I, K], mean/max_log_density [I], component_mean/max_log_density
    [I, K], best_sample [I, D] (the best sample drawn in each iteration) and, with ``has_aux=True``
    (``log_density`` returns ``(value, aux)``), best_aux: the aux of that sample.
    """
    if not isinstance(log_density, Partial):
        log_density = Partial(log_density)
    return _fit_jit(log_density, gmm, key, int(num_iterations), int(samples_per_component),
                    as_config(config), bool(has_aux))
