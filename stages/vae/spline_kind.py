"""The latent spline VAE (thesis 3.2.3) as a :class:`stages.vae.kinds.VaeKind`: model
:mod:`stages.vae.spline_model` and :mod:`stages.vae.splines`, training :mod:`stages.vae.spline_train`
(steps are iterations), planner view :mod:`stages.vae.spline_latent`, evaluation
:mod:`stages.vae.spline_eval`, figures :func:`stages.vae.plots.spline_plots`. Its statistics are the
z-score statistics of phase velocity and log radius over the encoded training trajectories (thesis 3.4).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stages.vae import plots, spline_eval, spline_latent, spline_model, spline_train
from stages.vae.data import TrajectorySet, load_split
from stages.vae.kinds import VaeKind


def train_data(cfg: dict, dataset: str | Path) -> TrajectorySet:
    """The first ``data.num_trajectories`` train-split trajectories of at least ``train.slice_steps`` steps."""
    return load_split(dataset, "train", cfg["data"]["num_trajectories"], min_length=cfg["train"]["slice_steps"],
                      why=" (train.slice_steps)")


def model_stats(params: Any, norm: spline_model.MinMaxNorm, cfg: dict, data: TrajectorySet) -> dict[str, float]:
    """Phase-velocity and log-radius statistics of the first ``stats.num_trajectories`` (0: all) of ``data``."""
    latents = spline_train.encode_dataset(params, cfg, norm, data, cfg["stats"]["num_trajectories"])
    return spline_train.latent_statistics(latents, cfg["model"]["r_min"])


def evaluate(model: spline_latent.SplineLatentModel, heldout: TrajectorySet, train: TrajectorySet,
             cfg: dict) -> tuple[dict, dict]:
    """:func:`stages.vae.spline_eval.evaluate`, with the encoded first ``stats.num_trajectories`` of ``train``."""
    latents = spline_train.encode_dataset(model.params, cfg, model.norm, train, cfg["stats"]["num_trajectories"])
    return spline_eval.evaluate(model, heldout, train, latents, cfg)


KIND = VaeKind(
    name="spline",
    unit=spline_train.STEP_KEY,
    options=("--iterations",),
    default_config=spline_train.default_config,
    default_model_config=spline_model.default_model_config,
    init_params=spline_model.init_params,
    validate=spline_train.validate,
    train_data=train_data,
    train=spline_train.train,
    model_stats=model_stats,
    latent_model=spline_latent.from_stored,
    evaluate=evaluate,
    plots=plots.spline_plots,
)
