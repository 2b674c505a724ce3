"""``gmmloco train-vae`` (train a motion VAE) and ``gmmloco eval-vae`` (re-evaluate a stored one).

Wiring only: parse options, resolve the config, call :func:`stages.vae.run.run`, write the artifact,
the PNGs and metrics.json. Training checkpoints to ``<out>.ckpt.h5`` every ``checkpoint_every_s``;
``--resume`` continues from it; ``--time-budget S`` stops cleanly after S seconds (checkpoint written,
rerun with ``--resume``), so long runs can be cut into chunks.
"""

from __future__ import annotations

from pathlib import Path

import typer

from gmmloco_cli.common import emit, hold, log, progress


def _plots_dir(out: Path, plots: Path | None) -> Path:
    return plots if plots is not None else out.with_name(out.stem + "_plots")


def _check_plots(folder: Path, force: bool, inputs: dict[str, Path | None], outputs: dict[str, Path | None]) -> None:
    """Refuse (before any work) to overwrite a plots folder's metrics.json without --force, or to write a
    PNG or metrics.json over an input or another output (stages.paths.check_io)."""
    from stages import artifact
    from stages.errors import OutputExistsError, UsageError

    if folder.exists() and not folder.is_dir():
        raise UsageError(f"--plots {folder} is a file; give a folder for the PNGs and metrics.json")
    metrics = folder / "metrics.json"
    if metrics.exists() and not force and artifact.output_problem(metrics) is None:
        raise OutputExistsError(f"{metrics} already exists (from an earlier evaluation); pass --force to "
                                "overwrite it, or --plots DIR for another folder")
    artifact.check_output(metrics, True)  # not a device, FIFO or folder
    artifact.check_io(inputs=inputs, outputs=outputs, folders={"--plots": artifact.Folder(folder, ("metrics.json", "*.png"))})


def _write_outputs(model: str, cfg: dict, curves: dict, plot: dict, metrics: dict, folder: Path) -> dict:
    import json

    folder.mkdir(parents=True, exist_ok=True)
    result: dict = {}
    try:
        from stages.vae.plots import write_plots

        result["plots"] = [str(p) for p in write_plots(model, curves, plot, folder, cfg["model"].get("r_min", 0.01))]
    except ImportError as exc:  # e.g. no matplotlib on a bare GPU machine: the artifact is still complete
        log(f"plots skipped ({exc}); make them later with `gmmloco eval-vae OUT --dataset D`")
        result["plots"] = f"skipped: {exc}"
    mpath = folder / "metrics.json"
    from stages import artifact

    with artifact.atomic_path(mpath, force=True) as tmp:
        tmp.write_text(json.dumps(metrics, indent=1, default=float))
    result["metrics_json"] = str(mpath)
    return result


def _as_str(x: object) -> str:
    if isinstance(x, bytes):
        return x.decode()
    if hasattr(x, "item"):
        x = x.item()
        return x.decode() if isinstance(x, bytes) else str(x)
    return str(x)


def _diff_keys(a: dict, b: dict, prefix: str = "") -> list[str]:
    keys = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            keys += _diff_keys(va, vb, f"{prefix}{k}.")
        elif va != vb:
            keys.append(f"{prefix}{k}")
    return keys


def train_vae(
    model: str = typer.Option(..., "--model", help="autoregressive (thesis 3.2.2) or spline (3.2.3)."),
    dataset: Path = typer.Option(..., "--dataset", help="Dataset artifact (gmmloco gen-dataset)."),
    out: Path = typer.Option(..., "--out", help="Output VAE artifact (.h5)."),
    no_contact_context: bool = typer.Option(False, "--no-contact-context",
                                            help="Autoregressive only: no contact in the context (real-robot variant)."),
    epochs: int | None = typer.Option(None, "--epochs", help="Autoregressive: training epochs (default 400)."),
    iterations: int | None = typer.Option(None, "--iterations", help="Spline: training iterations (default 14000)."),
    num_trajectories: int | None = typer.Option(None, "--num-trajectories",
                                                help="First N train trajectories (0: all; default AR 100, spline all)."),
    batch_size: int | None = typer.Option(None, "--batch-size", help="Batch size (default AR 1024, spline 16)."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of initialisation, slices and sampling (default 0)."),
    config_file: Path | None = typer.Option(None, "--config", help="YAML/JSON config file (keys as the config that `gmmloco info OUT` shows)."),
    sets: list[str] = typer.Option([], "--set", help="Override a config key: --set train.beta=0.02 (repeatable)."),
    plots: Path | None = typer.Option(None, "--plots", help="Folder for PNGs and metrics.json (default <out>_plots/)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from <out>.ckpt.h5."),
    time_budget: float | None = typer.Option(None, "--time-budget",
                                             help="Stop after this many seconds with a checkpoint; rerun with --resume."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output (and ignore an old checkpoint)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Train a motion VAE on a dataset; writes the VAE artifact, PNG figures and metrics."""
    from stages import artifact, config
    from stages.errors import UsageError
    from stages.limits import SEED_RULE
    from stages.vae import kinds, run, store

    kind = kinds.get(model)
    kinds.check_options(model, [opt for opt, given in (("--iterations", iterations is not None),
                                                       ("--epochs", epochs is not None),
                                                       ("--no-contact-context", no_contact_context)) if given])
    config.check_option("--time-budget", time_budget, "> 0")
    config.check_option("--epochs", epochs, ">= 1")
    config.check_option("--iterations", iterations, ">= 1")
    config.check_option("--num-trajectories", num_trajectories, ">= 0")
    config.check_option("--batch-size", batch_size, ">= 1")
    config.check_option("--seed", seed, SEED_RULE)
    if artifact.what_is(dataset) == "does not exist":
        from stages.errors import ArtifactError

        raise ArtifactError(f"dataset {dataset} does not exist; make one with `gmmloco gen-dataset`")
    artifact.check_output(out, force)
    plots_dir = _plots_dir(out, plots)
    ckpt = store.checkpoint_path(out)
    _check_plots(plots_dir, force, inputs={"--dataset": dataset, "--config": config_file},
                 outputs={"--out": out, "the checkpoint (<out>.ckpt.h5)": ckpt})
    hold(artifact.output_lock(out, plots_dir / "metrics.json"))
    options = {
        "seed": seed,
        "data.num_trajectories": num_trajectories,
        "train.batch_size": batch_size,
        "train.epochs": epochs,
        "train.iterations": iterations,
        "model.contact_in_context": False if no_contact_context else None,
    }
    dataset_sha = artifact.sha256_file(dataset)
    state = None
    defaults = kind.default_config()
    if resume:
        ck_cfg, state = store.read_checkpoint(ckpt)
        cfg = config.resolve(ck_cfg, config_file=config_file, sets=sets, options=options)
        changed = _diff_keys(cfg, ck_cfg)
        if changed:
            raise UsageError(f"--resume: options change {', '.join(changed)} from the checkpoint's config; "
                             "resume with the same settings or start over with --force")
        if _as_str(state.get("dataset_sha256", "")) != dataset_sha:
            raise UsageError(f"--resume: {dataset} is not the dataset the checkpoint {ckpt} was trained on")
        if _as_str(state.get("model", "")) != model:
            raise UsageError(f"--resume: the checkpoint {ckpt} is of a {_as_str(state.get('model'))} model, not {model}")
    else:
        if ckpt.exists() and not force:
            raise UsageError(f"a checkpoint {ckpt} exists; pass --resume to continue it or --force to start over")
        cfg = config.resolve(defaults, config_file=config_file, sets=sets, options=options)
    run.check_ranges(cfg)
    total, unit = kind.total_steps(cfg), kind.unit

    def save_ckpt(st: dict) -> None:
        store.write_checkpoint(ckpt, cfg, {**st, "dataset_sha256": dataset_sha, "model": model})

    with progress() as prog:
        task = prog.task(f"train-vae {model}", total=total)
        if state is not None:
            task.update(float(state.get(unit, 0)))

        def on_progress(done: int, _total: int, terms: dict) -> None:
            info = " ".join(f"{k}={v:.4g}" for k, v in terms.items() if k in ("total", "recon", "contact", "kl",
                                                                                  "recon_spline", "p_autoreg"))
            task.update(done, info)

        resume_state = None
        if state is not None:
            resume_state = {k: v for k, v in state.items() if k not in ("dataset_sha256", "model")}
        res = run.run(model, cfg, dataset, resume=resume_state, progress=on_progress, checkpoint=save_ckpt,
                    time_budget_s=time_budget)
    if not res.done:
        emit({"complete": False, "model": model, unit + "s_done": res.progress, unit + "s": total,
              "checkpoint": str(ckpt), "next": "rerun the same command with --resume"}, as_json=as_json,
             title="train-vae (stopped on --time-budget)")
        return
    manifest = artifact.make_manifest("vae", config=cfg, seed=cfg["seed"], inputs={"dataset": dataset},
                                      metrics=res.metrics)
    mid = store.write_vae(out, manifest, model=model, model_config=res.model_config, params=res.params,
                          norm=res.norm, stats=res.stats, curves=res.curves, force=force)
    extra = _write_outputs(model, cfg, res.curves, res.plot, {**res.metrics, "model_id": mid}, plots_dir)
    if ckpt.exists():
        ckpt.unlink()
    emit({"complete": True, "out": str(out), "model": model, "model_id": mid, unit + "s": res.progress,
          **extra, "metrics": res.metrics}, as_json=as_json, title=f"train-vae {model}")


def eval_vae(
    vae: Path = typer.Argument(..., help="A VAE artifact (gmmloco train-vae)."),
    dataset: Path = typer.Option(..., "--dataset", help="Dataset artifact to evaluate on (its valid split)."),
    plots: Path | None = typer.Option(None, "--plots", help="Folder for PNGs and metrics.json (default <vae>_plots/)."),
    set_eval: list[str] = typer.Option([], "--set", help="Override an eval.* key, e.g. --set eval.num_trajectories=50."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing metrics.json (and PNGs) in the plots folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Recompute a stored VAE's evaluation metrics and figures (loss curves from the artifact)."""
    from stages import artifact, config
    from stages.errors import UsageError, clip
    from stages.vae import kinds, run, store

    for s in set_eval:
        if not s.startswith("eval."):
            raise UsageError(f"eval-vae --set only takes eval.* keys, got {clip(s)}")
    plots_dir = _plots_dir(vae, plots)
    _check_plots(plots_dir, force, inputs={"VAE": vae, "--dataset": dataset}, outputs={})
    stored = store.read_vae(vae)
    if artifact.what_is(dataset) == "does not exist":
        from stages.errors import ArtifactError

        raise ArtifactError(f"dataset {dataset} does not exist")
    base = kinds.get(stored["model"]).default_config()
    cfg = config.merge(base, stored["manifest"].config)
    cfg = config.resolve(cfg, sets=set_eval)
    run.check_ranges(cfg, eval_only=True)
    hold(artifact.output_lock(plots_dir / "metrics.json"))
    out = run.Output(stored["model"], stored["model_config"], stored["params"], stored["norm"],
                   {k: float(v) for k, v in stored["stats"].items()}, stored["curves"], True, 0)
    metrics, plot = run.evaluate(out, cfg, dataset)
    extra = _write_outputs(stored["model"], cfg, stored["curves"], plot, {**metrics, "model_id": stored["model_id"]},
                           plots_dir)
    emit({"vae": str(vae), "model": stored["model"], "model_id": stored["model_id"], **extra, "metrics": metrics},
         as_json=as_json, title=f"eval-vae {stored['model']}")


def register(app: typer.Typer) -> None:
    app.command("train-vae")(train_vae)
    app.command("eval-vae")(eval_vae)
