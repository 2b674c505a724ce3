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

from stages.errors import UsageError
from stages.vae import ar_train, spline_train
from stages.vae.data import TrajectorySet, load_split, pack_trajectories

MODELS = ("autoregressive", "spline")


def default_config(model: str) -> dict[str, Any]:
    if model == "autoregressive":
        return ar_train.default_config()
    if model == "spline":
        return spline_train.default_config()
    raise UsageError(f"--model must be one of {', '.join(MODELS)}, got {model!r}")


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
    if model == "autoregressive":
        ar_train.validate(cfg)
        why = (f" (a training slice is model.context_steps {cfg['model']['context_steps']} + train.rollouts "
               f"{cfg['train']['rollouts']} x model.steps {cfg['model']['steps']} steps, from step 1)")
        data = load_split(dataset, "train", cfg["data"]["num_trajectories"], min_length=ar_train.slice_length(cfg) + 1,
                          why=why)
        res = ar_train.train(cfg, data, resume=resume, progress=progress, checkpoint=checkpoint, time_budget_s=time_budget_s)
        out = Output(model, dict(cfg["model"]), res.params,
                     {"mean": np.asarray(res.norm.mean), "std": np.asarray(res.norm.std)}, {},
                     {k: np.asarray(v) for k, v in res.curves.items()}, res.done, res.epochs_done)
        out.metrics["train"] = {**res.stats, "trajectories": len(data.names),
                                "final": {k: float(v[-1]) for k, v in res.curves.items() if len(v)}}
    elif model == "spline":
        spline_train.validate(cfg)
        data = load_split(dataset, "train", cfg["data"]["num_trajectories"], min_length=cfg["train"]["slice_steps"],
                          why=" (train.slice_steps)")
        res = spline_train.train(cfg, data, resume=resume, progress=progress, checkpoint=checkpoint, time_budget_s=time_budget_s)
        out = Output(model, dict(cfg["model"]), res.params,
                     {"lo": np.asarray(res.norm.lo), "hi": np.asarray(res.norm.hi)}, {},
                     {k: np.asarray(v) for k, v in res.curves.items()}, res.done, res.iterations_done)
        out.metrics["train"] = {**res.stats, "trajectories": len(data.names),
                                "final": {k: float(v[-1]) for k, v in res.curves.items() if len(v)}}
        if res.done:
            lat = spline_train.encode_dataset(res.params, cfg, res.norm, data, cfg["stats"]["num_trajectories"])
            out.stats = spline_train.latent_statistics(lat, cfg["model"]["r_min"])
    else:
        raise UsageError(f"--model must be one of {', '.join(MODELS)}, got {model!r}")
    if out.done and evaluate_model:
        metrics, plot = evaluate(out, cfg, dataset, data)
        out.metrics.update(metrics)
        out.plot = plot
    return out


def latent_model(out: Output) -> Any:
    """The planner view (LatentModel) of a run's output."""
    stored = {"model": out.model, "model_config": out.model_config, "params": out.params, "norm": out.norm,
              "stats": out.stats, "model_id": "", "path": ""}
    if out.model == "autoregressive":
        from stages.vae.ar_latent import from_stored
    else:
        from stages.vae.spline_latent import from_stored
    return from_stored(stored)


def evaluate(out: Output, cfg: dict, dataset: str | Path, train: TrajectorySet | None = None) -> tuple[dict, dict]:
    """Evaluate a trained model (see ar_eval / spline_eval) -> (metrics, plot data)."""
    lm = latent_model(out)
    if out.model == "autoregressive":
        from stages.vae import ar_eval

        if train is None:
            train = load_split(dataset, "train", cfg["data"]["num_trajectories"], min_length=ar_train.slice_length(cfg) + 1)
        held, source = heldout_set(dataset, train, min_length=1)
        metrics, plot = ar_eval.evaluate(lm, held, cfg)
    else:
        from stages.vae import spline_eval

        if train is None:
            train = load_split(dataset, "train", cfg["data"]["num_trajectories"], min_length=cfg["train"]["slice_steps"])
        held, source = heldout_set(dataset, train, min_length=1)
        lat = spline_train.encode_dataset(out.params, cfg, lm.norm, train, cfg["stats"]["num_trajectories"])
        metrics, plot = spline_eval.evaluate(lm, held, train, lat, cfg)
    metrics["heldout_source"] = source
    return metrics, plot
