"""The autoregressive VAE (thesis 3.2.2) as a :class:`stages.vae.kinds.VaeKind`: model
:mod:`stages.vae.ar_model`, training :mod:`stages.vae.ar_train` (steps are epochs), planner view
:mod:`stages.vae.ar_latent`, evaluation :mod:`stages.vae.ar_eval`, figures :func:`stages.vae.plots.ar_plots`.
It stores no model statistics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stages.vae import ar_eval, ar_latent, ar_model, ar_train, plots
from stages.vae.data import TrajectorySet, load_split
from stages.vae.kinds import VaeKind


def train_data(cfg: dict, dataset: str | Path) -> TrajectorySet:
    """The first ``data.num_trajectories`` train-split trajectories with room for one training slice."""
    why = (f" (a training slice is model.context_steps {cfg['model']['context_steps']} + train.rollouts "
           f"{cfg['train']['rollouts']} x model.steps {cfg['model']['steps']} steps, from step 1)")
    return load_split(dataset, "train", cfg["data"]["num_trajectories"], min_length=ar_train.slice_length(cfg) + 1,
                      why=why)


def model_stats(params: Any, norm: Any, cfg: dict, data: TrajectorySet) -> dict[str, Any]:
    """The autoregressive VAE stores no statistics."""
    return {}


def evaluate(model: ar_latent.ArLatentModel, heldout: TrajectorySet, train: TrajectorySet,
             cfg: dict) -> tuple[dict, dict]:
    """:func:`stages.vae.ar_eval.evaluate` (held-out reconstruction, prior rollouts); ``train`` unused."""
    return ar_eval.evaluate(model, heldout, cfg)


KIND = VaeKind(
    name="autoregressive",
    unit=ar_train.STEP_KEY,
    options=("--epochs", "--no-contact-context"),
    default_config=ar_train.default_config,
    default_model_config=ar_model.default_model_config,
    init_params=ar_model.init_params,
    validate=ar_train.validate,
    train_data=train_data,
    train=ar_train.train,
    model_stats=model_stats,
    latent_model=ar_latent.from_stored,
    evaluate=evaluate,
    plots=plots.ar_plots,
)
