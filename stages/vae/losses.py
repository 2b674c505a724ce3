"""Loss terms shared by both VAEs (thesis Eqs. 14, 15, 22, 23)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp


def kl_std_normal(mu: Any, logvar: Any) -> Any:
    """Eq. 14: KL(N(mu, exp(logvar)) || N(0, I)), summed over the last axis."""
    return -0.5 * jnp.sum(1.0 + logvar - jnp.exp(logvar) - mu**2, axis=-1)


def bce_logits(logits: Any, target: Any) -> Any:
    """Eq. 22 per element: binary cross entropy of sigmoid(logits) against target in [0, 1] (stable form)."""
    return jnp.maximum(logits, 0.0) - logits * target + jnp.log1p(jnp.exp(-jnp.abs(logits)))


def reparameterise(key: Any, mu: Any, logvar: Any) -> Any:
    return mu + jnp.exp(0.5 * logvar) * jax.random.normal(key, mu.shape, mu.dtype)
