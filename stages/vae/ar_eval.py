"""Evaluation of an autoregressive VAE (the issue's "Must show" numbers, thesis 4.1.1, Figs. 12-13).

* Held-out reconstruction over ``eval.horizon_s`` (6 s = 15 latents): for each held-out trajectory, the
  current step c is drawn from the seed (c >= 2); the 2 context steps are the true ones, the following
  windows are encoded (mean latents) and decoded autoregressively (each context from the end of the
  previous output), through the planner API (encode / decode). RMSE in physical units, contact
  accuracy, and absolute drift of position and yaw at the end.
* Prior rollouts: z ~ N(0, I) decoded from held-out start states; the share of in-contact foot-steps
  whose foot moves more than 1 cm, for the trained model, for an untrained one (fresh initial
  parameters, same normaliser) and for the held-out data itself (reference).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from stages.vae import ar_model
from stages.vae.ar_latent import ArLatentModel
from stages.vae.data import TrajectorySet
from stages.vae.evaluation import index_start, local_abs, slice_abs, stack_starts, start_at, to_numpy
from stages.vae.metrics import drift, foot_slip_share, rel_errors


def _held_out(model: ArLatentModel, data: TrajectorySet, H: int, count: int, seed: int) -> list[tuple[int, int]]:
    """(trajectory index, current step) pairs with room for 2 history steps + H future steps."""
    rng = np.random.default_rng([seed, 4])
    out = []
    for i in range(len(data.names)):
        T = int(data.lengths[i])
        hi = T - 1 - H
        if hi < 2:
            continue
        out.append((i, int(rng.integers(2, hi + 1))))
        if len(out) >= count:
            break
    return out


def evaluate(model: ArLatentModel, data: TrajectorySet, cfg: dict) -> tuple[dict, dict]:
    """-> (metrics, plot data). ``data`` is the held-out set; cfg the resolved training config."""
    ev, dt = cfg["eval"], model.dt
    H = model.horizon_steps(max(1, int(round(ev["horizon_s"] / dt))))
    picks = _held_out(model, data, H, ev["num_trajectories"], cfg["seed"])
    if not picks:
        return {"heldout": {"trajectories": 0, "note": f"no held-out trajectory has {H + 3} steps"}}, {}
    starts, futures, truths = [], [], []
    for i, c in picks:
        rel = data.rel[i, : data.lengths[i]]
        a = local_abs(rel, dt)
        starts.append(start_at(a, c, dt))
        futures.append(rel[c + 1 : c + 1 + H])
        truths.append(slice_abs(a, c + 1, c + 1 + H))
    S = stack_starts(starts)
    fut = np.stack(futures).astype(np.float32)

    @jax.jit
    def recon(fut: Any, st: Any) -> Any:
        def one(f: Any, s: Any) -> Any:
            z = model.encode(f, context=s.context)
            return model.decode(z, s, H)

        return jax.vmap(one)(fut, st)

    dec = to_numpy(recon(jnp.asarray(fut), S))
    true_pos = np.stack([t.base_pos for t in truths])
    true_yaw = np.stack([t.base_rpy[:, 2] for t in truths])
    metrics: dict[str, Any] = {
        "heldout": {
            "trajectories": len(picks),
            "horizon_s": H * dt,
            "rmse": rel_errors(dec.rel, fut),
            "drift": drift(dec.abs.base_pos, true_pos, dec.abs.base_rpy[..., 2], true_yaw),
        }
    }
    # prior rollouts: trained vs untrained vs data
    n_roll = int(ev["slip_rollouts"])
    key = jax.random.PRNGKey(cfg["seed"] + 7)
    zs = jax.random.normal(key, (n_roll, model.param_dim(H)))
    which = np.arange(n_roll) % len(picks)
    S_roll = jax.tree.map(lambda x: jnp.asarray(x[which]), S)

    def rollouts(m: ArLatentModel) -> Any:
        return to_numpy(jax.jit(jax.vmap(lambda z, s: m.decode(z, s, H)))(zs, S_roll))

    untrained = ArLatentModel(ar_model.init_params(model.cfg, jax.random.PRNGKey(cfg["seed"] + 1000)), model.norm, model.cfg)
    thr = ev["slip_threshold_m"]
    prior = rollouts(model)
    prior_u = rollouts(untrained)
    metrics["prior_foot_slip"] = {
        "threshold_m": thr,
        "rollouts": n_roll,
        "trained": foot_slip_share(prior.abs.feet_pos, prior.rel[..., 18:22], thr),
        "untrained": foot_slip_share(prior_u.abs.feet_pos, prior_u.rel[..., 18:22], thr),
        "dataset": foot_slip_share(np.stack([t.feet_pos for t in truths]), np.stack([t.contact for t in truths]), thr),
    }
    first = index_start(S, 0)
    n_fig = max(1, int(ev["prior_rollouts"]))
    z_fig = jax.random.normal(jax.random.PRNGKey(cfg["seed"] + 8), (n_fig, model.param_dim(H)))
    fig = to_numpy(jax.jit(jax.vmap(lambda z: model.decode(z, first, H)))(z_fig))
    plot = {
        "dt": dt,
        "recon_true_rel": fut[0],
        "recon_pred_rel": dec.rel[0],
        "recon_true_abs": truths[0],
        "recon_pred_abs": index_start(dec.abs, 0),
        "prior_abs": fig.abs,
        "prior_start": to_numpy(first),
        "norm_mean": np.asarray(model.norm.mean),
        "norm_std": np.asarray(model.norm.std),
    }
    return metrics, plot

