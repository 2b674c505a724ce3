"""``gmmloco eval-policy``: track held-out dataset references with a policy in CPU MuJoCo (sim-to-sim)."""

from __future__ import annotations

from pathlib import Path

import typer

from gmmloco_cli.common import emit, progress


def eval_policy(
    policy: Path = typer.Option(..., "--policy", help="Policy artifact (gmmloco train-policy)."),
    dataset: Path = typer.Option(..., "--dataset", help="Dataset artifact; its references are tracked."),
    num: int | None = typer.Option(None, "--num", help="Track at most this many references (all of the split)."),
    pushes: bool = typer.Option(False, "--pushes", help="Apply the training pushes (half-sine, up to 1.5 m/s)."),
    split: str = typer.Option("valid", "--split", help="Dataset split: valid (held out), train or all."),
    model: str = typer.Option("scene", "--model", help="scene (go2.xml, torque motors) or scene_mjx (the training model)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the pushes."),
    as_json: bool = typer.Option(False, "--json", help="Print the result (with per-episode rows) as one JSON object."),
) -> None:
    """Sim-to-sim tracking errors and survival of a policy on dataset references."""
    import time

    from stages.config import check_option
    from stages.dataset.layout import open_dataset
    from stages.errors import UsageError
    from stages.limits import SEED_RULE
    from stages.policy import evaluate, reference, store

    check_option("--num", num, ">= 1")
    check_option("--seed", seed, SEED_RULE)
    if model not in ("scene", "scene_mjx"):
        raise UsageError(f"--model must be scene or scene_mjx, got {model!r}")
    if split not in ("valid", "train", "all"):
        raise UsageError(f"--split must be valid, train or all, got {split!r}")
    pol = store.load_policy(policy)
    with open_dataset(dataset) as ds:
        names = ds.names(split)[: num or None]
        refs = [(n, reference.from_dataset(ds.load(n), ds.dt)) for n in names]
    if not refs:
        raise UsageError(f"{dataset} has no trajectories in split {split!r}")
    t0 = time.monotonic()
    with progress() as prog:
        task = prog.task("eval-policy", total=len(refs))

        def on_episode(name: str, row: dict) -> None:
            task.advance(1, f"{name}: {'fell' if row['fell'] else 'ok'}, xy {row['base_xy_err']:.3f} m")

        result = evaluate.run(pol, refs, model=model, pushes=pushes, seed=seed, progress=on_episode)
    result["seconds"] = round(time.monotonic() - t0, 1)
    result["policy"] = str(policy)
    result["dataset"] = str(dataset)
    if not as_json:
        result = {k: v for k, v in result.items() if k != "per_episode"}
    emit(result, as_json=as_json, title="eval-policy")


def register(app: typer.Typer) -> None:
    app.command("eval-policy")(eval_policy)
