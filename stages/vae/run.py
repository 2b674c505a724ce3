"""train-vae as a library: ``default_config(model)``, ``run(...)`` (train, statistics, evaluation) and
``evaluate(...)`` for a stored model. No printing, no artifact writing here (the CLI does that).

Data: the first ``data.num_trajectories`` (0: all) trajectories of the dataset's ``train`` split train
the model; evaluation uses the ``valid`` split, or, if the dataset has none, the train-split
trajectories not used for training, or (tiny datasets) the training ones (``heldout_source`` says
which).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stages import config
from stages.errors import UsageError
from stages.limits import SEED_RULE
from stages.vae import kinds
from stages.vae.data import TrajectorySet, load_split, pack_trajectories
from stages.vae.training import norm_arrays

#: The VAE kinds (``--model`` values), from the registry.
MODELS = kinds.NAMES


def default_config(model: str) -> dict[str, Any]:
    return kinds.get(model).default_config()


@dataclass
class Output:
    """A trained (or partly trained, ``done`` False) VAE and its evaluation."""

    model: str
    model_config: dict
    params: Any
    norm: dict[str, np.ndarray]
    stats: dict[str, Any]
    curves: dict[str, np.ndarray]
    done: bool
    progress: int  # epochs (AR) or iterations (spline) reached
    metrics: dict[str, Any] = field(default_factory=dict)
    plot: dict[str, Any] = field(default_factory=dict)


def heldout_set(dataset: str | Path, train: TrajectorySet, min_length: int) -> tuple[TrajectorySet, str]:
    try:
        return load_split(dataset, "valid", min_length=min_length), "valid"
    except UsageError:
        pass
    everything = load_split(dataset, "train", min_length=min_length)
    rest = [i for i, n in enumerate(everything.names) if n not in set(train.names)]
    if rest:
        return pack_trajectories([everything.rel[i, : everything.lengths[i]] for i in rest], [everything.names[i] for i in rest],
                     everything.dt), "train-unused"
    return train, "train"


def run(
    model: str,
    cfg: dict,
    dataset: str | Path,
    *,
    resume: dict | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    checkpoint: Callable[[dict], None] | None = None,
    time_budget_s: float | None = None,
    evaluate_model: bool = True,
) -> Output:
    """Train ``model`` on ``dataset`` with the resolved config ``cfg``; evaluate it when training is done."""
    kind = kinds.get(model)
    kind.validate(cfg)
    data = kind.train_data(cfg, dataset)
    res = kind.train(cfg, data, resume=resume, progress=progress, checkpoint=checkpoint, time_budget_s=time_budget_s)
    out = Output(model, dict(cfg["model"]), res.params, norm_arrays(res.norm), {},
                 {k: np.asarray(v) for k, v in res.curves.items()}, res.done, res.step)
    out.metrics["train"] = {**res.stats, "trajectories": len(data.names),
                            "final": {k: float(v[-1]) for k, v in res.curves.items() if len(v)}}
    if res.done:
        out.stats = kind.model_stats(res.params, res.norm, cfg, data)
    if out.done and evaluate_model:
        metrics, plot = evaluate(out, cfg, dataset, data)
        out.metrics.update(metrics)
        out.plot = plot
    return out


def latent_model(out: Output) -> Any:
    """The planner view (LatentModel) of a run's output."""
    stored = {"model": out.model, "model_config": out.model_config, "params": out.params, "norm": out.norm,
              "stats": out.stats, "model_id": "", "path": ""}
    return kinds.get(out.model).latent_model(stored)


def evaluate(out: Output, cfg: dict, dataset: str | Path, train: TrajectorySet | None = None) -> tuple[dict, dict]:
    """Evaluate a trained model (the kind's ``evaluate``) -> (metrics, plot data). ``train``: the training
    trajectories (loaded from ``dataset`` if None); held-out ones as :func:`heldout_set` picks them."""
    kind = kinds.get(out.model)
    lm = latent_model(out)
    if train is None:
        train = kind.train_data(cfg, dataset)
    held, source = heldout_set(dataset, train, min_length=1)
    metrics, plot = kind.evaluate(lm, held, train, cfg)
    metrics["heldout_source"] = source
    return metrics, plot


#: Allowed ranges of the numeric config keys of both VAE kinds (stages.config.check_ranges; keys a model
#: lacks are skipped). The stages' own validate() adds the relations between keys.
CONFIG_RANGES: dict[str, str] = {
    "seed": SEED_RULE, "checkpoint_every_s": "> 0", "data.num_trajectories": "int >= 0",
    "stats.num_trajectories": "int >= 0",
    "model.latent_dim": "int >= 1", "model.steps": "int >= 1", "model.encoder_hidden": "int >= 1",
    "model.decoder_hidden": "int >= 1", "model.knots_per_15s": "> 0", "model.r_min": ">= 0",
    "model.ridge_lambda": ">= 0", "model.filter_alpha": "(0, 1]",
    "train.epochs": "int >= 1", "train.iterations": "int >= 1", "train.batch_size": "int >= 1",
    "train.rollouts": "int >= 1", "train.lr_start": "> 0", "train.lr_end": "> 0", "train.lr": "> 0",
    "train.beta": ">= 0", "train.alpha_contact": ">= 0", "train.alpha_spline": ">= 0", "train.chunk": "int >= 1",
    "train.slice_steps": "int >= 2", "train.schedule": "[0, 1]",
    "eval.num_trajectories": "int >= 1", "eval.horizon_s": "> 0", "eval.prior_rollouts": "int >= 1",
    "eval.slip_rollouts": "int >= 1", "eval.slip_threshold_m": ">= 0",
}


def check_ranges(cfg: dict, *, eval_only: bool = False) -> None:
    """UsageError naming the key if a numeric key of a train-vae / eval-vae config is out of range."""
    rules = {k: v for k, v in CONFIG_RANGES.items() if k.startswith("eval.")} if eval_only else CONFIG_RANGES
    config.check_ranges(cfg, rules)
