"""``gmmloco train-policy``: train the RL tracking policy (MJX + Brax PPO) on a dataset's references."""

from __future__ import annotations

from pathlib import Path

import typer

from gmmloco_cli.common import emit, hold, log, progress


def train_policy(
    dataset: Path = typer.Option(..., "--dataset", help="Dataset artifact (its train split are the references)."),
    out: Path = typer.Option(..., "--out", help="Policy artifact to write (also the checkpoint, rewritten after every evaluation)."),
    timesteps: int | None = typer.Option(None, "--timesteps", help="Env steps to train in this run (ppo.num_timesteps)."),
    num_envs: int | None = typer.Option(None, "--num-envs", help="Parallel environments (ppo.num_envs, 4096)."),
    seed: int | None = typer.Option(None, "--seed", help="Seed (seed, 0)."),
    config_file: Path | None = typer.Option(None, "--config", help="YAML/JSON file overriding the default config."),
    sets: list[str] | None = typer.Option(None, "--set", help="Override one config key, e.g. --set ppo.learning_rate=1e-4."),
    resume: Path | None = typer.Option(None, "--resume", help="Continue from this policy artifact (its config is the base)."),
    references: list[Path] | None = typer.Option(
        None, "--references", help="Also train on planned trajectories: rollout artifacts (execute, eval --rollouts) or "
        "plan artifacts, files or folders; they make dataset.planned_share of the references. With --resume: fine-tuning."),
    time_limit: float | None = typer.Option(None, "--time-limit", help="Stop after the first evaluation past this many seconds."),
    plot: Path | None = typer.Option(None, "--plot", help="Training-curve PNG (OUT stem + _curves.png); skipped without matplotlib."),
    force: bool = typer.Option(False, "--force", help="Overwrite --out if it exists."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Train the tracking policy with PPO in MJX (thesis 3.3); resumable, with progress and checkpoints."""
    import time

    from stages import artifact
    from stages import config as C
    from stages.errors import UsageError
    from stages.limits import SEED_RULE
    from stages.policy import config as PC
    from stages.policy import planned, reference, store, train

    C.check_option("--time-limit", time_limit, "> 0")
    C.check_option("--timesteps", timesteps, ">= 1")
    C.check_option("--num-envs", num_envs, ">= 1")
    C.check_option("--seed", seed, SEED_RULE)
    t0 = time.monotonic()
    resumed = None
    base = PC.default_config()
    if resume is not None:
        resumed = store.load_output(resume)
        base = C.merge(base, resumed.config)
    cfg = C.resolve(base, config_file=config_file, sets=sets,
                    options={"ppo.num_timesteps": timesteps, "ppo.num_envs": num_envs, "seed": seed})
    PC.validate(cfg)
    PC.check_ranges(cfg)
    if resumed is not None:
        for key in ("network",):
            if cfg[key] != C.merge(PC.default_config(), resumed.config)[key]:
                raise UsageError(f"--resume: {key} differs from the resumed policy's; keep it or train from scratch")
        if cfg["env"]["lookahead"] != resumed.config["env"]["lookahead"]:
            raise UsageError("--resume: env.lookahead differs from the resumed policy's (observation size)")
    in_place = resume is not None and Path(resume).resolve() == Path(out).resolve()
    png = plot if plot is not None else out.with_name(out.stem + "_curves.png")
    artifact.check_output(out, force or in_place)
    artifact.check_io(inputs={"--dataset": dataset, "--config": config_file, "--resume": resume, "--references": references},
                      outputs={"--out": out, "--plot" if plot is not None else "the curve plot (<out>_curves.png)": png},
                      same=[("--resume", "--out")])
    hold(artifact.output_lock(out, png))
    resume_sha = artifact.sha256_file(resume) if resume is not None else None

    ds = cfg["dataset"]
    refs, _ = reference.load_references(dataset, ds["split"], ds["max_trajectories"])
    what = f"{len(refs)} references ({ds['split']})"
    ref_inputs: dict[str, Path] = {}
    if references:
        files = planned.expand(references)
        planned_refs, _ = planned.load_planned(files, ds["chunk_steps"], cfg["env"]["min_episode_steps"])
        n = len(refs)
        refs = planned.mix(refs, planned_refs, ds["planned_share"])
        what += (f" + {len(planned_refs)} planned pieces from {len(files)} artifact(s), "
                 f"each {(len(refs) - n) // len(planned_refs)} times")
        ref_inputs = {f"references/{i}": f for i, f in enumerate(files)}
    bank = reference.stack(refs)
    log(f"train-policy: {what}, {cfg['ppo']['num_envs']} envs, "
        f"{cfg['ppo']['num_timesteps']:,} env steps" + (f", resuming {resume} at {resumed.env_steps:,}" if resumed else ""))

    def save(output: train.TrainOutput) -> None:
        if resume_sha is not None:
            output.metrics["resumed_from_sha256"] = resume_sha
        output.metrics["references"] = len(refs)
        store.save_policy(out, output, inputs={"dataset": dataset, **ref_inputs}, force=True)

    start = resumed.env_steps if resumed else 0
    with progress() as prog:
        task = prog.task("train-policy", total=cfg["ppo"]["num_timesteps"])

        def on_progress(step: int, point: dict[str, float]) -> None:
            parts = [f"return {point.get('eval.episode_reward', float('nan')):.1f}"]
            if "training.sps" in point:
                parts.append(f"{point['training.sps']:,.0f} steps/s")
            for k, label in (("fall_rate", "falls"), ("base_xy_err_m", "xy"), ("base_angle_err_rad", "ang"),
                             ("feet_err_m", "feet")):
                if k in point:
                    parts.append(f"{label} {point[k]:.3f}")
            task.update(step - start, ", ".join(parts))

        result = train.run(cfg, bank, progress=on_progress, checkpoint=save, resume=resumed, time_limit=time_limit)
    save(result)
    try:
        from stages.policy.plot import plot_curves

        plot_curves(result.curves, png, title=f"{out.name}: {result.env_steps:,} env steps")
    except ImportError:
        log("matplotlib is not installed: no curve plot (draw it later with python -m stages.policy.plot)")
        png = None
    m = result.metrics
    emit({
        "out": str(out),
        "plot": str(png) if png else None,
        "references": len(refs),
        "env_steps_total": m["env_steps_total"],
        "env_steps_this_run": m["env_steps_this_run"],
        "seconds": round(time.monotonic() - t0, 1),
        "train_env_steps_per_s": m.get("train_env_steps_per_s"),
        "wall_env_steps_per_s": m.get("wall_env_steps_per_s"),
        "eval_return": m.get("eval_return"),
        "eval_episode_length": m.get("eval_episode_length"),
        "eval_fall_rate": m.get("eval_fall_rate"),
        "base_xy_err_m": m.get("eval_base_xy_err_m"),
        "base_angle_err_rad": m.get("eval_base_angle_err_rad"),
        "feet_err_m": m.get("eval_feet_err_m"),
        "contact_match": m.get("eval_contact_match"),
        "stopped_by_time_limit": m["stopped_by_time_limit"],
        "invocations": m["invocations"],
    }, as_json=as_json, title="train-policy")


def register(app: typer.Typer) -> None:
    app.command("train-policy")(train_policy)
