"""PNG figures of a train-vae run (matplotlib, Agg), from ``Output.curves`` and the evaluation plot data.

Autoregressive (thesis Figs. 11-13): loss.png, recon_abs.png, recon_rel.png, prior_rollouts.png.
Spline (Figs. 14-16, A.4): loss.png, recon_abs.png (encoder path, filtered), recon_rel.png,
spline_recon_abs.png (spline path, filtered), latent_spline_fit.png, filter.png.
Solid lines: model; dashed: data. :func:`write_plots` (any kind, through :mod:`stages.vae.kinds`)
returns the written paths. matplotlib is imported on first use, so the module imports without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from stages.artifact import atomic_path
from stages.robot.representation import REL_NAMES
from stages.vae import kinds, splines
from stages.vae.evaluation import local_abs


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path, force=True) as tmp:  # never half a PNG, never over a device or a FIFO
        fig.savefig(tmp, format="png", dpi=110)
    _plt().close(fig)
    return path


def _loss(curves: dict, keys: list[tuple[str, list[str]]], x: np.ndarray, xlabel: str, path: Path, extra: Any = None) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.2))
    for ax, (title, names) in zip(np.atleast_1d(axes), keys, strict=True):
        for n in names:
            if n in curves and len(curves[n]):
                y = np.asarray(curves[n], float)
                ax.plot(x[: len(y)], np.maximum(y, 1e-12), label=n)
        ax.set_yscale("log")
        ax.set_title(title)
        ax.set_xlabel(xlabel)
        if len(names) > 1:
            ax.legend(fontsize=7)
        if extra is not None and title == "Total":
            extra(ax)
    return _save(fig, path)


def _abs_figure(true: Any, preds: list[tuple[Any, str]], dt: float, path: Path, title: str) -> Path:
    """Base position, rotation and front feet of one trajectory: data dashed, models solid."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5))
    t = np.arange(true.base_pos.shape[0]) * dt
    panels = [
        ("base position (m)", lambda a: a.base_pos, ["x", "y", "z"], None),
        ("base rotation (rad)", lambda a: a.base_rpy, ["roll", "pitch", "yaw"], None),
        ("FL foot (m)", lambda a: a.feet_pos[:, 0], ["x", "y", "z"], None),
        ("FR foot (m)", lambda a: a.feet_pos[:, 1], ["x", "y", "z"], None),
    ]
    colors = ["C0", "C1", "C2"]
    for ax, (name, get, comps, _) in zip(axes.ravel(), panels, strict=True):
        for c, lab in enumerate(comps):
            ax.plot(t, get(true)[:, c], "--", color=colors[c], lw=1, label=f"{lab} data")
            for k, (p, plab) in enumerate(preds):
                ax.plot(t[: get(p).shape[0]], get(p)[:, c], "-", color=colors[c], lw=1.2, alpha=1.0 - 0.4 * k,
                        label=f"{lab} {plab}")
        ax.set_title(name)
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=6, ncol=2)
    fig.suptitle(title)
    return _save(fig, path)


def _rel_figure(true: np.ndarray, pred: np.ndarray, normalise: Any, dt: float, path: Path, title: str) -> Path:
    plt = _plt()
    cols = list(range(18)) + [18, 19]
    fig, axes = plt.subplots(4, 5, figsize=(15, 9), sharex=True)
    t = np.arange(true.shape[0]) * dt
    tn, pn = normalise(true), normalise(pred)
    for ax, c in zip(axes.ravel(), cols, strict=True):
        ax.plot(t, tn[:, c], "--", color="k", lw=1)
        ax.plot(t[: pn.shape[0]], pn[:, c], "-", color="C0", lw=1.2)
        ax.set_title(REL_NAMES[c], fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def ar_plots(curves: dict, plot: dict, folder: Path) -> list[Path]:
    out = []
    ep = np.arange(1, len(curves.get("total", [])) + 1)

    def p_axis(ax: Any) -> None:
        ax2 = ax.twinx()
        ax2.plot(ep, curves["p_autoreg"], color="grey", lw=0.8)
        ax2.set_ylabel("p_autoreg", color="grey")

    out.append(_loss(curves, [("Total", ["total"]), ("Reconstruct (MSE)", ["recon"]), ("Contact (BCE)", ["contact"]),
                              ("KL", ["kl"])], ep, "epoch", folder / "loss.png", p_axis))
    if plot:
        dt = plot["dt"]
        out.append(_abs_figure(plot["recon_true_abs"], [(plot["recon_pred_abs"], "model")], dt, folder / "recon_abs.png",
                               "held-out reconstruction, autoregressive context"))
        mean, std = plot["norm_mean"][:22], plot["norm_std"][:22]
        out.append(_rel_figure(plot["recon_true_rel"], plot["recon_pred_rel"], lambda x: (x - mean) / std, dt,
                               folder / "recon_rel.png", "held-out reconstruction, relative representation (z-scored)"))
        out.append(_prior_figure(plot["prior_abs"], dt, folder / "prior_rollouts.png"))
    return out


def _prior_figure(prior: Any, dt: float, path: Path) -> Path:
    plt = _plt()
    n, T = prior.base_pos.shape[:2]
    t = np.arange(T) * dt
    fig, axes = plt.subplots(2, 3, figsize=(14, 7))
    for k in range(n):
        kw = {"lw": 0.6, "alpha": 0.5}
        axes[0, 0].plot(prior.base_pos[k, :, 0], prior.base_pos[k, :, 1], **kw)
        axes[0, 1].plot(t, prior.base_pos[k, :, 0], **kw)
        axes[0, 2].plot(t, prior.base_pos[k, :, 1], **kw)
        axes[1, 0].plot(t, prior.base_rpy[k, :, 2], **kw)
        axes[1, 1].plot(t, prior.base_pos[k, :, 2], **kw)
        axes[1, 2].plot(t, prior.feet_pos[k, :, 0, 2], **kw)
    for ax, name in zip(axes.ravel(), ["base xy path (m)", "base x (m)", "base y (m)", "yaw (rad)", "base z (m)",
                                        "FL foot z (m)"], strict=True):
        ax.set_title(name)
    axes[0, 0].set_aspect("equal", adjustable="datalim")
    fig.suptitle(f"{n} rollouts from the prior, same start")
    return _save(fig, path)


def spline_plots(curves: dict, plot: dict, folder: Path) -> list[Path]:
    """``plot``: spline_eval's plot data (it holds the model's ``r_min`` for the polar latents)."""
    out = []
    it = np.asarray(curves.get("iteration", []), float)
    out.append(_loss(curves, [("Total", ["total"]), ("Reconstruct other", ["recon", "recon_spline"]),
                              ("Reconstruct contact", ["contact", "contact_spline"]), ("KL", ["kl"])],
                     it, "iteration", folder / "loss.png"))
    if not plot or "true_rel" not in plot:
        return out
    dt = plot["dt"]
    true_abs = plot["true_abs"]
    enc = local_abs(plot["encoder_filtered"], dt)
    spl = local_abs(plot["spline_filtered"], dt)
    out.append(_abs_figure(true_abs, [(enc, "encoder path")], dt, folder / "recon_abs.png",
                           "held-out reconstruction, encoder path, filtered (Eq. 27)"))
    lo, hi = plot["lo"], plot["hi"]
    out.append(_rel_figure(plot["true_rel"], plot["encoder_filtered"], lambda x: 2 * (x - lo) / (hi - lo) - 1, dt,
                           folder / "recon_rel.png", "held-out reconstruction, relative representation (min-max)"))
    out.append(_abs_figure(true_abs, [(spl, "spline path")], dt, folder / "spline_recon_abs.png",
                           "held-out reconstruction through the spline fit, filtered"))
    out.append(_latent_figure(plot["mu"], plot["tau_spline"], dt, plot["r_min"], folder / "latent_spline_fit.png"))
    out.append(_filter_figure(plot, dt, folder / "filter.png"))
    return out


def _latent_figure(mu: np.ndarray, tau: np.ndarray, dt: float, r_min: float, path: Path) -> Path:
    plt = _plt()
    t = np.arange(mu.shape[0]) * dt
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for d in range(2, mu.shape[1]):
        axes[0].plot(t, mu[:, d], ":", color=f"C{d}", lw=1)
        axes[0].plot(t, tau[:, d], "-", color=f"C{d}", lw=1.2, label=f"z{d}")
    axes[0].set_title("Cartesian latents: encoder (dotted) and spline fit (solid)")
    axes[0].legend(fontsize=6, ncol=8)
    for d in range(2):
        axes[1].plot(t, mu[:, d], ":", color=f"C{d}")
        axes[1].plot(t, tau[:, d], "-", color=f"C{d}", label=f"z{d}")
    axes[1].set_title("polar latents in Cartesian form")
    axes[1].legend(fontsize=7)
    ph_m, lr_m = (np.asarray(a) for a in splines.cart_to_polar(jnp.asarray(mu[:, :2]), r_min))
    ph_t, lr_t = (np.asarray(a) for a in splines.cart_to_polar(jnp.asarray(tau[:, :2]), r_min))
    axes[2].plot(t, np.asarray(splines.phase_velocity(jnp.asarray(ph_m))), ":", color="C0")
    axes[2].plot(t, np.asarray(splines.phase_velocity(jnp.asarray(ph_t))), "-", color="C0", label="phase velocity (rad/step)")
    axes[2].plot(t, lr_m, ":", color="C1")
    axes[2].plot(t, lr_t, "-", color="C1", label="log radius")
    axes[2].set_title("polar representation")
    axes[2].legend(fontsize=7)
    axes[2].set_xlabel("time (s)")
    return _save(fig, path)


def _filter_figure(plot: dict, dt: float, path: Path) -> Path:
    plt = _plt()
    true = plot["true_rel"]
    t = np.arange(true.shape[0]) * dt
    chans = [(0, "vx (m/s)"), (5, "yaw rate (rad/s)"), (8, "FL foot z (m)"), (18, "FL contact")]
    fig, axes = plt.subplots(len(chans), 1, figsize=(11, 8), sharex=True)
    for ax, (c, name) in zip(axes, chans, strict=True):
        ax.plot(t, true[:, c], "--", color="k", lw=1, label="data")
        ax.plot(t, plot["encoder_unfiltered"][:, c], "-", color="C1", lw=1, label="first-step decode")
        ax.plot(t, plot["encoder_filtered"][:, c], "-", color="C0", lw=1.2, label="filtered (Eq. 27)")
        ax.set_title(name)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time (s)")
    return _save(fig, path)


def write_plots(model: str, curves: dict, plot: dict, folder: str | Path, r_min: float | None = None) -> list[Path]:
    """The figures of VAE kind ``model`` into ``folder`` (created). ``r_min`` is not used (the spline plot
    data carries the model's own); it stays until gmmloco_cli/train_vae.py stops passing it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return kinds.get(model).plots(curves, plot, folder)
