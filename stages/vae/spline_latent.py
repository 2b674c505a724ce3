"""The latent spline VAE as a :class:`stages.vae.api.LatentModel` (the planner's view, thesis 3.4).

For a requested horizon of T steps the latent trajectory has T_z = T + 1 steps: latent t encodes the
steps (t, ..., t + N - 1) after the current one, latent 0 starts *at the current step*. The knot count
scales with T_z (:func:`stages.vae.splines.num_knots`), M = knots + 2 basis functions.

Parameterisation z [param_dim(T)] = [cart (M x (D_z - 2), row-major), dphase_norm (M), logr_norm (M),
phase_start]: Cartesian spline coefficients of latents 2..D_z-1 (latent units), z-scored spline
coefficients of the phase velocity and log radius (dataset statistics, stored with the model; thesis
3.4), and the phase start value (rad).

What ``decode`` returns (``Decoded``):
  step 0 of the reconstruction is the model's version of the *current* step; it goes to
  aux["start_rel"] [22] / aux["start_abs"] (AbsTrajectory, no time axis) for the spline start-state
  rewards. ``rel`` [T, 22] / ``abs`` (T steps) are steps 1..T, i.e. step k is k + 1 control steps ahead.
  The absolute form integrates all T + 1 relative steps with ``rel_to_abs`` from the pose one step
  *before* the current one, reconstructed from the current pose and ``start.rel``'s velocities, so
  the model's step 0 lands on the current pose exactly when its velocities match ``start.rel``.
  latents [T_z, D_z]: the Cartesian latent trajectory (for the z-in-range reward).
  aux: dphase [T_z] (denormalised phase velocity per latent step, rad/step), dphase_mean, dphase_std
  (the dataset z-score statistics, rad/step), logr [T_z], contact_logits [T, 4], start_rel, start_abs.
Decoding uses the Eq. 27 filter (alpha_filter from the model config) unless the model was built with
``filtered=False`` (:meth:`SplineLatentModel.with_filter`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from stages.robot.constants import CONTROL_DT
from stages.robot.representation import VEL_XY, YAW_RATE, AbsTrajectory, rel_to_abs
from stages.robot.rotations import rot_z2
from stages.vae import spline_model, splines
from stages.vae.api import Decoded, StartState


@dataclass(frozen=True, eq=False)
class SplineLatentModel:
    params: Any
    norm: spline_model.MinMaxNorm
    cfg: dict
    stats: dict  # dphase_mean, dphase_std, logr_mean, logr_std (floats)
    model_id: str = ""
    path: str = ""
    filtered: bool = True
    kind: str = "spline"
    dt: float = CONTROL_DT

    @property
    def latent_dim(self) -> int:
        return int(self.cfg["latent_dim"])

    @property
    def steps_per_latent(self) -> int:
        return int(self.cfg["steps"])

    @property
    def alpha(self) -> float | None:
        return float(self.cfg["filter_alpha"]) if self.filtered else None

    def with_filter(self, filtered: bool) -> SplineLatentModel:
        return dataclasses.replace(self, filtered=filtered)

    def num_basis(self, latent_steps: int) -> int:
        return splines.num_knots(latent_steps, self.cfg["knots_per_15s"], 1.0 / self.dt) + 2

    def basis(self, latent_steps: int) -> Any:
        K = splines.num_knots(latent_steps, self.cfg["knots_per_15s"], 1.0 / self.dt)
        return jnp.asarray(splines.basis_matrix(latent_steps, K, xp=np), jnp.float32)

    def param_dim(self, horizon_steps: int) -> int:
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps}")
        return splines.packed_dim(self.num_basis(horizon_steps + 1), self.latent_dim)

    def horizon_steps(self, horizon_steps: int) -> int:
        return horizon_steps

    def unpack(self, z: Any, latent_steps: int) -> splines.SplineParams:
        s = self.stats
        return splines.unpack(jnp.asarray(z), self.num_basis(latent_steps), self.latent_dim,
                        s["dphase_mean"], s["dphase_std"], s["logr_mean"], s["logr_std"])

    def pack(self, p: splines.SplineParams) -> Any:
        s = self.stats
        return splines.pack(p, s["dphase_mean"], s["dphase_std"], s["logr_mean"], s["logr_std"])

    def latent_trajectory(self, z: Any, latent_steps: int) -> tuple[Any, splines.SplineParams, Any]:
        """z -> (tau [T_z, D_z], spline params, B [T_z, M])."""
        B = self.basis(latent_steps)
        p = self.unpack(z, latent_steps)
        return splines.reconstruct_latent_trajectory(B, p, self.cfg["r_min"]), p, B

    def decode(self, z: Any, start: StartState, horizon_steps: int) -> Decoded:
        """Pure JAX: z [param_dim(T)] -> Decoded over T steps after the current one (see module doc)."""
        T_z = horizon_steps + 1
        tau, p, B = self.latent_trajectory(z, T_z)
        rel, logits = spline_model.decode_trajectory(self.params, self.cfg, self.norm, tau, self.alpha)
        start_rel = jnp.asarray(start.rel)
        yaw_now = jnp.asarray(start.base_rpy)[2]
        xy_now = jnp.asarray(start.base_pos)[:2]
        prev_yaw = yaw_now - self.dt * start_rel[YAW_RATE]
        prev_xy = xy_now - self.dt * rot_z2(yaw_now) @ start_rel[VEL_XY]
        traj = rel_to_abs(rel, prev_xy, prev_yaw, self.dt)
        dphase, logr = splines.polar_series(B, p)
        aux = {
            "dphase": dphase,
            "dphase_mean": jnp.float32(self.stats["dphase_mean"]),
            "dphase_std": jnp.float32(self.stats["dphase_std"]),
            "logr": logr,
            "contact_logits": logits[1:],
            "start_rel": rel[0],
            "start_abs": AbsTrajectory(traj.base_pos[0], traj.base_rpy[0], traj.feet_pos[0], traj.contact[0]),
        }
        tail = AbsTrajectory(traj.base_pos[1:], traj.base_rpy[1:], traj.feet_pos[1:], traj.contact[1:])
        return Decoded(rel=rel[1:], abs=tail, latents=tau, aux=aux)

    def encode_latents(self, rel: Any) -> tuple[Any, Any]:
        """Encoder means and stds of the sliding windows of rel [T, 22] -> [T - N + 1, D_z] each."""
        mu, logvar = spline_model.encode_windows(self.params, self.cfg, self.norm, jnp.asarray(rel))
        return mu, jnp.exp(0.5 * logvar)

    def encode(self, rel_history: Any) -> Any:
        """Encode rel_history [T_h, 22] -> z for a horizon of T_h - N steps (T_z = T_h - N + 1 latents).

        decode(z, start, T_h - N) then reconstructs rel_history[1 : T_h - N + 1] (its aux start_rel is
        rel_history[0]) when ``start`` is the state at rel_history[0].
        """
        mu, _ = self.encode_latents(rel_history)
        T_z = mu.shape[0]
        if T_z < 2:
            raise ValueError(f"need at least {self.steps_per_latent + 1} steps to encode, got {jnp.shape(rel_history)[0]}")
        p = splines.fit_latent_trajectory(self.basis(T_z), mu, self.cfg["ridge_lambda"], self.cfg["r_min"])
        return self.pack(p)


def from_stored(stored: dict) -> SplineLatentModel:
    st = {k: float(np.asarray(stored["stats"][k])) for k in ("dphase_mean", "dphase_std", "logr_mean", "logr_std")}
    norm = spline_model.MinMaxNorm(jnp.asarray(stored["norm"]["lo"]), jnp.asarray(stored["norm"]["hi"]))
    return SplineLatentModel(
        params=jax.tree.map(jnp.asarray, stored["params"]),
        norm=norm,
        cfg=dict(stored["model_config"]),
        stats=st,
        model_id=stored["model_id"],
        path=stored["path"],
    )
