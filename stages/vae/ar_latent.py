"""The autoregressive VAE as a :class:`stages.vae.api.LatentModel` (the planner's view).

Parameterisation: z is the concatenation of L = ceil(T / N) latents of D_z values ([L * D_z], N = 20,
D_z = 16), decoded autoregressively from ``start.context`` (the first latent) and from the end of the
previous output (every later one).

What ``decode`` returns (``Decoded``):
  rel      [L * N, 22]   step k is k + 1 control steps after the current step (``start``'s last context
                         row); contact columns are probabilities sigmoid(logit)
  abs      AbsTrajectory of L * N steps, integrated with ``rel_to_abs`` from the current pose
           (start.base_pos[:2], start.base_rpy[2]): step 0 is one step ahead, so every velocity is used
  latents  [L, D_z]      z reshaped
  aux      {"contact_logits": [L * N, 4]}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from stages.robot.constants import CONTROL_DT
from stages.robot.representation import rel_to_abs, rel_to_context
from stages.vae import ar_model
from stages.vae.api import Decoded, StartState


@dataclass(frozen=True, eq=False)
class ArLatentModel:
    params: Any
    norm: ar_model.ArNorm
    cfg: dict
    model_id: str = ""
    path: str = ""
    kind: str = "autoregressive"
    dt: float = CONTROL_DT

    @property
    def latent_dim(self) -> int:
        return int(self.cfg["latent_dim"])

    @property
    def steps_per_latent(self) -> int:
        return int(self.cfg["steps"])

    @property
    def contact_in_context(self) -> bool:
        return bool(self.cfg["contact_in_context"])

    def num_latents(self, horizon_steps: int) -> int:
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps}")
        return math.ceil(horizon_steps / self.steps_per_latent)

    def param_dim(self, horizon_steps: int) -> int:
        return self.num_latents(horizon_steps) * self.latent_dim

    def horizon_steps(self, horizon_steps: int) -> int:
        return self.num_latents(horizon_steps) * self.steps_per_latent

    def decode(self, z: Any, start: StartState, horizon_steps: int) -> Decoded:
        """Pure JAX: z [param_dim(horizon_steps)] -> Decoded over horizon_steps(horizon_steps) steps."""
        L = self.num_latents(horizon_steps)
        zs = jnp.reshape(z, (L, self.latent_dim))
        rel, logits = ar_model.decode_sequence(self.params, self.cfg, self.norm, jnp.asarray(start.context), zs)
        base_pos = jnp.asarray(start.base_pos)
        traj = rel_to_abs(rel, base_pos[:2], jnp.asarray(start.base_rpy)[2], self.dt)
        return Decoded(rel=rel, abs=traj, latents=zs, aux={"contact_logits": logits})

    def encode(self, rel_history: Any, context: Any | None = None) -> Any:
        """Encode a relative trajectory into z [L * D_z] (mean latents, autoregressive context).

        Without ``context``: rel_history [T, 22] holds the 2 context steps first, then L = (T - 2) // N
        windows to encode. With ``context`` [2, 35] (e.g. ``StartState.context``): rel_history is only
        the future, L = T // N. decode(encode(...), start) reconstructs those windows.
        """
        rel_history = jnp.asarray(rel_history)
        if context is None:
            context = rel_to_context(rel_history, self.dt)[: self.cfg["context_steps"]]
            rel_history = rel_history[self.cfg["context_steps"] :]
        L = rel_history.shape[0] // self.steps_per_latent
        if L < 1:
            raise ValueError(f"need at least {self.steps_per_latent} future steps to encode, got {rel_history.shape[0]}")
        mu, _ = ar_model.encode_sequence(self.params, self.cfg, self.norm, jnp.asarray(context), rel_history)
        return mu.reshape(-1)


def from_stored(stored: dict) -> ArLatentModel:
    """Build the model from :func:`stages.vae.store.read_vae` output."""
    norm = ar_model.ArNorm(jnp.asarray(stored["norm"]["mean"]), jnp.asarray(stored["norm"]["std"]))
    return ArLatentModel(
        params=jax.tree.map(jnp.asarray, stored["params"]),
        norm=norm,
        cfg=dict(stored["model_config"]),
        model_id=stored["model_id"],
        path=stored["path"],
    )
