"""``gmmloco eval``: success rates over many seeds, sampled scenes and generated scene families.

Wiring only: parse options, expand ``--scenario`` x seeds into jobs (``stages.eval.jobs``), check the
first job's config, optionally write the scenes, call ``stages.eval.stage.run`` and print the aggregate.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import typer

from gmmloco_cli.common import emit, hold, log, progress
from stages.artifact import Folder, check_io, output_lock
from stages.shipped import DATASET, POLICY, shipped, vae_file

JSON_KEYS = ("runs", "successes", "success_rate", "success_ci95", "mean_goals_visited", "goals_total", "collision_rate",
             "hole_contact_rate", "fall_rate", "time_to_complete_s", "plan_seconds_p50", "plan_seconds_p95",
             "realtime_factor_total")


def _delay(delay: str) -> str:
    from stages.errors import UsageError

    if delay in ("auto", "realtime") or (delay.isdigit() and int(delay) >= 0):
        return delay
    raise UsageError(f"--delay takes a number of control steps >= 0 (e.g. 0, 7, 15), 'auto' or 'realtime', got {delay!r}")


def eval_cmd(
    scenario: str = typer.Option(..., "--scenario", help="A built-in scenario, a scenario file, or a family: random_obstacles, random_holes, random_mixed."),
    mpc: bool = typer.Option(False, "--mpc", help="Closed-loop MPC runs (else open loop: one plan, tracked to its end)."),
    seeds: str | None = typer.Option(None, "--seeds", help="Seeds, e.g. 0-19, 100-119 or 0-4,10 [0-9]. A seed draws the scene (sampled scenarios, families) and seeds the planner."),
    num: int | None = typer.Option(None, "--num", help="Seeds 0..N-1 (instead of --seeds)."),
    workers: int | None = typer.Option(None, "--workers", "-j", help="Local worker processes [one per CPU core]; with --ray-address local: the local Ray cluster's CPUs."),
    ray_address: str | None = typer.Option(None, "--ray-address", help="Run the runs as Ray tasks: 'auto', 'local' or ray://host:port."),
    planner_service: bool | None = typer.Option(None, "--planner-service/--no-planner-service", help="Plan every run's plans in this process (batched over the runs on a GPU) while the workers simulate on the CPU [on where a GPU is present or the CPU has at most 2 cores; docs/eval.md]."),
    delay: str = typer.Option("15", "--delay", help="MPC optimisation delay in control steps (0, 7, 15 ...), 'auto' (measured) or 'realtime' (as execute --realtime: wall-clock runs; give each its cores, e.g. --workers 1 on a small CPU)."),
    sets: list[str] = typer.Option([], "--set", help="Override a config key of every run, e.g. --set iterations=2 (repeatable)."),
    config_file: Path | None = typer.Option(None, "--config", help="YAML/JSON file overriding config keys of every run."),
    vae: str | None = typer.Option(None, "--vae", help="autoregressive, autoregressive-nocontact, spline or a VAE artifact path [as execute]."),
    policy: Path | None = typer.Option(None, "--policy", help=f"Policy artifact [{POLICY}]."),
    start: str = typer.Option("standing", "--start", help="standing, or dataset: a random dataset state per seed (as plan --eval)."),
    dataset: Path | None = typer.Option(None, "--dataset", help=f"Dataset artifact for --start dataset [{DATASET}]."),
    duration: float | None = typer.Option(None, "--duration", help="Seconds per run [open loop: the plan's length; MPC: the scenario's]."),
    family_sets: list[str] = typer.Option([], "--family-set", help="A family parameter, e.g. --family-set obstacles_max=5 (repeatable; see docs/scenarios.md)."),
    out: Path | None = typer.Option(None, "--out", help="Evaluation artifact [runs/eval-<scenario>-<mode>.h5]; the summary and grid go next to it (.md, .png)."),
    resume: bool = typer.Option(False, "--resume", help="Keep the finished runs of an interrupted (or finished) eval with the same settings; run the rest."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs and discard finished runs."),
    rollouts: Path | None = typer.Option(None, "--rollouts", help="Also keep each run's rollout artifact as DIR/seedNNNNN.h5 (for bench/rollout_report.py)."),
    write_scene: Path | None = typer.Option(None, "--write-scene", help="Also write each seed's scene as a scenario YAML into this folder (replay with plan/execute --scenario FILE)."),
    scenes_only: bool = typer.Option(False, "--scenes-only", help="With --write-scene: write the scenes and stop."),
    as_json: bool = typer.Option(False, "--json", help="Print the aggregate as one JSON object."),
) -> None:
    """Run execute over many seeds (and sampled or generated scenes) and report success rates."""
    from stages.errors import UsageError
    from stages.eval import jobs as J
    from stages.eval import runner
    from stages.eval import stage as S
    from stages.plan.scenario import parse_scenario

    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    if workers is not None and ray_address not in (None, "local"):
        raise UsageError("--workers sets local processes (or the CPUs of --ray-address local); a Ray cluster sizes itself")
    if duration is not None and not duration > 0:
        raise UsageError(f"--duration must be > 0 s, got {duration}")
    if scenes_only and write_scene is None:
        raise UsageError("--scenes-only needs --write-scene DIR")
    mode = "mpc" if mpc else "open_loop"
    settings = {**runner.default_settings(), "mode": mode, "delay": _delay(delay), "sets": list(sets),
                "config_file": str(config_file) if config_file else None, "vae": vae,
                "policy": str(policy) if policy else None, "dataset": str(dataset) if dataset else None,
                "duration_s": duration, "rollouts": str(rollouts) if rollouts else None}
    target = J.resolve_target(scenario, family_sets)
    seed_list = J.parse_seeds(seeds, num)
    out = out or Path("runs") / f"eval-{target.stem}-{mode}.h5"
    inputs = {"--scenario": target.scenario.source if target.scenario is not None else None, "--config": config_file,
              "--policy": policy or shipped(POLICY), "--vae": vae_file(vae) if vae else None,
              "--dataset": dataset or shipped(DATASET)}
    scene_dir = {"--write-scene": Folder(write_scene, (f"{target.stem}-seed*.yaml",))} if write_scene else {}
    if scenes_only:
        check_io(inputs=inputs, folders=scene_dir)
    else:
        hold(output_lock(*S.outputs(out).values()))
        S.check_outputs(out, resume=resume, force=force, rollouts=rollouts, inputs=inputs, folders=scene_dir)
    jobs = J.expand(target, seed_list, mode=mode, start=start, dataset=dataset or shipped(DATASET))
    first = jobs[0]
    runner.resolve(parse_scenario(first.scenario, f"{target.name} seed {first.seed}"), first.seed, first.start, settings)
    if write_scene is not None:
        replay = _replay_args(settings)
        for j in jobs:
            J.write_scene(j, write_scene, target.stem, mode=mode, replay_args=replay, force=force)
        log(f"eval: wrote {len(jobs)} scenes to {write_scene}/")
        if scenes_only:
            emit({"scenes": len(jobs), "folder": str(write_scene)}, as_json=as_json, title="eval --scenes-only")
            return
    n_workers = min(workers or runner.cpu_count(), len(jobs))
    where = f"Ray ({ray_address})" if ray_address else f"{n_workers} local worker(s)"
    if (runner.service_default() if planner_service is None else planner_service) and len(jobs) > 1 and (
            ray_address or n_workers > 1):
        where += " planning on a planner service in this process"
    log(f"eval: {target.name} ({mode}), {len(jobs)} seeds ({seed_list[0]}..{seed_list[-1]}), {where} -> {out}")
    command = " ".join(shlex.quote(a) for a in ["gmmloco", *sys.argv[1:]])
    with progress() as pr:
        task = pr.task("runs", total=len(jobs))
        res = S.run(target, jobs, settings, out, workers=workers, ray_address=ray_address, resume=resume, force=force,
                    progress=lambda done, total, info: task.update(done, info), command=command,
                    planner_service=planner_service)
    agg = res["aggregate"]
    result = {k: agg[k] for k in JSON_KEYS}
    result.update({k: v for k, v in agg.items() if k not in result})
    result.update({k: res[k] for k in ("reused", "ran", "wall_seconds", "out", "summary", "plot", "planner_service")})
    result["target"] = target.name
    emit(result, as_json=as_json, title=f"eval {target.name} ({mode})")


def _replay_args(settings: dict) -> str:
    """The execute options that reproduce an eval run (for the header of written scenes)."""
    args = []
    if settings["mode"] == "mpc":
        args += ["--realtime"] if settings["delay"] == "realtime" else ["--delay", settings["delay"]]
    for k, opt in (("vae", "--vae"), ("policy", "--policy"), ("duration_s", "--duration")):
        if settings[k] is not None:
            args += [opt, str(settings[k])]
    for s in settings["sets"]:
        args += ["--set", s]
    return " ".join(shlex.quote(a) for a in args)


def register(app: typer.Typer) -> None:
    app.command("eval")(eval_cmd)
