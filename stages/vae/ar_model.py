"""Autoregressive conditional motion VAE (thesis 3.2.2, Fig. A.1): networks and pure decode/encode.

One latent z [16] encodes the next N = 20 steps of the relative representation ``o`` given a context of
l_ctx = 2 steps in context form (``o`` + base z velocity + relative feet velocities, [2, 35]; the
``contact_in_context=False`` variant drops the 4 contact columns, [2, 31]).

Networks (all ELU):
  encoder  [ctx_norm (flat), o_norm (flat, 20 x 22)] -> 1024-256-128-64 -> (mu, log var) [16 each]
  decoder  hidden 64-128-256-1024-1024; the context is concatenated to the input of every hidden layer
           but the last, z to every hidden layer and to the output layer; output [20, 22]:
           18 non-contact values as a *delta* to the last context step (z-scored units) and 4 contact
           logits.

Normalisation (:class:`ArNorm`): z-score of the 35 context columns over the training steps; the 18
non-contact ``o`` columns use the same statistics (so the delta is added in normalised units), contact
stays a probability (targets 0/1, decoder logits).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from stages.robot.representation import CONTACT, CTX_DIM, NON_CONTACT, REL_DIM, rel_to_context

NC = NON_CONTACT.stop  # 18 non-contact columns
NUM_CONTACT = 4


def default_model_config() -> dict[str, Any]:
    return {
        "latent_dim": 16,
        "steps": 20,
        "context_steps": 2,
        "contact_in_context": True,
        "encoder_hidden": [1024, 256, 128, 64],
        "decoder_hidden": [64, 128, 256, 1024, 1024],
    }


def context_columns(contact_in_context: bool) -> np.ndarray:
    """Indices of the 35 context-form columns the network sees (31 without contact)."""
    cols = np.arange(CTX_DIM)
    if contact_in_context:
        return cols
    return np.setdiff1d(cols, np.arange(REL_DIM)[CONTACT])


@struct.dataclass
class ArNorm:
    """z-score statistics of the context form: mean, std [35] (physical units)."""

    mean: Any
    std: Any

    def ctx(self, c: Any) -> Any:
        return (c - self.mean) / self.std

    def rel_nc(self, o: Any) -> Any:
        """[..., 22] -> normalised non-contact [..., 18]."""
        return (o[..., :NC] - self.mean[:NC]) / self.std[:NC]

    def rel_nc_inv(self, x: Any) -> Any:
        return x * self.std[:NC] + self.mean[:NC]

    def rel_in(self, o: Any) -> Any:
        """Encoder input form of o [..., 22]: all 22 columns z-scored."""
        return (o - self.mean[:REL_DIM]) / self.std[:REL_DIM]


class ArEncoder(nn.Module):
    hidden: Sequence[int]
    latent_dim: int

    @nn.compact
    def __call__(self, ctx: Any, o: Any) -> tuple[Any, Any]:
        """ctx [..., l_ctx, C] and o [..., N, 22] (both normalised) -> mu, logvar [..., D_z]."""
        h = jnp.concatenate([ctx.reshape(ctx.shape[:-2] + (-1,)), o.reshape(o.shape[:-2] + (-1,))], -1)
        for w in self.hidden:
            h = nn.elu(nn.Dense(w)(h))
        out = nn.Dense(2 * self.latent_dim)(h)
        return out[..., : self.latent_dim], out[..., self.latent_dim :]


class ArDecoder(nn.Module):
    hidden: Sequence[int]
    steps: int

    @nn.compact
    def __call__(self, ctx: Any, z: Any) -> tuple[Any, Any]:
        """ctx [..., l_ctx, C] normalised, z [..., D_z] -> (non-contact delta [..., N, 18], logits [..., N, 4])."""
        c = ctx.reshape(ctx.shape[:-2] + (-1,))
        h = None
        for i, w in enumerate(self.hidden):
            parts = [] if h is None else [h]
            if i < len(self.hidden) - 1:
                parts.append(c)
            parts.append(z)
            h = nn.elu(nn.Dense(w)(jnp.concatenate(parts, -1)))
        out = nn.Dense(self.steps * REL_DIM)(jnp.concatenate([h, z], -1))
        out = out.reshape(out.shape[:-1] + (self.steps, REL_DIM))
        return out[..., :NC], out[..., NC:]


class ArVAE(nn.Module):
    """Both networks under one parameter tree: params = {"encoder": ..., "decoder": ...}."""

    cfg: dict

    def setup(self) -> None:
        self.encoder = ArEncoder(tuple(self.cfg["encoder_hidden"]), self.cfg["latent_dim"])
        self.decoder = ArDecoder(tuple(self.cfg["decoder_hidden"]), self.cfg["steps"])

    def __call__(self, ctx: Any, o: Any, z: Any) -> Any:  # used only for init
        return self.encoder(ctx, o), self.decoder(ctx, z)

    def encode(self, ctx: Any, o: Any) -> tuple[Any, Any]:
        return self.encoder(ctx, o)

    def decode(self, ctx: Any, z: Any) -> tuple[Any, Any]:
        return self.decoder(ctx, z)


def context_dim(cfg: dict) -> int:
    return len(context_columns(cfg["contact_in_context"]))


def init_params(cfg: dict, key: Any) -> Any:
    n, l_ctx = cfg["steps"], cfg["context_steps"]
    model = ArVAE(cfg)
    ctx = jnp.zeros((1, l_ctx, context_dim(cfg)))
    o = jnp.zeros((1, n, REL_DIM))
    z = jnp.zeros((1, cfg["latent_dim"]))
    return model.init(key, ctx, o, z)["params"]


# ----------------------------------------------------------------------------------------------
# Pure functions of (params, norm, cfg) used by training, inference and evaluation
# ----------------------------------------------------------------------------------------------


def net_context(cfg: dict, norm: ArNorm, ctx_phys: Any) -> Any:
    """Physical context form [..., l_ctx, 35] -> network input [..., l_ctx, C] (normalised, columns kept)."""
    cols = context_columns(cfg["contact_in_context"])
    return norm.ctx(ctx_phys)[..., cols]


def decode_step(params: Any, cfg: dict, norm: ArNorm, ctx_phys: Any, z: Any) -> tuple[Any, Any, Any]:
    """Decode one latent.

    ctx_phys [..., l_ctx, 35] physical context; z [..., D_z].
    Returns (rel [..., N, 22] physical with contact probabilities, contact logits [..., N, 4],
    next context [..., l_ctx, 35] physical = the end of this output in context form).
    """
    ctx_in = net_context(cfg, norm, ctx_phys)
    delta, logits = ArVAE(cfg).apply({"params": params}, ctx_in, z, method=ArVAE.decode)
    last = norm.ctx(ctx_phys)[..., -1:, :NC]
    nc = norm.rel_nc_inv(last + delta)
    rel = jnp.concatenate([nc, jax.nn.sigmoid(logits)], -1)
    nxt = rel_to_context(rel)[..., -cfg["context_steps"] :, :]
    return rel, logits, nxt


def encode_step(params: Any, cfg: dict, norm: ArNorm, ctx_phys: Any, o_phys: Any) -> tuple[Any, Any]:
    """ctx_phys [..., l_ctx, 35], o_phys [..., N, 22] -> (mu, logvar) [..., D_z]."""
    ctx_in = net_context(cfg, norm, ctx_phys)
    return ArVAE(cfg).apply({"params": params}, ctx_in, norm.rel_in(o_phys), method=ArVAE.encode)


def decode_sequence(params: Any, cfg: dict, norm: ArNorm, ctx_phys: Any, zs: Any) -> tuple[Any, Any]:
    """Autoregressive decode of zs [L, D_z] from ctx_phys [l_ctx, 35] -> (rel [L*N, 22], logits [L*N, 4]).

    Each latent after the first is decoded from the end of the previous output (thesis 3.2.2, Inference).
    """

    def body(ctx: Any, z: Any) -> tuple[Any, tuple[Any, Any]]:
        rel, logits, nxt = decode_step(params, cfg, norm, ctx, z)
        return nxt, (rel, logits)

    _, (rel, logits) = jax.lax.scan(body, ctx_phys, zs)
    L, N = rel.shape[0], rel.shape[1]
    return rel.reshape(L * N, REL_DIM), logits.reshape(L * N, NUM_CONTACT)


def encode_sequence(params: Any, cfg: dict, norm: ArNorm, ctx_phys: Any, rel_future: Any) -> tuple[Any, Any]:
    """Encode rel_future [L*N, 22] after ctx_phys [l_ctx, 35] into mean latents [L, D_z], autoregressively.

    The first window is encoded with the given context, every later one with the context made from the
    decoded end of the previous window (as in the thesis' Fig. 12 reconstruction). Returns (mu [L, D_z],
    decoded rel [L*N, 22]).
    """
    N = cfg["steps"]
    L = rel_future.shape[0] // N
    windows = rel_future[: L * N].reshape(L, N, REL_DIM)

    def body(ctx: Any, o: Any) -> tuple[Any, tuple[Any, Any]]:
        mu, _ = encode_step(params, cfg, norm, ctx, o)
        rel, _, nxt = decode_step(params, cfg, norm, ctx, mu)
        return nxt, (mu, rel)

    _, (mu, rel) = jax.lax.scan(body, ctx_phys, windows)
    return mu, rel.reshape(L * N, REL_DIM)
