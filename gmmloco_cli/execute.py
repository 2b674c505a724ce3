"""``gmmloco execute``: run plans with the tracking policy in CPU MuJoCo, open loop or as closed-loop MPC.

Wiring only: parse options, resolve the config (``stages.execute.stage``), load the inputs, call
``stage.run``, save the rollout artifact, plots and video, print the result.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np
import typer

from gmmloco_cli.common import emit, hold, log, progress, slug
from stages import artifact
from stages.config import check_option
from stages.errors import UsageError
from stages.execute import stage
from stages.execute.metrics import goals_text
from stages.execute.store import write_rollout
from stages.plan.scenario import load_scenario
from stages.robot.constants import CONTROL_DT
from stages.shipped import DATASET, POLICY, shipped, vae_path
from stages.shipped import policy_path as policy_file

JSON_KEYS = ("scenario", "mode", "duration_s", "goals_visited", "goals_total", "laps", "wrap_around_goals", "goals_reached",
             "fell", "collisions",
             "step_obstacle_contacts", "step_obstacle_near_contacts", "base_pos_err_m", "base_angle_err_rad", "feet_err_m",
             "replans", "mean_plan_seconds", "realtime_factor")
GOAL_COUNTERS = ("goals_visited", "goals_total", "laps", "wrap_around_goals", "goals_reached")  # the JSON's goal keys


def parse_delay(delay: str | None) -> dict:
    """--delay N | auto -> execute options (mpc.delay, mpc.delay_mode)."""
    if delay is None:
        return {}
    if delay == "auto":
        return {"mpc.delay_mode": "auto"}
    try:
        d = int(delay)
    except ValueError:
        d = -1
    if d < 0:
        raise UsageError(f"--delay takes a number of control steps >= 0 (e.g. 0, 7, 15) or 'auto', got {delay!r}")
    return {"mpc.delay": d, "mpc.delay_mode": "fixed"}


def default_out(name: str, mode: str, runs: Path = Path("runs")) -> Path:
    """runs/<slug of the scenario name>-<mode>-<time>.h5 (the name never leaves runs/)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return runs / f"{slug(name)}-{mode}-{stamp}.h5"


def execute(
    scenario: str = typer.Option(..., "--scenario", help="Built-in scenario id/name (gmmloco plan --list-scenarios) or a scenario file."),
    mpc: bool = typer.Option(False, "--mpc", help="Closed-loop MPC: replan every 1 s from the current state (thesis 4.4)."),
    plan_path: Path | None = typer.Option(None, "--plan", help="Track this plan artifact (open loop) instead of planning; with --mpc: start from its start state."),
    policy_path: Path | None = typer.Option(None, "--policy", help=f"Policy artifact [{POLICY}]."),
    vae: str | None = typer.Option(None, "--vae", help="autoregressive, autoregressive-nocontact, spline or a VAE artifact path [MPC: autoregressive-nocontact; open loop: the scenario's]."),
    delay: str | None = typer.Option(None, "--delay", help="MPC optimisation delay in control steps (0, 7, 15 ...) or 'auto' (the measured planning time) [15]."),
    realtime: bool = typer.Option(False, "--realtime", help="MPC: simulate at wall-clock speed with the planner running beside it; plans apply when they are ready (the true delay)."),
    warm_start: bool | None = typer.Option(None, "--warm-start/--no-warm-start", help="MPC: start each replan from the previous plan [mpc.warm_start]."),
    no_match_old_ref: bool = typer.Option(False, "--no-match-old-ref", help="MPC: switch off the match-old-reference reward."),
    predict_start: bool | None = typer.Option(None, "--predict-start/--no-predict-start", help="MPC: replans start from the state expected when they are applied (latency compensation) [mpc.predict_start: on]."),
    replan_on_goal: bool = typer.Option(False, "--replan-on-goal", help="MPC: also replan as soon as a goal is reached (not only every 1 s)."),
    duration: float | None = typer.Option(None, "--duration", help="Seconds to run, > 0 [open loop: the plan's length; MPC: the scenario's]."),
    iterations: int | None = typer.Option(None, "--iterations", help="GMMVI iterations per plan [open loop: the scenario's; MPC: mpc.iterations, 70]."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the planner (and pushes) [0]."),
    start: str | None = typer.Option(None, "--start", help="standing, or dataset:NAME:STEP (a dataset state placed at the scenario's start)."),
    dataset: Path | None = typer.Option(None, "--dataset", help=f"Dataset artifact for --start dataset:... [{DATASET}]."),
    pushes: bool = typer.Option(False, "--pushes", help="Push the robot as in training (Table A.7)."),
    config_file: Path | None = typer.Option(None, "--config", help="YAML/JSON file of execute keys (mpc.replan_steps, duration_s, ...) and plan keys (weights, ...)."),
    sets: list[str] = typer.Option([], "--set", help="Override an execute or plan config key, e.g. --set mpc.replan_steps=25 or --set weights.goal_pos_end=2e4 (repeatable)."),
    out: Path | None = typer.Option(None, "--out", help="Rollout artifact [runs/<scenario>-<mode>-<time>.h5]."),
    video: Path | None = typer.Option(None, "--video", help="Also render an MP4 (offscreen, MUJOCO_GL=egl)."),
    plot: Path | None = typer.Option(None, "--plot", help="Top-view PNG [next to --out]; tracking errors go to <plot>-errors.png."),
    html: Path | None = typer.Option(None, "--html", help="Also write the interactive 3D replay: one HTML file that works offline (gmmloco view)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Walk the Go2 through a scenario: plan (or load a plan), track it with the policy, report and plot."""
    sc = load_scenario(scenario)  # the scene is checked there (goals, start and goals clear of the obstacles)
    mode = "mpc" if mpc else "open_loop"
    check_option("--duration", duration, f"(0, {stage.MAX_DURATION_S:g}]")  # as eval: leave it out for the default
    if realtime and not mpc:
        raise UsageError("--realtime needs --mpc")
    if realtime and delay is not None:
        raise UsageError("--realtime measures the delay; leave out --delay")
    options = {"seed": seed, "pushes": pushes or None, "duration_s": duration, "vae": vae, "start": start,
               **parse_delay(delay)}
    if mpc:
        options.update({"mpc.iterations": iterations, "mpc.replan_on_goal": replan_on_goal or None,
                        "mpc.match_old_ref": False if no_match_old_ref else None, "mpc.warm_start": warm_start,
                        "mpc.predict_start": predict_start,
                        "mpc.delay_mode": "realtime" if realtime else options.get("mpc.delay_mode")})
    else:
        options["iterations"] = iterations
    cfg = stage.resolve_config(sc, mode=mode, config_file=config_file, sets=sets, options=options)
    ex, pcfg = cfg["execute"], cfg["plan"]
    out = out or default_out(sc.name, mode)
    plot_label = "--plot" if plot is not None else "the top-view plot (--plot; default: --out with .png)"
    plot = plot or out.with_suffix(".png")
    err_plot = plot.with_name(plot.stem + "-errors.png")
    artifact.check_io(
        inputs={"--scenario": sc.source, "--config": config_file, "--plan": plan_path, "--policy": policy_file(policy_path),
                "--vae": vae_path(stage.vae_choice(ex, sc))[0], "--dataset": dataset or shipped(DATASET)},
        outputs={"--out": out, plot_label: plot, "the tracking-error plot (<plot>-errors.png)": err_plot, "--video": video,
                 "--html": html},
        force=force)
    hold(artifact.output_lock(out, plot, err_plot, video, html))
    inputs = stage.load_inputs(sc, cfg, policy=policy_path, plan=plan_path, dataset=dataset)
    if mode == "mpc":
        m = ex["mpc"]
        delay_text = m["delay_mode"] if m["delay_mode"] != "fixed" else f"{m['delay']} steps"
        log(f"execute --mpc: {sc.name}, {inputs.vae_label}, horizon {pcfg['horizon_s']} s, {pcfg['iterations']} iterations"
            f" (replans {m['replan_iterations'] or pcfg['iterations']}{', warm' if m['warm_start'] else ''}"
            f"{', polish ' + str(pcfg['polish']['steps']) if pcfg['polish']['steps'] else ''}), delay {delay_text}, "
            f"match-old-ref {'on' if m['match_old_ref'] else 'off'}, predicted start {'on' if m['predict_start'] else 'off'}"
            " (compiling the planner once)")
    elif inputs.plan is None:
        log(f"execute: planning {sc.name} ({pcfg['horizon_s']} s, {pcfg['iterations']} iterations) with {inputs.vae_label}")
    with progress() as pr:
        result = stage.run(cfg, inputs, progress=pr)
        manifest = artifact.make_manifest("rollout", config=cfg, seed=ex["seed"], inputs=inputs.paths)
        write_rollout(out, result, manifest, sc.raw, force=force)
        _plots(result, plot, err_plot, sc.name, force)
        res = {k: result.metrics.get(k) for k in JSON_KEYS}
        res.update({k: v for k, v in result.metrics.items() if k not in res})
        res.update({"out": str(out), "plot": str(plot), "errors_plot": str(err_plot)})
        if video is not None:
            from stages.execute.render import render_video

            plans = _plan_paths(result)
            render_video(result.model, result.log["qpos"], video, plans=plans[0], plan_feet=plans[1], force=force, progress=pr,
                         scene=result.scene, time_s=result.log["time"])
            res["video"] = str(video)
        if html is not None:
            from stages.execute.replay import write_replay
            from stages.execute.store import read_rollout

            write_replay(html, read_rollout(out), model=result.model, force=force)
            res["html"] = str(html)
    m = ex["mpc"]
    if mode == "mpc" and m["delay_mode"] == "fixed" and res.get("mean_plan_seconds", 0) > m["delay"] * CONTROL_DT + 1e-9 and not as_json:
        log(f"note: planning took {res['mean_plan_seconds'] * 1000:.0f} ms on average, longer than the simulated delay "
            f"of {m['delay']} steps ({m['delay'] * CONTROL_DT * 1000:.0f} ms); --delay auto uses the measured time, --realtime the true one")
    emit(res if as_json else _for_table(res), as_json=as_json, title=f"execute {sc.name} ({mode})")


def _for_table(res: dict) -> dict:
    """The result for the table: one ``goals`` row first (visited of total, laps, the wrap-around named) in
    place of the goal counters, of which ``goals_reached`` (reach events, wrap-arounds included) read 7 of 6
    for a slalom lap."""
    return {"goals": goals_text(res), **{k: v for k, v in res.items() if k not in GOAL_COUNTERS}}


def _plan_paths(result):
    """Per control step, the base path and contact-feet points of the plan being tracked (for the video)."""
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
    from stages.execute import metrics
    from stages.execute.plots import top_view, tracking_errors

    lg = result.log
    contact_xy = lg["feet_pos"][..., :2][lg["contact"] > 0.5]
    mt = result.metrics
    top_view(plot, result.scene, lg["base_pos"][:, :2], lg["ref_base_pos"][:, :2],
             replan_steps=np.array([r.active_step for r in result.replans[1:]]), feet_contacts_xy=contact_xy[::3],
             time_s=lg["time"], title=f"{name} ({mt['mode']}): goals {goals_text(mt)}, "
                   f"base err {mt['base_pos_err_m']:.3f} m, collisions {mt['collisions']}", force=force)
    err = metrics.tracking_errors(lg["base_pos"], lg["base_quat"], lg["feet_pos"], lg["ref_base_pos"], lg["ref_base_rpy"],
                                  lg["ref_feet_pos"])
    replan_t = np.array([r.active_step for r in result.replans[1:]]) * CONTROL_DT
    tracking_errors(err_plot, lg["time"], err, replan_times=replan_t, window_s=0.5 if len(replan_t) else None,
                    title=f"{name} ({mt['mode']}) tracking errors", force=force)


def register(app: typer.Typer) -> None:
    app.command("execute")(execute)
