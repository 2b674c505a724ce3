"""``gmmloco execute``: run plans with the tracking policy in CPU MuJoCo, open loop or as closed-loop MPC.

Wiring only: parse options, load scenario / policy / VAE / plan, resolve configs, call
``stages.execute.run``, save the rollout artifact, plots and video, print the result.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import typer

from gmmloco_cli.common import emit, log, progress
from stages.shipped import DATASET, POLICY, shipped, vae_path
from stages.shipped import policy_path as resolve_policy

JSON_KEYS = ("scenario", "mode", "duration_s", "goals_reached", "goals_total", "fell", "collisions",
             "step_obstacle_contacts", "base_pos_err_m", "base_angle_err_rad", "feet_err_m", "replans",
             "mean_plan_seconds", "realtime_factor")


def _parse_delay(delay: str) -> int:
    from stages.errors import UsageError

    if delay == "auto":
        return -1
    try:
        d = int(delay)
    except ValueError:
        d = -2
    if d < 0:
        raise UsageError(f"--delay takes a number of control steps >= 0 (e.g. 0, 7, 15) or 'auto', got {delay!r}")
    return d


def execute(
    scenario: str = typer.Option(..., "--scenario", help="Built-in scenario id/name (gmmloco plan --list-scenarios) or a scenario file."),
    mpc: bool = typer.Option(False, "--mpc", help="Closed-loop MPC: replan every 1 s from the current state (thesis 4.4)."),
    plan_path: Path | None = typer.Option(None, "--plan", help="Track this plan artifact (open loop) instead of planning; with --mpc: the first plan."),
    policy_path: Path | None = typer.Option(None, "--policy", help=f"Policy artifact [{POLICY}]."),
    vae: str | None = typer.Option(None, "--vae", help="autoregressive, autoregressive-nocontact, spline or a VAE artifact path [MPC: autoregressive-nocontact; open loop: the scenario's]."),
    delay: str = typer.Option("15", "--delay", help="MPC optimisation delay in control steps (0, 7, 15 ...) or 'auto' (measured)."),
    no_match_old_ref: bool = typer.Option(False, "--no-match-old-ref", help="MPC: switch off the match-old-reference reward."),
    replan_on_goal: bool = typer.Option(False, "--replan-on-goal", help="MPC: also replan as soon as a goal is reached (not only every 1 s)."),
    duration: float | None = typer.Option(None, "--duration", help="Seconds to run [open loop: the plan's length; MPC: the scenario's]."),
    iterations: int | None = typer.Option(None, "--iterations", help="GMMVI iterations per plan [open loop: the scenario's; MPC: 70]."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the planner (and pushes) [0]."),
    start: str | None = typer.Option(None, "--start", help="standing, or dataset:NAME:STEP (a dataset state placed at the scenario's start)."),
    dataset: Path | None = typer.Option(None, "--dataset", help=f"Dataset artifact for --start dataset:... [{DATASET}]."),
    pushes: bool = typer.Option(False, "--pushes", help="Push the robot as in training (Table A.7)."),
    sets: list[str] = typer.Option([], "--set", help="Override a plan config key, e.g. --set weights.goal_pos_end=2e4 (repeatable)."),
    out: Path | None = typer.Option(None, "--out", help="Rollout artifact [runs/<scenario>-<mode>-<time>.h5]."),
    video: Path | None = typer.Option(None, "--video", help="Also render an MP4 (offscreen, MUJOCO_GL=egl)."),
    plot: Path | None = typer.Option(None, "--plot", help="Top-view PNG [next to --out]; tracking errors go to <plot>-errors.png."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Walk the Go2 through a scenario: plan (or load a plan), track it with the policy, report and plot."""
    from gmmloco_cli.plan import load_vae
    from stages import artifact
    from stages.config import merge
    from stages.errors import ArtifactError
    from stages.execute import run as X
    from stages.plan import stage
    from stages.plan.scenario import load_scenario
    from stages.plan.start import make_start

    sc = load_scenario(scenario)
    mode = "mpc" if mpc else "open_loop"
    d = _parse_delay(delay)
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    stem = sc.raw.get("name", sc.name).lower().replace(" ", "_")
    out = out or Path("runs") / f"{stem}-{mode}-{stamp}.h5"
    plot = plot or out.with_suffix(".png")
    err_plot = plot.with_name(plot.stem + "-errors.png")
    for p in (out, plot, err_plot, video):
        if p is not None:
            artifact.check_output(p, force)

    policy_file = resolve_policy(policy_path)
    from stages.policy.store import load_policy

    policy = load_policy(policy_file)

    plan = None
    if plan_path is not None:
        plan = stage.read_plan(plan_path)
    vae_choice = vae or ("autoregressive-nocontact" if mpc else (sc.vae or "autoregressive"))
    need_vae = mpc or plan is None
    vae_file = model = None
    if need_vae or vae is not None:
        vae_file, vae_label = vae_path(vae_choice)
        model = load_vae(vae_file)
        if plan is not None:
            pid, mid = plan["attrs"].get("vae_model_id", ""), getattr(model, "model_id", "")
            if pid and mid and pid != mid:
                raise ArtifactError(f"{plan_path} was planned with VAE {plan['attrs'].get('vae_path', '?')} (model id {pid}); "
                                    f"--vae {vae_choice} is model {mid}: pass the VAE the plan was made with")
    cfg = merge(X.default_config(), {"mode": mode, "seed": seed or 0, "pushes": pushes, "duration_s": duration or 0.0,
                                     "mpc": {"delay": d, "match_old_ref": not no_match_old_ref, "replan_on_goal": replan_on_goal,
                                             **({"iterations": iterations} if iterations else {})}})
    X.check_config(cfg)
    ds = dataset if dataset is not None else shipped(DATASET)

    inputs = {"policy": policy_file}
    if vae_file is not None:
        inputs["vae"] = vae_file
    if plan_path is not None:
        inputs["plan"] = plan_path
    joint0 = None
    spec = start or "standing"
    if plan is not None:
        start_state = plan["start"]
    else:
        start_state, info = make_start(spec, sc.start_xy, sc.start_yaw, ds if spec != "standing" else None)
        if spec != "standing":
            inputs["dataset"] = ds
            joint0 = _dataset_joints(ds, spec)
    with progress() as pr:
        if mode == "open_loop":
            secs = 0.0
            if plan is None:
                pcfg = stage.resolve_config(sc, model.kind, sets=sets, options={"iterations": iterations, "seed": seed})
                log(f"execute: planning {sc.name} ({pcfg['horizon_s']} s, {pcfg['iterations']} iterations) with {vae_label}")
                res = stage.run(pcfg, {"model": model, "scenario": sc, "start": start_state})
                plan_abs, secs = res.result.best_abs, res.metrics["plan_seconds"]
            else:
                plan_abs = plan["best_abs"]
                pcfg = {}
            result = X.run_open_loop(policy, sc, start_state, plan_abs, cfg, joint_pos0=joint0, plan_seconds=secs, progress=pr)
        else:
            from stages.plan.planner import Planner

            m = cfg["mpc"]
            pcfg = stage.resolve_config(sc, model.kind, sets=sets,
                                        options={"horizon_s": m["horizon_s"], "iterations": m["iterations"], "seed": seed})
            planner = Planner(model, stage.planner_spec(pcfg, model.kind, stage.horizon_steps(pcfg, model.dt)))
            log(f"execute --mpc: {sc.name}, {vae_label}, horizon {pcfg['horizon_s']} s, {pcfg['iterations']} iterations, "
                f"delay {delay}, match-old-ref {'on' if m['match_old_ref'] else 'off'} (compiling the planner once)")
            result = X.run_mpc(policy, sc, start_state, planner, pcfg, cfg, joint_pos0=joint0, progress=pr)
        manifest = artifact.make_manifest("rollout", config={"execute": cfg, "plan": pcfg}, seed=cfg["seed"], inputs=inputs)
        from stages.execute.store import write_rollout

        write_rollout(out, result, manifest, sc.raw, force=force)
        _plots(result, plot, err_plot, sc.name, force)
        res = {k: result.metrics.get(k) for k in JSON_KEYS}
        res.update({k: v for k, v in result.metrics.items() if k not in res})
        res.update({"out": str(out), "plot": str(plot), "errors_plot": str(err_plot)})
        if video is not None:
            from stages.execute.render import render_video

            plans = _plan_paths(result)
            render_video(result.model, result.log["qpos"], video, plans=plans[0], plan_feet=plans[1], force=force, progress=pr)
            res["video"] = str(video)
    if mode == "mpc" and d >= 0 and res.get("mean_plan_seconds", 0) > d * 0.02 + 1e-9 and not as_json:
        log(f"note: planning took {res['mean_plan_seconds'] * 1000:.0f} ms on average, longer than the simulated delay "
            f"of {d} steps ({d * 20} ms); --delay auto uses the measured time")
    emit(res, as_json=as_json, title=f"execute {sc.name} ({mode})")


def _dataset_joints(ds: Path, spec: str):
    """Joint angles of a dataset start state (so the simulated robot starts exactly there)."""
    from stages.dataset.layout import open_dataset
    from stages.plan.start import parse_start

    _, name, step = parse_start(spec)
    with open_dataset(ds) as d:
        return d.load(name, ("joint_pos",))["joint_pos"][step]


def _plan_paths(result):
    """Per control step, the base path and contact-feet points of the plan being tracked (for the video)."""
    import numpy as np

    idx = result.log["plan_index"]
    paths, feet = [], []
    for k in idx:
        r = result.replans[min(int(k), len(result.replans) - 1)]
        paths.append(r.plan_base_pos)
        f = np.array(r.plan_feet_pos, dtype=float)
        f[r.plan_contact < 0.5] = np.nan
        feet.append(f)
    return paths, feet


def _plots(result, plot: Path, err_plot: Path, name: str, force: bool) -> None:
    import numpy as np

    from stages.execute import metrics as M
    from stages.execute.plots import top_view, tracking_errors

    lg = result.log
    contact_xy = lg["feet_pos"][..., :2][lg["contact"] > 0.5]
    mt = result.metrics
    top_view(plot, result.scene, lg["base_pos"][:, :2], lg["ref_base_pos"][:, :2],
             replan_steps=np.array([r.active_step for r in result.replans[1:]]), feet_contacts_xy=contact_xy[::3],
             title=f"{name} ({mt['mode']}): goals {mt['goals_reached']}/{mt['goals_total']}, "
                   f"base err {mt['base_pos_err_m']:.3f} m, collisions {mt['collisions']}", force=force)
    err = M.tracking_errors(lg["base_pos"], lg["base_quat"], lg["feet_pos"], lg["ref_base_pos"], lg["ref_base_rpy"],
                            lg["ref_feet_pos"])
    replan_t = np.array([r.active_step for r in result.replans[1:]]) * 0.02
    tracking_errors(err_plot, lg["time"], err, replan_times=replan_t, window_s=0.5 if len(replan_t) else None,
                    title=f"{name} ({mt['mode']}) tracking errors", force=force)


def register(app: typer.Typer) -> None:
    app.command("execute")(execute)
