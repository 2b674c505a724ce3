"""``gmmloco plan``: GMMVI trajectory optimisation in a VAE latent space (thesis 3.4, 4.3).

Wiring only: parse options, load scenario / VAE / start state, resolve the config, call
``stages.plan.stage.run`` (or ``stages.plan.evaluate.evaluate`` with --eval), save and print.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from gmmloco_cli.common import cell, emit, hold, log, progress
from stages.shipped import DATASET, shipped, vae_path


def load_vae(path: Path):
    """The LatentModel of a VAE artifact (tests may patch this)."""
    from stages.vae import load_latent_model

    return load_latent_model(path)


def vae_choice(vae: str | None, scenario_vae: str | None, config_file: Path | None, sets: list[str]) -> str:
    """The VAE to plan with: --vae, else the config's ``vae`` key (--set before --config), else the
    scenario's, else autoregressive. A config ``vae`` that --vae overrides gets a note."""
    from stages import config as C
    from stages.errors import UsageError, clip

    given = [(f"--set vae={v}" if src == "set" else f"vae: {v} in {config_file}", v)
             for src, cfg in (("set", C.parse_set(sets)), ("file", C.load_file(config_file) if config_file else {}))
             if (v := cfg.get("vae")) is not None]
    for _, v in given:
        if not isinstance(v, str) or not v:
            raise UsageError(f"config key 'vae' must be a VAE name or artifact path (a string), got {clip(v)}")
    if vae is not None:
        for what, v in given:
            if v != vae:
                log(f"note: --vae {vae} overrides {what}")
        return vae
    return given[0][1] if given else (scenario_vae or "autoregressive")


def _list(as_json: bool) -> None:
    from stages.plan.scenario import builtin_paths, load_scenario_file

    rows = []
    for stem, p in builtin_paths().items():
        sc = load_scenario_file(p)
        rows.append({"id": stem, "name": sc.name, "thesis": sc.thesis, "horizon_s": sc.horizon_s,
                     "iterations": sc.iterations, "obstacles": len(sc.circles) + len(sc.rectangles),
                     "step_obstacles": len(sc.step_circles) + len(sc.step_rectangles),
                     "goals": len(sc.goal_sequence) or int(sc.goal_end is not None) + int(sc.goal_mid is not None),
                     "file": str(p), "description": sc.description})
    if as_json:
        emit({"scenarios": rows}, as_json=True)
        return
    from rich.table import Table

    from gmmloco_cli.common import out_console

    t = Table(title="built-in scenarios (examples/scenarios)", title_justify="left")
    for col in ("id", "name", "thesis", "horizon_s", "iterations", "obstacles", "step_obstacles", "goals"):
        t.add_column(col)
    for r in rows:
        t.add_row(*(cell(json.dumps(r[c]) if isinstance(r[c], dict) else str(r[c])) for c in
                    ("id", "name", "thesis", "horizon_s", "iterations", "obstacles", "step_obstacles", "goals")))
    out_console.print(t)


def plan(
    scenario: str | None = typer.Option(None, "--scenario", help="Built-in scenario id/name (see --list-scenarios) or a scenario file."),
    vae: str | None = typer.Option(None, "--vae", help="autoregressive, autoregressive-nocontact, spline (the shipped artifacts/vae-ar.h5, vae-ar-nocontact.h5, vae-spline.h5) or a VAE artifact path (default: the scenario's, else autoregressive)."),
    horizon: float | None = typer.Option(None, "--horizon", help="Planning horizon in seconds (default: the scenario's, else 6)."),
    iterations: int | None = typer.Option(None, "--iterations", help="GMMVI iterations (default: the scenario's for the VAE kind)."),
    components: int | None = typer.Option(None, "--components", help="GMM components K (default 5)."),
    samples: int | None = typer.Option(None, "--samples", help="Samples per component per iteration (default 50)."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the GMM initialisation and sampling (default 0)."),
    start: str | None = typer.Option(None, "--start", help="standing, or dataset:NAME:STEP (a dataset state, placed at the scenario's start)."),
    dataset: Path | None = typer.Option(None, "--dataset", help=f"Dataset artifact for --start dataset:... and --eval (default {DATASET})."),
    config_file: Path | None = typer.Option(None, "--config", help="YAML/JSON file overriding plan config keys."),
    sets: list[str] = typer.Option([], "--set", help="Override a config key, e.g. --set weights.goal_pos_end=20000 (repeatable)."),
    out: Path | None = typer.Option(None, "--out", help="Plan artifact to write (default plan.h5); with --eval: a JSON summary (optional)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    plot: Path | None = typer.Option(None, "--plot", help="Write a top-view PNG (Fig. 20 style; Fig. 19 style with --eval)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
    list_scenarios: bool = typer.Option(False, "--list-scenarios", help="List the built-in scenarios and exit."),
    replot: Path | None = typer.Option(None, "--replot", help="Draw --plot PNG from an existing plan artifact instead of planning."),
    eval_starts: int | None = typer.Option(None, "--eval", help="Evaluate like thesis 4.3: N start states x goals x seeds."),
    eval_goals: int = typer.Option(2, "--eval-goals", help="Goals sampled per start state (--eval)."),
    eval_seeds: int = typer.Option(2, "--eval-seeds", help="GMM seeds per configuration (--eval)."),
) -> None:
    """Optimise a reference trajectory for a scenario with GMMVI over a VAE latent space."""
    from stages.errors import UsageError

    if list_scenarios:
        _list(as_json)
        return
    if replot is not None:
        _replot(replot, plot, force, as_json)
        return
    if scenario is None:
        raise UsageError("--scenario is required (a built-in id such as wall_gap, or a file); see --list-scenarios")
    from stages import artifact, limits
    from stages import config as C
    from stages.plan import stage
    from stages.plan.scenario import load_scenario

    for name, value, rule in (("--horizon", horizon, f"(0, {limits.MAX_HORIZON_S:g}]"),
                              ("--iterations", iterations, f"int [1, {limits.MAX_ITERATIONS}]"),
                              ("--components", components, f"int [1, {limits.MAX_COMPONENTS}]"),
                              ("--samples", samples, f"int [2, {limits.MAX_SAMPLES}]"),
                              ("--seed", seed, limits.SEED_RULE), ("--eval", eval_starts, ">= 1"),
                              ("--eval-goals", eval_goals, ">= 1"), ("--eval-seeds", eval_seeds, ">= 1")):
        C.check_option(name, value, rule)
    sc = load_scenario(scenario)  # the scene is checked there (goals, start and goals clear of the obstacles)
    if eval_starts is None:
        out = out or Path("plan.h5")
    vae_file, vae_label = vae_path(vae_choice(vae, sc.vae, config_file, sets))
    ds = dataset if dataset is not None else shipped(DATASET)
    artifact.check_io(inputs={"--scenario": sc.source, "--config": config_file, "--vae": vae_file, "--dataset": ds},
                      outputs={"--out": out, "--plot": plot}, force=force)
    hold(artifact.output_lock(out, plot))
    model = load_vae(vae_file)
    options = {"horizon_s": horizon, "iterations": iterations, "components": components, "samples": samples,
               "seed": seed, "vae": vae_label}
    cfg = stage.resolve_config(sc, model.kind, config_file=config_file, sets=sets, options=options)
    if eval_starts is not None:
        _evaluate(cfg, model, sc, eval_starts, eval_goals, eval_seeds, ds, out, plot, force, as_json, vae_label, vae_file)
        return

    from stages.plan.start import make_start

    spec = start or "standing"
    if start is None and sc.start_pose == "dataset":
        raise UsageError(f"scenario {sc.name} starts from a dataset state: pass --start dataset:NAME:STEP")
    start_state, start_info = make_start(spec, sc.start_xy, sc.start_yaw, ds if spec != "standing" else None)
    log(f"plan: {sc.name} with {vae_label} ({model.kind}), {cfg['horizon_s']} s, {cfg['iterations']} iterations, "
        f"{cfg['components']} x {cfg['samples']} samples")
    with progress() as pr:
        # elapsed time only, no per-iteration callback: JAX never writes a program with a host callback to
        # its persistent compilation cache, and with one every `gmmloco plan` compiled its planner again
        pr.task(f"compile + optimise ({cfg['iterations']} iterations, polish)", total=None)
        result = stage.run(cfg, {"model": model, "scenario": sc, "start": start_state})
    inputs = {"vae": vae_file}
    if start_info.get("dataset"):
        inputs["dataset"] = start_info["dataset"]
    manifest = artifact.make_manifest("plan", config=cfg, seed=cfg["seed"], inputs=inputs)
    vae_info = {"kind": model.kind, "model_id": getattr(model, "model_id", ""), "path": str(vae_file)}
    extra = {"out": str(out), "start": start_info, "vae_model_id": vae_info["model_id"],
             "compilations": result.planner.num_compilations}
    manifest.metrics.update({"start": start_info, "vae_model_id": vae_info["model_id"]})
    stage.write_plan(out, result, manifest, force=force, vae_info=vae_info)
    if plot is not None:
        from stages.plan.plot import plot_plan

        r = result.result
        plot_plan(plot, sc, r.best_abs, r.sample_abs, r.component_abs, result.metrics["component_weights"],
                  start_state.base_pos[:2], title=f"{sc.name} - {vae_label}, {cfg['horizon_s']} s, "
                  f"{cfg['iterations']} it, best reward {result.metrics['best_reward']:.4g}", force=force)
        extra["plot"] = str(plot)
    emit(stage.json_result(result, vae_label, extra), as_json=as_json, title=f"plan {sc.name}")


def _replot(path: Path, plot: Path | None, force: bool, as_json: bool) -> None:
    import numpy as np

    from stages.errors import ArtifactError, UsageError
    from stages.plan.plot import plot_plan
    from stages.plan.scenario import parse_scenario
    from stages.plan.stage import read_plan

    if plot is None:
        raise UsageError("--replot needs --plot PNG (the file to draw)")
    from stages.artifact import check_io, output_lock

    check_io(inputs={"--replot": path}, outputs={"--plot": plot}, force=force)
    hold(output_lock(plot))
    p = read_plan(path)
    try:
        sc = parse_scenario(p["scenario"], f"{path}:scenario")
    except UsageError as exc:  # the plan's own scenario: a bad input artifact, not a bad option
        raise ArtifactError(f"{path} holds no readable scenario ({exc}); plan again with `gmmloco plan`") from None
    m = p["manifest"].metrics
    weights = np.exp(p["gmm"]["log_weights"])
    plot_plan(plot, sc, p["best_abs"], p["samples"], p["components"]["abs"], weights, p["start"].base_pos[:2],
              title=f"{sc.name} - {p['attrs'].get('vae_kind', '')}, {m.get('horizon_s')} s, {m.get('iterations')} it, "
              f"best reward {m.get('best_reward', float('nan')):.4g}", force=force)
    emit({"plan": str(path), "plot": str(plot), "scenario": sc.name}, as_json=as_json, title="plan --replot")


def _evaluate(cfg, model, sc, n, goals, seeds, dataset, out, plot, force, as_json, vae_label, vae_path) -> None:
    from stages import artifact
    from stages.plan.evaluate import evaluate

    log(f"plan --eval: {sc.name} with {vae_label}, {n} starts x {goals} goals x {seeds} seeds")
    with progress() as pr:
        task = pr.task("evaluate", total=n * goals * seeds)
        summary, runs = evaluate(cfg, model, sc, starts=n, goals=goals, seeds=seeds, dataset=dataset,
                                 seed=cfg["seed"], progress=lambda done, total: task.update(done))
    summary.update({"vae": vae_label, "horizon_s": cfg["horizon_s"], "iterations": cfg["iterations"]})
    if plot is not None:
        from stages.plan.plot import plot_eval

        plot_eval(plot, runs, title=f"{sc.name} - {vae_label}, {cfg['horizon_s']} s, {len(runs)} runs", force=force)
        summary["plot"] = str(plot)
    if out is not None:
        keep = ("start", "start_xy", "goal_end", "goal_mid", "seed", "plan_seconds", "iterations_per_second",
                "final_common_reward", "goal_error_m", "start_mismatch", "obstacle_violation_steps",
                "step_obstacle_violation_steps", "component_weights")
        doc = {"summary": summary, "config": cfg, "vae": str(vae_path),
               "runs": [{k: r[k] for k in keep} for r in runs]}
        with artifact.atomic_path(out, force=force) as tmp:
            tmp.write_text(json.dumps(doc, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
        summary["out"] = str(out)
    emit(summary, as_json=as_json, title=f"plan --eval {sc.name}")


def register(app: typer.Typer) -> None:
    app.command("plan")(plan)
