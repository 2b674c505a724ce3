"""Training of the autoregressive VAE (thesis 3.2.2 Training, Table A.2): scheduled sampling over
M_rollouts sub-slices, loss Eq. 23, Adam with a linearly decreasing learning rate.

One training sample is a time slice of l_ctx + N * M steps (2 + 20 * 8 = 162) starting at a random step
s >= 1 of a trajectory; sub-slice m is steps [s + N m, s + N m + l_ctx + N): its first l_ctx steps are the
true context, the rest the target. Sub-slices are processed in sequence; for m >= 1 the context is,
with probability p_autoreg, the end of the previous decoder output instead (gradients are stopped
through that context). One Adam update per batch on the mean loss over batch elements and sub-slices.
p_autoreg per epoch follows the 3-phase schedule [0 | linear 0 -> 1 | 1] with fractions [15, 25, 60] %.

An epoch is one pass over all valid slice starts of the training trajectories (floor(P / B) batches,
at least one; with fewer starts than a batch they repeat). Randomness: numpy Generator seeded with
(seed, epoch) for the slice order, JAX key fold_in(seed key, epoch) for sampling; so a resumed run
reproduces an uninterrupted one exactly.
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
from stages.vae import ar_model
from stages.vae.data import TrajectorySet, zscore_stats
from stages.vae.losses import bce_logits, kl_std_normal, reparameterise
from stages.vae.training import TrainResult, TrainState, fit, steady_seconds

CURVE_KEYS = ("total", "recon", "contact", "kl", "p_autoreg", "lr")
#: The checkpoint key of the step count (epochs done).
STEP_KEY = "epoch"


def default_config() -> dict[str, Any]:
    return {
        "seed": 0,
        "model": ar_model.default_model_config(),
        "data": {"num_trajectories": 100},
        "train": {
            "epochs": 400,
            "batch_size": 1024,
            "rollouts": 8,
            "lr_start": 1e-4,
            "lr_end": 1e-7,
            "beta": 0.015,
            "alpha_contact": 0.05,
            "schedule": [0.15, 0.25, 0.6],
        },
        "eval": {
            "num_trajectories": 20,
            "horizon_s": 6.0,
            "prior_rollouts": 75,
            "slip_rollouts": 256,
            "slip_threshold_m": 0.01,
        },
        "checkpoint_every_s": 120.0,
    }


def validate(cfg: dict) -> None:
    m, t = cfg["model"], cfg["train"]
    require(m["latent_dim"] >= 1 and m["steps"] >= 2, "model.latent_dim must be >= 1 and model.steps >= 2")
    require(m["context_steps"] == 2, "model.context_steps must be 2 (the planner's StartState holds 2 steps)")
    require(all(w >= 1 for w in m["encoder_hidden"]) and len(m["encoder_hidden"]) >= 1, "model.encoder_hidden must be positive widths")
    require(all(w >= 1 for w in m["decoder_hidden"]) and len(m["decoder_hidden"]) >= 2, "model.decoder_hidden needs >= 2 positive widths")
    require(t["epochs"] >= 1, f"--epochs must be >= 1, got {t['epochs']}")
    require(t["batch_size"] >= 1, f"--batch-size must be >= 1, got {t['batch_size']}")
    require(t["rollouts"] >= 1, f"train.rollouts must be >= 1, got {t['rollouts']}")
    require(t["lr_start"] > 0 and t["lr_end"] > 0, "train.lr_start and train.lr_end must be > 0")
    require(t["beta"] >= 0 and t["alpha_contact"] >= 0, "train.beta and train.alpha_contact must be >= 0")
    s = t["schedule"]
    require(len(s) == 3 and all(x >= 0 for x in s) and abs(sum(s) - 1.0) < 1e-6,
            f"train.schedule must be 3 non-negative fractions summing to 1, got {s}")
    require(cfg["data"]["num_trajectories"] >= 0, "--num-trajectories must be >= 0 (0: all)")


def slice_length(cfg: dict) -> int:
    return cfg["model"]["context_steps"] + cfg["model"]["steps"] * cfg["train"]["rollouts"]


def p_autoreg(cfg: dict, epoch: int) -> float:
    """Scheduled-sampling probability for ``epoch`` (0-based)."""
    f0, f1, _ = cfg["train"]["schedule"]
    x = epoch / cfg["train"]["epochs"]
    if x < f0:
        return 0.0
    if f1 <= 0 or x >= f0 + f1:
        return 1.0
    return float((x - f0) / f1)


def valid_starts(data: TrajectorySet, length: int) -> np.ndarray:
    """All (trajectory, start) pairs [P, 2] with start >= 1 and start + length <= T."""
    pairs = [(i, s) for i in range(len(data.names)) for s in range(1, int(data.lengths[i]) - length + 1)]
    return np.asarray(pairs, np.int32).reshape(-1, 2)


def make_norm(data: TrajectorySet) -> ar_model.ArNorm:
    mean, std = zscore_stats(data.steps())
    return ar_model.ArNorm(jnp.asarray(mean), jnp.asarray(std))


def make_optimizer(cfg: dict, steps_per_epoch: int) -> optax.GradientTransformation:
    t = cfg["train"]
    total = max(1, t["epochs"] * steps_per_epoch)
    return optax.adam(optax.linear_schedule(t["lr_start"], t["lr_end"], total))


def rollout_loss(params: Any, cfg: dict, norm: ar_model.ArNorm, seg: Any, use_ar: Any, key: Any) -> tuple[Any, dict]:
    """Eq. 23 over the M sub-slices of a batch of slices.

    seg: [B, M, l_ctx + N, 35] physical context form of each sub-slice; use_ar: [B, M] bool.
    Returns (mean loss, {recon, contact, kl}: unweighted means).
    """
    t = cfg["train"]
    l_ctx = cfg["model"]["context_steps"]
    ctx_true = jnp.swapaxes(seg[:, :, :l_ctx], 0, 1)
    tgt = jnp.swapaxes(seg[:, :, l_ctx:, :REL_DIM], 0, 1)
    ar = jnp.swapaxes(use_ar, 0, 1)
    keys = jax.random.split(key, ctx_true.shape[0])

    def body(prev_ctx: Any, xs: Any) -> tuple[Any, Any]:
        c_true, o, a, k = xs
        ctx = jnp.where(a[:, None, None], jax.lax.stop_gradient(prev_ctx), c_true)
        mu, logvar = ar_model.encode_step(params, cfg["model"], norm, ctx, o)
        z = reparameterise(k, mu, logvar)
        rel, logits, nxt = ar_model.decode_step(params, cfg["model"], norm, ctx, z)
        recon = jnp.mean((norm.rel_nc(rel) - norm.rel_nc(o)) ** 2)
        contact = jnp.mean(bce_logits(logits, o[..., CONTACT]))
        kl = jnp.mean(kl_std_normal(mu, logvar))
        return nxt, (recon, contact, kl)

    _, (recon, contact, kl) = jax.lax.scan(body, ctx_true[0], (ctx_true, tgt, ar, keys))
    recon, contact, kl = recon.mean(), contact.mean(), kl.mean()
    total = recon + t["alpha_contact"] * contact + t["beta"] * kl
    return total, {"recon": recon, "contact": contact, "kl": kl}


def gather_segments(ctx_all: Any, idx: Any, cfg: dict) -> Any:
    """ctx_all [num_traj, T_max, 35], idx [B, 2] (traj, start) -> [B, M, l_ctx + N, 35]."""
    l_ctx, n, m = cfg["model"]["context_steps"], cfg["model"]["steps"], cfg["train"]["rollouts"]
    offs = (n * np.arange(m)[:, None] + np.arange(l_ctx + n)[None, :]).astype(np.int32)  # [M, l_ctx+N]

    def one(i: Any) -> Any:
        return ctx_all[i[0]][i[1] + offs]

    return jax.vmap(one)(idx)


def make_epoch_fn(cfg: dict, norm: ar_model.ArNorm, ctx_all: Any, optimizer: optax.GradientTransformation) -> Callable:
    """Jitted (params, opt_state, idx [nb, B, 2], p, key) -> (params, opt_state, per-batch terms [nb])."""
    rollouts = cfg["train"]["rollouts"]

    @jax.jit
    def epoch(params: Any, opt_state: Any, idx: Any, p: Any, key: Any) -> tuple[Any, Any, Any]:
        def step(carry: Any, xs: Any) -> tuple[Any, Any]:
            params, opt_state = carry
            idx_b, k = xs
            k_ar, k_z = jax.random.split(k)
            seg = gather_segments(ctx_all, idx_b, cfg)
            use_ar = jax.random.bernoulli(k_ar, p, (idx_b.shape[0], rollouts)).at[:, 0].set(False)
            (loss, terms), grads = jax.value_and_grad(rollout_loss, has_aux=True)(params, cfg, norm, seg, use_ar, k_z)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), {"total": loss, **terms}

        keys = jax.random.split(key, idx.shape[0])
        (params, opt_state), terms = jax.lax.scan(step, (params, opt_state), (idx, keys))
        return params, opt_state, terms

    return epoch


def train(
    cfg: dict,
    data: TrajectorySet,
    *,
    resume: dict | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    checkpoint: Callable[[dict], None] | None = None,
    time_budget_s: float | None = None,
) -> TrainResult:
    """Train (or continue training) the autoregressive VAE on ``data``; ``step`` counts epochs.

    resume: a state dict from a previous ``checkpoint`` call (params, opt_state leaves, epoch, curves, norm).
    progress(epoch_done, epochs, last_terms) after each epoch; checkpoint(state) every
    ``cfg['checkpoint_every_s']`` seconds, when the time budget runs out, and at the end.
    """
    validate(cfg)
    length = slice_length(cfg)
    pairs = valid_starts(data, length)
    require(len(pairs) > 0, f"no training trajectory has the {length + 1} steps a training slice needs "
            f"(context {cfg['model']['context_steps']} + {cfg['train']['rollouts']} x {cfg['model']['steps']}); "
            "lower train.rollouts or use longer trajectories")
    B = cfg["train"]["batch_size"]
    nb = max(1, len(pairs) // B)
    epochs = cfg["train"]["epochs"]
    optimizer = make_optimizer(cfg, nb)
    k_init, k_train = jax.random.split(jax.random.PRNGKey(cfg["seed"]))
    if resume is None:
        state = TrainState.create(ar_model.init_params(cfg["model"], k_init), optimizer, make_norm(data), CURVE_KEYS)
    else:
        state = TrainState.restore(resume, optimizer, ar_model.ArNorm, CURVE_KEYS, STEP_KEY)
    epoch_fn = make_epoch_fn(cfg, state.norm, jnp.asarray(data.ctx), optimizer)
    lr_fn = optax.linear_schedule(cfg["train"]["lr_start"], cfg["train"]["lr_end"], max(1, epochs * nb))

    def one_epoch(st: TrainState) -> tuple[TrainState, dict]:
        ep = st.step
        rng = np.random.default_rng([cfg["seed"], ep])
        order = rng.permutation(len(pairs))
        while len(order) < nb * B:
            order = np.concatenate([order, rng.permutation(len(pairs))])
        idx = jnp.asarray(pairs[order[: nb * B]].reshape(nb, B, 2))
        p = p_autoreg(cfg, ep)
        params, opt_state, terms = epoch_fn(st.params, st.opt_state, idx, jnp.float32(p), jax.random.fold_in(k_train, ep))
        terms = {k: float(np.mean(np.asarray(v))) for k, v in terms.items()}
        values = {**terms, "p_autoreg": p, "lr": float(lr_fn(ep * nb))}
        return st.advance(params, opt_state, ep + 1, values), {**terms, "p_autoreg": p}

    state, times = fit(state, epochs, one_epoch, step_key=STEP_KEY, checkpoint_every_s=cfg["checkpoint_every_s"],
                       progress=progress, checkpoint=checkpoint, time_budget_s=time_budget_s)
    stats: dict[str, Any] = {"batches_per_epoch": nb, "slice_starts": int(len(pairs)), "updates": state.step * nb}
    sec = steady_seconds(times)
    if sec is not None:
        stats["epoch_s"] = sec
        stats["train_slices_per_s"] = nb * B / sec
        stats["train_windows_per_s"] = nb * B * cfg["train"]["rollouts"] / sec
    return TrainResult(jax.device_get(state.params), state.norm, state.curves, state.step, state.step >= epochs, stats)
