"""Evaluation of a latent spline VAE (the issue's "Must show" numbers, thesis 4.1.2, Figs. 15-16, A.4).

* Whole held-out trajectories: the encoder-mean latent trajectory ("encoder path") and its spline fit
  over the whole trajectory ("spline path", knots scaled to its duration) are decoded with and without
  the Eq. 27 filter; RMSE in physical units against the data for the T_z = T - N + 1 covered steps, and
  the absolute drift after ``eval.horizon_s`` when integrated from the true first pose.
* Planner path: 6 s windows encoded with the planner's own parameterisation (``encode`` -> ``decode``
  with a start state, knots for a 6 s horizon), filtered.
* Spline-fit error: RMSE of the spline-reconstructed latent trajectory against the encoder means.
* Phase velocity over the training trajectories: sign share and range; per-latent mean encoder std
  and the physical quantity each latent correlates with most (which latents dominate, what they encode).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from stages.robot.representation import REL_NAMES
from stages.vae import spline_model, splines
from stages.vae.data import TrajectorySet
from stages.vae.evaluation import local_abs, slice_abs, stack_starts, start_at, to_numpy
from stages.vae.metrics import drift, rel_errors
from stages.vae.spline_latent import SplineLatentModel

#: Window-mean quantities the latents are correlated with (index into o, name).
QUANTITIES = {"vx": 0, "vy": 1, "z": 2, "roll": 3, "pitch": 4, "yaw_rate": 5}


def _paths(model: SplineLatentModel, rel: np.ndarray) -> dict[str, Any]:
    m = model.cfg
    mu, _ = model.encode_latents(rel)
    T_z = mu.shape[0]
    B = model.basis(T_z)
    p = splines.fit_latent_trajectory(B, mu, m["ridge_lambda"], m["r_min"])
    tau = splines.reconstruct_latent_trajectory(B, p, m["r_min"])
    out = {"mu": mu, "tau_spline": tau}
    for name, lat in (("encoder", mu), ("spline", tau)):
        for filt, alpha in (("filtered", m["filter_alpha"]), ("unfiltered", None)):
            out[f"{name}_{filt}"] = spline_model.decode_trajectory(model.params, m, model.norm, lat, alpha)[0]
    return out


def evaluate(model: SplineLatentModel, heldout: TrajectorySet, train: TrajectorySet, train_latents: list,
             cfg: dict) -> tuple[dict, dict]:
    """-> (metrics, plot data: dt, lo, hi, r_min and the first trajectory's paths). ``train_latents``:
    (mu, std) pairs of ``train``'s first trajectories (from ``spline_train.encode_dataset``)."""
    ev, dt, n = cfg["eval"], model.dt, model.steps_per_latent
    H = max(1, int(round(ev["horizon_s"] / dt)))
    idx = [i for i in range(len(heldout.names)) if heldout.lengths[i] >= n + 2][: ev["num_trajectories"]]
    metrics: dict[str, Any] = {}
    plot: dict[str, Any] = {"dt": dt, "lo": np.asarray(model.norm.lo), "hi": np.asarray(model.norm.hi),
                            "r_min": float(model.cfg["r_min"])}
    if idx:
        paths_fn = jax.jit(lambda r: _paths(model, r))
        res: dict[str, list] = {}
        fit_err, fit_err_cart, fit_err_polar = [], [], []
        drifts: dict[str, list] = {}
        h = min(H, min(int(heldout.lengths[i]) - n for i in idx))  # drift horizon: the same for all
        for j, i in enumerate(idx):
            rel = heldout.rel[i, : heldout.lengths[i]]
            out = to_numpy(paths_fn(jnp.asarray(rel)))
            T_z = out["mu"].shape[0]
            true = rel[:T_z]
            a = local_abs(rel, dt)
            for k in ("encoder_filtered", "encoder_unfiltered", "spline_filtered", "spline_unfiltered"):
                res.setdefault(k, []).append((out[k], true))
                pa = local_abs(out[k][: h + 1], dt)  # integrated from the true first pose (origin, yaw 0)
                drifts.setdefault(k, []).append((pa.base_pos[h], a.base_pos[h], pa.base_rpy[h, 2], a.base_rpy[h, 2]))
            d = out["tau_spline"] - out["mu"]
            fit_err.append(d**2)
            fit_err_cart.append(d[:, 2:] ** 2)
            fit_err_polar.append(d[:, :2] ** 2)
            if j == 0:
                plot.update({"true_rel": true, "mu": out["mu"], "tau_spline": out["tau_spline"],
                             **{k: out[k] for k in res}, "true_abs": slice_abs(a, 0, T_z)})
        paths: dict[str, Any] = {}
        for k, pairs in res.items():
            pred = np.concatenate([p for p, _ in pairs])
            true = np.concatenate([t for _, t in pairs])
            dd = drifts[k]
            paths[k] = {"rmse": rel_errors(pred, true),
                        "drift": drift(np.stack([x[0] for x in dd])[:, None], np.stack([x[1] for x in dd])[:, None],
                                       np.stack([x[2] for x in dd])[:, None], np.stack([x[3] for x in dd])[:, None])}
        metrics["heldout"] = {
            "trajectories": len(idx),
            "drift_after_s": h * dt,
            "paths": paths,
            "spline_fit_rmse": {
                "all": float(np.sqrt(np.mean(np.concatenate(fit_err)))),
                "cartesian": float(np.sqrt(np.mean(np.concatenate(fit_err_cart)))),
                "polar_xy": float(np.sqrt(np.mean(np.concatenate(fit_err_polar)))),
            },
        }
        metrics["planner_path"] = _planner_path(model, heldout, idx, H)
    metrics["phase_velocity"] = phase_velocity_summary(train_latents, model.cfg["r_min"], dt)
    metrics["latents"] = {**latent_summary(train_latents), **latent_correlations(train_latents, train, model)}
    return metrics, plot


def _planner_path(model: SplineLatentModel, data: TrajectorySet, idx: list[int], H: int) -> dict:
    """Encode 6 s windows with the planner parameterisation and decode them from a start state."""
    n, dt = model.steps_per_latent, model.dt
    c = 3
    starts, hists, truths_rel, truths_abs = [], [], [], []
    for i in idx:
        T = int(data.lengths[i])
        if T < c + H + n:
            continue
        rel = data.rel[i, :T]
        a = local_abs(rel, dt)
        starts.append(start_at(a, c, dt))
        hists.append(rel[c : c + H + n])
        truths_rel.append(rel[c + 1 : c + 1 + H])
        truths_abs.append(slice_abs(a, c + 1, c + 1 + H))
    if not starts:
        return {"trajectories": 0, "note": f"no held-out trajectory has {c + H + n} steps"}
    st = stack_starts(starts)

    @jax.jit
    def run(h: Any, s: Any) -> Any:
        return jax.vmap(lambda hh, ss: model.decode(model.encode(hh), ss, H))(h, s)

    dec = to_numpy(run(jnp.asarray(np.stack(hists)), st))
    tp = np.stack([t.base_pos for t in truths_abs])
    ty = np.stack([t.base_rpy[:, 2] for t in truths_abs])
    return {
        "trajectories": len(starts),
        "horizon_s": H * dt,
        "param_dim": model.param_dim(H),
        "rmse": rel_errors(dec.rel, np.stack(truths_rel)),
        "start_rel_rmse": rel_errors(dec.aux["start_rel"][:, None], np.stack([s.rel for s in starts])[:, None]),
        "drift": drift(dec.abs.base_pos, tp, dec.abs.base_rpy[..., 2], ty),
    }


def phase_velocity_summary(latents: list, r_min: float, dt: float) -> dict[str, float]:
    """Sign and range of the phase velocity (rad per step and rad/s) over encoded trajectories."""
    d = []
    for mu, _ in latents:
        phase, _ = splines.cart_to_polar(jnp.asarray(mu[:, :2]), r_min)
        d.append(np.diff(np.asarray(phase)))
    if not d:
        return {}
    d = np.concatenate(d)
    return {
        "samples": int(d.size),
        "share_negative": float(np.mean(d < 0)),
        "share_positive": float(np.mean(d > 0)),
        "min_rad_per_step": float(d.min()), "max_rad_per_step": float(d.max()),
        "p01_rad_per_step": float(np.percentile(d, 1)), "p99_rad_per_step": float(np.percentile(d, 99)),
        "mean_rad_per_step": float(d.mean()), "std_rad_per_step": float(d.std()),
        "mean_rad_per_s": float(d.mean() / dt),
        "mean_cycle_s": float(2 * np.pi * dt / abs(d.mean())) if d.mean() != 0 else float("inf"),
    }


def latent_summary(latents: list) -> dict[str, Any]:
    """Per latent: mean encoder std over all windows; lower = carries more information ('dominant').
    ``dominant_order`` lists the latents from most to least dominant."""
    if not latents:
        return {}
    s = np.concatenate([s for _, s in latents]).mean(0)
    return {"mean_std": [float(x) for x in s], "dominant_order": [int(i) for i in np.argsort(s)]}


def latent_correlations(latents: list, data: TrajectorySet, model: SplineLatentModel, limit: int = 50) -> dict[str, Any]:
    """Pearson r of each latent mean with window-mean quantities (vx, vy, z, roll, pitch, yaw rate, speed),
    the best per latent; and of the polar radius and phase velocity with speed. First ``limit`` trajectories."""
    n, r_min = model.steps_per_latent, model.cfg["r_min"]
    mus, qs = [], []
    for i, (mu, _) in enumerate(latents[:limit]):
        rel = data.rel[i, : data.lengths[i]]
        win = spline_model.windows(rel, n).mean(1)[: mu.shape[0]]
        mus.append(mu)
        qs.append(win)
    if not mus:
        return {}
    mu, q = np.concatenate(mus), np.concatenate(qs)
    speed = np.linalg.norm(q[:, 0:2], axis=-1)
    names = list(QUANTITIES) + ["speed"]
    cols = np.column_stack([q[:, j] for j in QUANTITIES.values()] + [speed])

    def corr(a: np.ndarray, b: np.ndarray) -> float:
        if a.std() < 1e-9 or b.std() < 1e-9:
            return 0.0
        return float(np.corrcoef(a, b)[0, 1])

    per_latent = []
    for d in range(mu.shape[1]):
        cs = [corr(mu[:, d], cols[:, k]) for k in range(cols.shape[1])]
        k = int(np.argmax(np.abs(cs)))
        per_latent.append({"latent": d, "best": names[k], "r": cs[k]})
    r = np.sqrt(np.sum(mu[:, :2] ** 2, -1))
    dph = []
    for m_ in mus:
        ph, _ = splines.cart_to_polar(jnp.asarray(m_[:, :2]), r_min)
        ph = np.asarray(ph)
        dph.append(np.concatenate([np.diff(ph)[:1], np.diff(ph)]))
    dph = np.concatenate(dph)
    return {
        "per_latent": per_latent,
        "polar_radius_vs_speed_r": corr(r, speed),
        "dphase_vs_speed_r": corr(dph, speed),
        "quantities": names,
        "rel_names": list(REL_NAMES[:6]),
    }
