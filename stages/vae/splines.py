"""Latent spline representation (thesis 3.2.3, Eqs. 24-26, Figs. 6-7), in JAX (jit, vmap, grad).

B-spline basis: cubic, clamped. K distinct knots u_0..u_{K-1} evenly spaced over the latent time steps
[0, T_z - 1]; the knot vector repeats each end 3 more times, giving M = K + 2 basis functions (the thesis:
20 knots for a 15 s latent trajectory, 22 basis functions). K scales with the duration:
K = max(2, round(knots_per_15s * T_z / 750)) at 50 Hz (:func:`num_knots`). The basis matrix
B [T_z, M] is evaluated at t = 0..T_z-1 by the Cox-de Boor recursion (the last point belongs to the
last interval, so rows sum to 1).

Ridge fit (Eq. 25): theta = (B^T B + lambda I)^-1 B^T tau, per latent dimension.

Polar dimensions (Eq. 26, the first two latents). The thesis writes m_{c->p} with atan2(tau_1, tau_0)
but m_{p->c} as (sin, cos), which are not inverses of each other; here both use the standard
convention tau_0 = r cos(phase), tau_1 = r sin(phase), phase = unwrap(atan2(tau_1, tau_0)), and the
log radius is log(max(r - r_min, eps)) (eps = 1e-6 instead of the thesis' max(0, .), which would give
log 0). The spline encodes the phase *velocity* (rad per latent step, finite differences of the phase;
dphase[0] is copied from dphase[1]) and the log radius; a phase start value completes it:
phase_t = phase_start + sum_{s=1..t} dphase_s.

Spline parameters (:class:`SplineParams`): cart [M, D_z - 2], dphase [M], logr [M], phase_start [].
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

DEGREE = 3
EPS_LOG = 1e-6


def num_knots(latent_steps: int, knots_per_15s: float = 20.0, fps: float = 50.0) -> int:
    """Distinct knots for a latent trajectory of ``latent_steps`` steps (>= 2)."""
    return max(2, int(round(knots_per_15s * latent_steps / (15.0 * fps))))


def knot_vector(latent_steps: int, knots: int) -> np.ndarray:
    """Clamped cubic knot vector over [0, latent_steps - 1]: K distinct knots, ends repeated -> K + 6."""
    u = np.linspace(0.0, float(max(latent_steps - 1, 1)), knots)
    return np.concatenate([np.full(DEGREE, u[0]), u, np.full(DEGREE, u[-1])])


def basis_matrix(latent_steps: int, knots: int, xp: Any = jnp) -> Any:
    """Cox-de Boor: B [latent_steps, knots + 2] evaluated at t = 0, 1, ..., latent_steps - 1."""
    t = xp.asarray(knot_vector(latent_steps, knots))
    x = xp.arange(latent_steps, dtype=t.dtype)
    n_int = len(knot_vector(latent_steps, knots)) - 1
    last = knots + DEGREE - 2  # index of the last non-empty interval [t_last, t_last+1)
    # degree 0: indicator of [t_i, t_{i+1}); the right end point belongs to the last non-empty interval
    cols = []
    for i in range(n_int):
        inside = (x >= t[i]) & (x < t[i + 1])
        if i == last:
            inside = inside | (x == t[i + 1])
        cols.append(xp.where(inside, 1.0, 0.0))
    N = xp.stack(cols, axis=-1)
    for k in range(1, DEGREE + 1):
        cols = []
        for i in range(n_int - k):
            d1 = t[i + k] - t[i]
            d2 = t[i + k + 1] - t[i + 1]
            a = xp.where(d1 > 0, (x - t[i]) / xp.where(d1 > 0, d1, 1.0), 0.0) * N[:, i]
            b = xp.where(d2 > 0, (t[i + k + 1] - x) / xp.where(d2 > 0, d2, 1.0), 0.0) * N[:, i + 1]
            cols.append(a + b)
        N = xp.stack(cols, axis=-1)
    return N


def ridge_matrix(B: Any, lam: float) -> Any:
    """(B^T B + lambda I)^-1 B^T, [M, T_z] (Eq. 25)."""
    M = B.shape[-1]
    return jnp.linalg.solve(B.T @ B + lam * jnp.eye(M, dtype=B.dtype), B.T)


def fit(B: Any, tau: Any, lam: float) -> Any:
    """Ridge fit of tau [..., T_z, D] -> theta [..., M, D]."""
    return jnp.einsum("mt,...td->...md", ridge_matrix(B, lam), tau)


def reconstruct(B: Any, theta: Any) -> Any:
    """Eq. 24: theta [..., M, D] -> tau [..., T_z, D]."""
    return jnp.einsum("tm,...md->...td", B, theta)


def cart_to_polar(xy: Any, r_min: float) -> tuple[Any, Any]:
    """[..., T, 2] Cartesian (tau_0, tau_1) -> (phase [..., T] unwrapped along T, log radius [..., T])."""
    phase = jnp.unwrap(jnp.arctan2(xy[..., 1], xy[..., 0]), axis=-1)
    r = jnp.sqrt(jnp.sum(xy**2, axis=-1) + 1e-12)
    return phase, jnp.log(jnp.maximum(r - r_min, EPS_LOG))


def polar_to_cart(phase: Any, logr: Any, r_min: float) -> Any:
    """Inverse of :func:`cart_to_polar` -> [..., T, 2]."""
    r = jnp.exp(logr) + r_min
    return jnp.stack([r * jnp.cos(phase), r * jnp.sin(phase)], axis=-1)


def phase_velocity(phase: Any) -> Any:
    """Finite differences [..., T] -> [..., T] (rad per step); entry 0 copies entry 1."""
    d = phase[..., 1:] - phase[..., :-1]
    return jnp.concatenate([d[..., :1], d], axis=-1)


def integrate_phase(phase_start: Any, dphase: Any) -> Any:
    """phase_t = phase_start + sum_{s=1..t} dphase_s; dphase [..., T] -> [..., T]."""
    inc = jnp.cumsum(dphase[..., 1:], axis=-1)
    return jnp.concatenate([jnp.zeros_like(dphase[..., :1]), inc], axis=-1) + phase_start[..., None]


class SplineParams(NamedTuple):
    """Spline parameters of one latent trajectory (leading batch dims allowed).

    cart [..., M, D_z - 2] (latent units), dphase [..., M] (rad/step), logr [..., M], phase_start [...] (rad).
    """

    cart: Any
    dphase: Any
    logr: Any
    phase_start: Any


def fit_latent_trajectory(B: Any, tau: Any, lam: float, r_min: float) -> SplineParams:
    """Fig. 7 left: latent trajectory tau [..., T_z, D_z] -> spline parameters."""
    phase, logr = cart_to_polar(tau[..., :2], r_min)
    dphase = phase_velocity(phase)
    polar = fit(B, jnp.stack([dphase, logr], axis=-1), lam)
    return SplineParams(fit(B, tau[..., 2:], lam), polar[..., 0], polar[..., 1], phase[..., 0])


def polar_series(B: Any, p: SplineParams) -> tuple[Any, Any]:
    """(dphase [..., T_z], logr [..., T_z]) reconstructed from the spline."""
    return jnp.einsum("tm,...m->...t", B, p.dphase), jnp.einsum("tm,...m->...t", B, p.logr)


def reconstruct_latent_trajectory(B: Any, p: SplineParams, r_min: float) -> Any:
    """Fig. 7 right: spline parameters -> tau_hat [..., T_z, D_z]."""
    dphase, logr = polar_series(B, p)
    phase = integrate_phase(p.phase_start, dphase)
    return jnp.concatenate([polar_to_cart(phase, logr, r_min), reconstruct(B, p.cart)], axis=-1)


def pack(p: SplineParams, dphase_mean: Any, dphase_std: Any, logr_mean: Any, logr_std: Any) -> Any:
    """Planner vector (no batch dims): [cart (M x (D_z-2), row-major), dphase_norm (M), logr_norm (M), phase_start].

    The polar coefficients are z-scored with the dataset statistics (B's rows sum to 1, so normalising the
    coefficients normalises the reconstructed series the same way).
    """
    return jnp.concatenate([
        p.cart.reshape(-1),
        (p.dphase - dphase_mean) / dphase_std,
        (p.logr - logr_mean) / logr_std,
        jnp.reshape(p.phase_start, (1,)),
    ])


def unpack(z: Any, M: int, D: int, dphase_mean: Any, dphase_std: Any, logr_mean: Any, logr_std: Any) -> SplineParams:
    """Inverse of :func:`pack` for z [M * (D - 2) + 2 M + 1]."""
    nc = M * (D - 2)
    cart = z[:nc].reshape(M, D - 2)
    dphase = z[nc : nc + M] * dphase_std + dphase_mean
    logr = z[nc + M : nc + 2 * M] * logr_std + logr_mean
    return SplineParams(cart, dphase, logr, z[nc + 2 * M])


def packed_dim(M: int, D: int) -> int:
    return M * (D - 2) + 2 * M + 1
