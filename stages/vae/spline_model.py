"""Latent spline VAE (thesis 3.2.3, Fig. A.2): networks, sliding encoding and filtered decoding.

One latent z_t [10] encodes the N = 25 steps (t, ..., t + N - 1) of the relative representation ``o``;
sliding one step at a time over a trajectory of T steps gives the latent trajectory tau_z [T - N + 1, 10].

Networks:
  encoder          o_norm (flat, 25 x 22) -> 256-256-64-32 (ReLU) -> (mu, log var) [10 each]
  decoder          z -> 32-64-256-256 (ELU) -> 25 x 18 non-contact values (min-max units, [-1, 1])
  contact decoder  z -> 32-64-256-256 (ELU) -> 25 x 4 contact logits

Normalisation (:class:`MinMaxNorm`): min-max of the 22 ``o`` columns over the training steps to [-1, 1]
(encoder input: all 22; decoder targets: the 18 non-contact columns, contact stays 0/1).

Decoding a latent trajectory [T_z, 10] gives overlapping outputs [T_z, N, .]; :func:`combine` turns them
into one trajectory [T_z, 22] either from the first step of each output (``alpha=None``) or with the
exponential filter of Eq. 27 (weights (1 - alpha)^i over the i-th step of the output of z_{t-i},
renormalised over the i <= t that exist at the start).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from stages.robot.representation import NON_CONTACT, REL_DIM

NC = NON_CONTACT.stop
NUM_CONTACT = 4


def default_model_config() -> dict[str, Any]:
    return {
        "latent_dim": 10,
        "steps": 25,
        "encoder_hidden": [256, 256, 64, 32],
        "decoder_hidden": [32, 64, 256, 256],
        "knots_per_15s": 20.0,
        "r_min": 0.01,
        "ridge_lambda": 0.01,
        "filter_alpha": 0.05,
    }


@struct.dataclass
class MinMaxNorm:
    lo: Any  # [22]
    hi: Any  # [22]

    def rel_in(self, o: Any) -> Any:
        return 2.0 * (o - self.lo) / (self.hi - self.lo) - 1.0

    def nc(self, o: Any) -> Any:
        return 2.0 * (o[..., :NC] - self.lo[:NC]) / (self.hi[:NC] - self.lo[:NC]) - 1.0

    def nc_inv(self, x: Any) -> Any:
        return (x + 1.0) * 0.5 * (self.hi[:NC] - self.lo[:NC]) + self.lo[:NC]


class _MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    act: str

    @nn.compact
    def __call__(self, x: Any) -> Any:
        f = nn.relu if self.act == "relu" else nn.elu
        for w in self.hidden:
            x = f(nn.Dense(w)(x))
        return nn.Dense(self.out)(x)


class SplineVAE(nn.Module):
    cfg: dict

    def setup(self) -> None:
        c = self.cfg
        self.encoder = _MLP(tuple(c["encoder_hidden"]), 2 * c["latent_dim"], "relu")
        self.decoder = _MLP(tuple(c["decoder_hidden"]), c["steps"] * NC, "elu")
        self.contact_decoder = _MLP(tuple(c["decoder_hidden"]), c["steps"] * NUM_CONTACT, "elu")

    def __call__(self, o: Any, z: Any) -> Any:  # init only
        return self.encode(o), self.decode(z)

    def encode(self, o: Any) -> tuple[Any, Any]:
        """o [..., N, 22] normalised -> mu, logvar [..., D_z]."""
        out = self.encoder(o.reshape(o.shape[:-2] + (-1,)))
        d = self.cfg["latent_dim"]
        return out[..., :d], out[..., d:]

    def decode(self, z: Any) -> tuple[Any, Any]:
        """z [..., D_z] -> (non-contact [..., N, 18] normalised, contact logits [..., N, 4])."""
        n = self.cfg["steps"]
        nc = self.decoder(z).reshape(z.shape[:-1] + (n, NC))
        lg = self.contact_decoder(z).reshape(z.shape[:-1] + (n, NUM_CONTACT))
        return nc, lg


def init_params(cfg: dict, key: Any) -> Any:
    o = jnp.zeros((1, cfg["steps"], REL_DIM))
    z = jnp.zeros((1, cfg["latent_dim"]))
    return SplineVAE(cfg).init(key, o, z)["params"]


def windows(rel: Any, n: int) -> Any:
    """rel [..., T, D] -> sliding windows [..., T - n + 1, n, D]."""
    T = rel.shape[-2]
    idx = np.arange(T - n + 1)[:, None] + np.arange(n)[None, :]
    return rel[..., idx, :]


def encode_windows(params: Any, cfg: dict, norm: MinMaxNorm, rel: Any) -> tuple[Any, Any]:
    """rel [..., T, 22] physical -> (mu, logvar) [..., T - N + 1, D_z]."""
    w = norm.rel_in(windows(rel, cfg["steps"]))
    return SplineVAE(cfg).apply({"params": params}, w, method=SplineVAE.encode)


def decode_latents(params: Any, cfg: dict, z: Any) -> tuple[Any, Any]:
    """z [..., D_z] -> (non-contact normalised [..., N, 18], contact logits [..., N, 4])."""
    return SplineVAE(cfg).apply({"params": params}, z, method=SplineVAE.decode)


def filter_weights(n: int, alpha: float | None) -> np.ndarray:
    """Unnormalised Eq. 27 weights (1 - alpha)^i, i = 0..n-1 (alpha None: first step only)."""
    if alpha is None:
        w = np.zeros(n)
        w[0] = 1.0
        return w
    return (1.0 - alpha) ** np.arange(n)


def overlap_average(out: Any, alpha: float | None) -> Any:
    """Eq. 27 over overlapping outputs out [..., T_z, N, C] -> [..., T_z, C].

    Step t averages out[t - i, i] for i = 0..min(t, N-1) with weights (1 - alpha)^i, normalised to sum 1
    (a_norm of Eq. 27 where all N terms exist).
    """
    Tz, n = out.shape[-3], out.shape[-2]
    w = filter_weights(n, alpha)
    t = np.arange(Tz)[:, None]
    i = np.arange(n)[None, :]
    src = t - i
    valid = src >= 0
    wt = np.where(valid, w[None, :], 0.0)
    wt = wt / wt.sum(-1, keepdims=True)  # [T_z, N]
    gathered = out[..., np.clip(src, 0, None), i, :]  # [..., T_z, N, C]
    return jnp.einsum("tn,...tnc->...tc", jnp.asarray(wt, out.dtype), gathered)


def combine(norm: MinMaxNorm, nc: Any, logits: Any, alpha: float | None) -> tuple[Any, Any]:
    """Overlapping decoder outputs -> (rel [..., T_z, 22] physical, contact probabilities filtered,
    combined logits [..., T_z, 4] (log-odds of the combined probabilities))."""
    x = overlap_average(nc, alpha)
    p = overlap_average(jax.nn.sigmoid(logits), alpha)
    p = jnp.clip(p, 1e-6, 1 - 1e-6)
    rel = jnp.concatenate([norm.nc_inv(x), p], axis=-1)
    return rel, jnp.log(p) - jnp.log1p(-p)


def decode_trajectory(params: Any, cfg: dict, norm: MinMaxNorm, tau: Any, alpha: float | None) -> tuple[Any, Any]:
    """Latent trajectory tau [..., T_z, D_z] -> (rel [..., T_z, 22], contact logits [..., T_z, 4])."""
    nc, lg = decode_latents(params, cfg, tau)
    return combine(norm, nc, lg, alpha)
