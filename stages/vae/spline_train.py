"""Training of the latent spline VAE (thesis 3.2.3 VAE Architecture and Training, Table A.3).

Each iteration samples a batch of B = 16 slices of l_stepstrain = 100 steps (a random trajectory, then a
random start), encodes the slice with the encoder slid one step at a time (T_z = 100 - N + 1 = 76
latents), fits the mean latent trajectory to the spline representation and reconstructs it, and decodes
both the sampled latents (the VAE path) and the spline-reconstructed latents (the spline path). Per
latent step: reconstruction = mean over the N output steps of the squared error summed over the 18
non-contact columns, contact = the same with the BCE summed over the 4 feet, KL summed over the latent
dimensions. Loss = mean over latent steps and batch of
  recon + a_c contact + a_s (recon_spline + a_c contact_spline) + beta KL.
Adam with a constant learning rate. Randomness: the JAX key fold_in(seed key, iteration), so a resumed
run reproduces an uninterrupted one.

After training, :func:`latent_statistics` encodes the training trajectories and returns the z-score
statistics of phase velocity and log radius the planner normalises with (thesis 3.4).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from stages.config import require
from stages.robot.representation import CONTACT, REL_DIM
from stages.vae import spline_model, splines
from stages.vae.data import TrajectorySet, minmax_stats
from stages.vae.losses import bce_logits, kl_std_normal, reparameterise
from stages.vae.training import TrainResult, TrainState, fit, steady_seconds

CURVE_KEYS = ("iteration", "total", "recon", "contact", "recon_spline", "contact_spline", "kl")
#: The checkpoint key of the step count (iterations done).
STEP_KEY = "iteration"


def default_config() -> dict[str, Any]:
    return {
        "seed": 0,
        "model": spline_model.default_model_config(),
        "data": {"num_trajectories": 0},
        "train": {
            "iterations": 14000,
            "batch_size": 16,
            "slice_steps": 100,
            "lr": 2.5e-4,
            "beta": 0.15,
            "alpha_contact": 0.1,
            "alpha_spline": 1.0,
            "chunk": 50,
        },
        "stats": {"num_trajectories": 0},
        "eval": {"num_trajectories": 20, "horizon_s": 6.0},
        "checkpoint_every_s": 120.0,
    }


def validate(cfg: dict) -> None:
    m, t = cfg["model"], cfg["train"]
    require(m["latent_dim"] >= 3, "model.latent_dim must be >= 3 (2 polar dimensions + at least 1 Cartesian)")
    require(m["steps"] >= 1, "model.steps must be >= 1")
    require(m["r_min"] >= 0 and m["ridge_lambda"] >= 0, "model.r_min and model.ridge_lambda must be >= 0")
    require(0 < m["filter_alpha"] <= 1, f"model.filter_alpha must be in (0, 1], got {m['filter_alpha']}")
    require(m["knots_per_15s"] > 0, "model.knots_per_15s must be > 0")
    require(t["iterations"] >= 1, f"--iterations must be >= 1, got {t['iterations']}")
    require(t["batch_size"] >= 1, f"--batch-size must be >= 1, got {t['batch_size']}")
    require(t["slice_steps"] >= m["steps"] + 1, f"train.slice_steps must be > model.steps ({m['steps']})")
    require(t["lr"] > 0, "train.lr must be > 0")
    require(t["chunk"] >= 1, "train.chunk must be >= 1")
    require(min(t["beta"], t["alpha_contact"], t["alpha_spline"]) >= 0, "loss weights must be >= 0")
    require(cfg["data"]["num_trajectories"] >= 0, "--num-trajectories must be >= 0 (0: all)")


def make_norm(data: TrajectorySet) -> spline_model.MinMaxNorm:
    lo, hi = minmax_stats(data.steps()[:, :REL_DIM])
    return spline_model.MinMaxNorm(jnp.asarray(lo), jnp.asarray(hi))


def train_latent_steps(cfg: dict) -> int:
    return cfg["train"]["slice_steps"] - cfg["model"]["steps"] + 1


def _step_terms(nc: Any, lg: Any, target: Any, norm: spline_model.MinMaxNorm) -> tuple[Any, Any]:
    """Per latent step: (recon, contact) [...], from outputs [..., N, 18/4] and windows [..., N, 22]."""
    recon = jnp.mean(jnp.sum((nc - norm.nc(target)) ** 2, -1), -1)
    contact = jnp.mean(jnp.sum(bce_logits(lg, target[..., CONTACT]), -1), -1)
    return recon, contact


def batch_loss(params: Any, cfg: dict, norm: spline_model.MinMaxNorm, B: Any, rel: Any, key: Any) -> tuple[Any, dict]:
    """rel [B, slice_steps, 22] physical, B the spline basis [T_z, M] -> (loss, unweighted terms)."""
    m, t = cfg["model"], cfg["train"]
    win = spline_model.windows(rel, m["steps"])  # [B, T_z, N, 22]
    mu, logvar = spline_model.encode_windows(params, m, norm, rel)
    z = reparameterise(key, mu, logvar)
    nc, lg = spline_model.decode_latents(params, m, z)
    recon, contact = _step_terms(nc, lg, win, norm)
    p = splines.fit_latent_trajectory(B, mu, m["ridge_lambda"], m["r_min"])
    tau_hat = splines.reconstruct_latent_trajectory(B, p, m["r_min"])
    nc_s, lg_s = spline_model.decode_latents(params, m, tau_hat)
    recon_s, contact_s = _step_terms(nc_s, lg_s, win, norm)
    kl = kl_std_normal(mu, logvar)
    terms = {"recon": recon.mean(), "contact": contact.mean(), "recon_spline": recon_s.mean(),
             "contact_spline": contact_s.mean(), "kl": kl.mean()}
    total = (terms["recon"] + t["alpha_contact"] * terms["contact"]
             + t["alpha_spline"] * (terms["recon_spline"] + t["alpha_contact"] * terms["contact_spline"])
             + t["beta"] * terms["kl"])
    return total, terms


def make_chunk_fn(cfg: dict, norm: spline_model.MinMaxNorm, data: TrajectorySet, optimizer: optax.GradientTransformation) -> Callable:
    """Jitted (params, opt_state, it0, key) -> (params, opt_state, terms [chunk]) for ``train.chunk`` iterations."""
    t = cfg["train"]
    L = t["slice_steps"]
    ok = np.nonzero(data.lengths >= L)[0]
    require(len(ok) > 0, f"no training trajectory has train.slice_steps = {L} steps; lower it or use longer trajectories")
    ok_idx = jnp.asarray(ok, jnp.int32)
    lengths = jnp.asarray(data.lengths, jnp.int32)
    rel_all = jnp.asarray(data.rel)
    T_z = train_latent_steps(cfg)
    Bm = jnp.asarray(splines.basis_matrix(T_z, splines.num_knots(T_z, cfg["model"]["knots_per_15s"]), xp=np), jnp.float32)
    offs = jnp.arange(L)

    def sample(key: Any) -> Any:
        k1, k2 = jax.random.split(key)
        tr = ok_idx[jax.random.randint(k1, (t["batch_size"],), 0, len(ok))]
        st = jax.random.randint(k2, (t["batch_size"],), 0, lengths[tr] - L + 1)
        return rel_all[tr[:, None], st[:, None] + offs[None, :]]

    @jax.jit
    def chunk(params: Any, opt_state: Any, it0: Any, key: Any) -> tuple[Any, Any, Any]:
        def step(carry: Any, it: Any) -> tuple[Any, Any]:
            params, opt_state = carry
            k_data, k_z = jax.random.split(jax.random.fold_in(key, it))
            rel = sample(k_data)
            (loss, terms), grads = jax.value_and_grad(batch_loss, has_aux=True)(params, cfg, norm, Bm, rel, k_z)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), {"total": loss, **terms}

        (params, opt_state), terms = jax.lax.scan(step, (params, opt_state), it0 + jnp.arange(t["chunk"]))
        return params, opt_state, terms

    return chunk


def train(
    cfg: dict,
    data: TrajectorySet,
    *,
    resume: dict | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    checkpoint: Callable[[dict], None] | None = None,
    time_budget_s: float | None = None,
) -> TrainResult:
    """Train (or continue) the spline VAE; ``step`` counts iterations. Iterations run in chunks of
    ``train.chunk`` (the last chunk may run past ``train.iterations`` by less than a chunk; curves record
    the real iteration count). resume / progress / checkpoint / time_budget_s as in
    :func:`stages.vae.ar_train.train`, per chunk."""
    validate(cfg)
    optimizer = optax.adam(cfg["train"]["lr"])
    k_init, k_train = jax.random.split(jax.random.PRNGKey(cfg["seed"]))
    if resume is None:
        state = TrainState.create(spline_model.init_params(cfg["model"], k_init), optimizer, make_norm(data), CURVE_KEYS)
    else:
        state = TrainState.restore(resume, optimizer, spline_model.MinMaxNorm, CURVE_KEYS, STEP_KEY)
    chunk_fn = make_chunk_fn(cfg, state.norm, data, optimizer)
    total_it, chunk = cfg["train"]["iterations"], cfg["train"]["chunk"]

    def one_chunk(st: TrainState) -> tuple[TrainState, dict]:
        params, opt_state, terms = chunk_fn(st.params, st.opt_state, jnp.int32(st.step), k_train)
        terms = {k: float(np.mean(np.asarray(v))) for k, v in terms.items()}
        it = st.step + chunk
        return st.advance(params, opt_state, it, {**terms, "iteration": float(it)}), terms

    state, times = fit(state, total_it, one_chunk, step_key=STEP_KEY, checkpoint_every_s=cfg["checkpoint_every_s"],
                       progress=progress, checkpoint=checkpoint, time_budget_s=time_budget_s)
    stats: dict[str, Any] = {"iterations": state.step}
    sec = steady_seconds(times)
    if sec is not None:
        sec /= chunk
        stats["iteration_s"] = sec
        stats["train_slices_per_s"] = cfg["train"]["batch_size"] / sec
        stats["train_windows_per_s"] = cfg["train"]["batch_size"] * train_latent_steps(cfg) / sec
    return TrainResult(jax.device_get(state.params), state.norm, state.curves, state.step, state.step >= total_it, stats)


def encode_dataset(params: Any, cfg: dict, norm: spline_model.MinMaxNorm, data: TrajectorySet, limit: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Encoder (mu, std) latent trajectories [T_i - N + 1, D_z] of the first ``limit`` (0: all) trajectories."""
    m = cfg["model"] if "model" in cfg else cfg
    n = m["steps"]
    enc = jax.jit(lambda r: spline_model.encode_windows(params, m, norm, r))
    out = []
    count = len(data.names) if not limit else min(limit, len(data.names))
    for i in range(count):
        T = int(data.lengths[i])
        if T < n + 1:
            continue
        mu, logvar = enc(jnp.asarray(data.ctx[i, :, :REL_DIM]))  # padded: drop windows past the end
        k = T - n + 1
        out.append((np.asarray(mu)[:k], np.exp(0.5 * np.asarray(logvar)[:k])))
    return out


def latent_statistics(latents: list[tuple[np.ndarray, np.ndarray]], r_min: float) -> dict[str, float]:
    """z-score statistics of phase velocity (rad/step) and log radius over encoded trajectories."""
    dph, lr = [], []
    for mu, _ in latents:
        phase, logr = splines.cart_to_polar(jnp.asarray(mu[:, :2]), r_min)
        dph.append(np.diff(np.asarray(phase)))
        lr.append(np.asarray(logr))
    dph_a, lr_a = np.concatenate(dph), np.concatenate(lr)
    return {
        "dphase_mean": float(dph_a.mean()), "dphase_std": float(max(dph_a.std(), 1e-6)),
        "logr_mean": float(lr_a.mean()), "logr_std": float(max(lr_a.std(), 1e-6)),
    }
