"""``gmmloco gen-dataset``: Go2 reference walking motions from the gait -> MPC -> swing -> WBC stack."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import typer

from gmmloco_cli.common import emit, log, progress, warn


def gen_dataset(
    out: Path = typer.Option(..., "--out", "-o", help="Output dataset artifact (.h5)."),
    num_trajectories: int | None = typer.Option(None, "--num-trajectories", "-n", help="Trajectories to simulate [1000]."),
    duration: float | None = typer.Option(None, "--duration", help="Recorded seconds per trajectory [15]."),
    seed: int | None = typer.Option(None, "--seed", help="Base seed; trajectory i uses (seed, i) [0]."),
    workers: int | None = typer.Option(None, "--workers", "-j", help="Local worker processes; 0 = one per CPU [0]."),
    ray_address: str | None = typer.Option(
        None, "--ray-address", help="Run trajectories as Ray tasks: 'auto', 'local' or ray://host:port."
    ),
    backend: str | None = typer.Option(None, "--backend", help="Simulator: drake (default) or mujoco."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run (or extend a finished one)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output / discard an unfinished run."),
    config: Path | None = typer.Option(None, "--config", help="YAML/JSON config file (see `stages.dataset.defaults`)."),
    sets: list[str] | None = typer.Option(None, "--set", help="Override a config key: --set mpc.horizon=10."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Simulate the Go2 walking under random commands (thesis 3.1, Table A.1) and record a dataset."""
    from stages import artifact
    from stages import config as C
    from stages.dataset import generate
    from stages.dataset.defaults import default_config
    from stages.dataset.store import parts_dir

    artifact.check_io(inputs={"--config": config}, outputs={"--out": out},  # existence: generate.run (--resume)
                      folders={"the parts folder (--out with .parts)": artifact.Folder(parts_dir(out))})
    C.check_option("--num-trajectories", num_trajectories, ">= 1")
    C.check_option("--duration", duration, "> 0")
    C.check_option("--workers", workers, ">= 0")
    cfg = C.resolve(
        default_config(),
        config_file=config,
        sets=sets,
        options={
            "num_trajectories": num_trajectories,
            "duration": duration,
            "seed": seed,
            "workers": workers,
            "ray_address": ray_address,
            "backend": backend,
        },
    )
    generate.validate(cfg)
    n = int(cfg["num_trajectories"])
    log(f"gen-dataset: {n} trajectories of {cfg['duration']:g} s, backend {cfg['backend']}, seed {cfg['seed']} -> {out}")
    with progress() as prog:
        task = prog.task("trajectories", total=n)
        summary = generate.run(
            cfg, out, force=force, resume=resume,
            progress=lambda done, total, info: task.update(done, info),
            command=" ".join(shlex.quote(a) for a in ["gmmloco", *sys.argv[1:]]), warn=warn,
        )
    result = {k: summary[k] for k in (
        "out", "trajectories", "kept", "filtered", "filter_rate", "realtime_factor", "cpu_realtime_factor",
        "vel_rmse", "yaw_rate_rmse", "height_rmse", "slip_speed", "sole_slip_speed", "seconds",
    )}
    result["filtered_trajectories"] = summary["filtered_trajectories"]
    emit(result, as_json=as_json, title=f"dataset {out}")


def register(app: typer.Typer) -> None:
    app.command("gen-dataset")(gen_dataset)
