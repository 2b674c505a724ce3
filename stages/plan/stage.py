"""The plan stage as a library: ``default_config()``, ``resolve_config(...)``, ``run(...)``, and the
plan artifact (kind ``plan``) writer and reader.

Config precedence: defaults (Tables A.10-A.13) <- the scenario's sections (horizon_s, iterations for
the VAE kind, weights, tolerances, collision, algorithm) <- ``--config`` file <- ``--set`` <- options.

Plan artifact layout (schema version 1), T = horizon steps, K components, D = z dims, I iterations::

    /best        z [D], rel [T, 22], base_pos [T, 3], base_rpy [T, 3], feet_pos [T, 4, 3], contact [T, 4]
                 (step k is k + 1 control steps (0.02 s) after the start)
    /start       the StartState: context [2, 35], rel [22], base_pos [3], base_rpy [3], feet_pos [4, 3], contact [4]
    /gmm         log_weights [K], means [K, D], chols [K, D] (diagonal: std) or [K, D, D]; attr diagonal
    /components  best final sample per component: z [K, D], reward [K], base_pos [K, T, 3], base_rpy,
                 feet_pos [K, T, 4, 3], contact [K, T, 4]
    /samples     a few mixture samples (for plots): base_pos [P, T, 3], base_rpy, feet_pos, contact
    /trace       per iteration: elbo, best_reward, mean_reward, common_reward (best sample), log_weights
                 [I, K], kl_bounds [I, K], update_success [I, K], component_mean_reward [I, K],
                 component_best_reward [I, K], time_s [I] (elapsed, from the total: one compiled call),
                 terms/<name> [I] (weighted terms of each iteration's best sample)
    root attrs   scenario (JSON, as validated), scenario_name, vae_kind, vae_model_id, vae_path,
                 horizon_steps, dt; the manifest's metrics are the ``gmmloco plan --json`` result.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from stages import artifact, limits
from stages.config import merge, require, resolve
from stages.errors import ArtifactError, UsageError
from stages.plan import gmmvi
from stages.plan.navigation import DEFAULT_GOAL_DISTANCE, METRICS
from stages.plan.obstacles import DEFAULT_CAPACITY
from stages.plan.planner import SELECT_RULES, Planner, PlannerSpec, PlanResult, build_task
from stages.plan.rewards import (
    COMMON_TERMS,
    DEFAULT_BASE_POINTS,
    DEFAULT_KNEE_OFFSET,
    DEFAULT_TOLERANCES,
    DEFAULT_WEIGHTS,
    OPTIONAL_TERMS,
    REWARD_NAMES,
    RewardStatic,
)
from stages.plan.scenario import Scenario
from stages.robot.constants import CONTROL_DT
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import rpy_to_matrix, wrap_angle
from stages.vae.api import StartState

ETA_SEARCH = ("auto", "while", "unrolled", "parallel")
#: the longest planning horizon (s) a config may ask for (stages.limits, docs/limits.md)
MAX_HORIZON_S = limits.MAX_HORIZON_S


#: the one source of the planner's defaults: the settings dataclasses (Tables A.10-A.13)
_SPEC = PlannerSpec(horizon_steps=1)
_GMMVI_KEYS = ("temperature", "initial_kl_bound", "min_kl_bound", "max_kl_bound", "kl_bound_inc", "kl_bound_dec",
               "weight_stepsize")


def default_config() -> dict[str, Any]:
    """The plan config's defaults, derived from :class:`PlannerSpec`, :class:`gmmvi.Config`,
    :class:`RewardStatic` and the reward tables of :mod:`stages.plan.rewards`."""
    g, r = _SPEC.gmmvi, _SPEC.reward
    return {
        "vae": "autoregressive",
        "horizon_s": 6.0,
        "iterations": _SPEC.iterations,
        "components": _SPEC.num_components,
        "samples": _SPEC.samples_per_component,
        "seed": 0,
        "gmmvi": {
            **{k: getattr(g, k) for k in _GMMVI_KEYS},
            "eta_search": "auto",  # resolved per backend by eta_search_for_backend
            "init_std": _SPEC.init_std,
            "prior_mean": _SPEC.prior_mean,
            "prior_scale": _SPEC.prior_scale,
            "diagonal": _SPEC.diagonal,
        },
        "weights": dict(DEFAULT_WEIGHTS),
        "tolerances": dict(DEFAULT_TOLERANCES),
        "goal_distance": dict(DEFAULT_GOAL_DISTANCE),
        "collision": {
            "base_points": [list(p) for p in DEFAULT_BASE_POINTS],
            "knee_offset": list(DEFAULT_KNEE_OFFSET),
            "obs_rect_ells_expos": list(r.obs_rect_ells_expos),
            "obs_rect_ells_weights": list(r.obs_rect_ells_weights),
            "step_obs_rect_ells_expos": list(r.step_obs_rect_ells_expos),
            "step_obs_rect_ells_weights": list(r.step_obs_rect_ells_weights),
        },
        # local refinement of each component's best final sample (ours; stages.plan.planner.polish): Adam
        # steps on the log density, 0 = off (Algorithm 2 as written). 800 steps cost about 18 % of a
        # 200-iteration Wall Gap plan and recover what the final samples lack of their basin's optimum
        # (docs/history.md: Wall Gap plans that ended short; 200 steps left 0.15-0.22 m on
        # the tuning seeds). MPC sets its own (mpc.polish_*)
        # only_terms: reward terms left out of the GMMVI run and the first ``steps``, then added for
        # ``only_steps`` more (stages.plan.rewards.r_step_obs_margin_feet says why), then ``fine_steps``
        # at ``fine_lr`` (where the second stage runs): from the second stage's end, Adam at 0.1 found no
        # better point in 1 600 more steps, at 0.02 it moved feet out of holes (docs/history.md)
        "polish": {"steps": 800, "lr": 0.1, "components": 0, "only_terms": ["step_obs_margin_feet"], "only_steps": 400,
                   "fine_steps": 400, "fine_lr": 0.02},
        # which final component is the plan (ours; stages.plan.planner.select_feasible): "reward" is
        # Algorithm 2 line 9; "feasible": the fewest exact violation steps among those within band x |best|,
        # then the fewest goals missed by more than ``reach`` m (0 = not counted; 0.1 is two thirds of
        # the default goals.reach_tolerance, the rest left to the tracking), then the reward; before
        # that, a clean plan (no violation, every goal reached) within clean_band x |best| wins
        "select": {"rule": "feasible", "band": 0.25, "reach": 0.1, "clean_band": 0.5},
        # least padded sizes of the obstacle arrays: every scene within them shares one compiled planner
        # (a scene with more gets the next power of two, compiled once more). Padding is free at these
        # sizes (an MPC replan of the slalom took the same time at 8/8/8/16 as at the scene's 0/4/0/0) and
        # not at 8x more (16/16/16/64: 5.5x slower); bench/first_plan.py
        "capacity": dict(DEFAULT_CAPACITY),
    }


def scenario_overrides(sc: Scenario, kind: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if sc.horizon_s is not None:
        out["horizon_s"] = sc.horizon_s
    if sc.iterations_for(kind) is not None:
        out["iterations"] = sc.iterations_for(kind)
    for key in ("weights", "tolerances", "collision", "goal_distance"):
        if getattr(sc, key):
            out[key] = dict(getattr(sc, key))
    out.update(sc.algorithm)
    return out


def resolve_config(sc: Scenario, kind: str, *, config_file=None, sets=None, options=None) -> dict[str, Any]:
    """defaults <- scenario <- config file <- --set <- options, then checked."""
    try:
        cfg = merge(default_config(), scenario_overrides(sc, kind))
    except UsageError as exc:
        raise UsageError(f"scenario {sc.source}: {exc}") from exc
    cfg = resolve(cfg, config_file=config_file, sets=sets, options=options)
    check_config(cfg)
    return cfg


def check_config(cfg: dict[str, Any]) -> None:
    require(0 < cfg["horizon_s"] <= MAX_HORIZON_S,
            f"horizon_s must be in (0, {MAX_HORIZON_S:g}] s (the thesis plans 4-6 s), got {cfg['horizon_s']}")
    for k, lo, hi in (("iterations", 1, limits.MAX_ITERATIONS), ("components", 1, limits.MAX_COMPONENTS),
                      ("samples", 2, limits.MAX_SAMPLES), ("seed", 0, limits.MAX_SEED)):
        require(isinstance(cfg[k], int) and lo <= cfg[k] <= hi, f"{k} must be an integer in [{lo}, {hi}], got {cfg[k]!r}")
    sample_steps = cfg["components"] * cfg["samples"] * horizon_steps(cfg)
    require(sample_steps <= limits.MAX_SAMPLE_STEPS,
            f"components x samples x horizon steps is {sample_steps:,} (a decoded trajectory step each, every "
            f"iteration), more than {limits.MAX_SAMPLE_STEPS:,}; lower samples, components or horizon_s")
    g = cfg["gmmvi"]
    require(g["eta_search"] in ETA_SEARCH, f"gmmvi.eta_search must be one of {', '.join(ETA_SEARCH)}, got {g['eta_search']!r}")
    require(0 < g["min_kl_bound"] <= g["initial_kl_bound"] <= g["max_kl_bound"],
            "need 0 < gmmvi.min_kl_bound <= gmmvi.initial_kl_bound <= gmmvi.max_kl_bound")
    require(g["temperature"] > 0 and g["init_std"] > 0 and g["prior_scale"] >= 0,
            "gmmvi.temperature and gmmvi.init_std must be > 0, gmmvi.prior_scale >= 0")
    c = cfg["collision"]
    require(np.shape(c["base_points"]) == (8, 2), "collision.base_points must be 8 points [x, y] (base frame, m)")
    require(np.shape(c["knee_offset"]) == (2,), "collision.knee_offset must be [x, y] (m)")
    for pre in ("obs", "step_obs"):
        e, w = c[f"{pre}_rect_ells_expos"], c[f"{pre}_rect_ells_weights"]
        require(len(e) == len(w) and len(e) > 0 and all(int(v) == v and v > 0 and int(v) % 2 == 0 for v in e),
                f"collision.{pre}_rect_ells_expos must be positive even integers, as many as the weights")
        require(all(v >= 0 for v in w) and sum(w) > 0, f"collision.{pre}_rect_ells_weights must be >= 0, not all 0")
    se = cfg["select"]
    require(se["rule"] in SELECT_RULES, f"select.rule must be one of {', '.join(SELECT_RULES)}, got {se['rule']!r}")
    require(isinstance(se["band"], (int, float)) and 0 <= se["band"] <= 1, f"select.band must be in [0, 1], got {se['band']!r}")
    require(isinstance(se["reach"], (int, float)) and se["reach"] >= 0,
            f"select.reach must be a distance >= 0 in m (0: goals not counted), got {se['reach']!r}")
    require(isinstance(se["clean_band"], (int, float)) and 0 <= se["clean_band"] <= 1,
            f"select.clean_band must be in [0, 1], got {se['clean_band']!r}")
    po = cfg["polish"]
    steps_ok = all(isinstance(po[k], int) and 0 <= po[k] <= limits.MAX_ITERATIONS for k in ("steps", "only_steps", "fine_steps"))
    require(steps_ok and po["lr"] > 0 and po["fine_lr"] > 0
            and isinstance(po["components"], int) and 0 <= po["components"] <= limits.MAX_COMPONENTS,
            f"polish.steps, only_steps, fine_steps and components must be integers >= 0 (the steps at most "
            f"{limits.MAX_ITERATIONS}, components at most {limits.MAX_COMPONENTS}), polish.lr and fine_lr > 0")
    only = po["only_terms"]
    bad = [t for t in only if t not in REWARD_NAMES] if isinstance(only, list) else [only]
    require(not bad, f"polish.only_terms must be a list of reward names, got {bad[:1]}; known: {', '.join(REWARD_NAMES)}")
    for k, v in cfg["capacity"].items():
        require(isinstance(v, int) and 0 <= v <= 4096, f"capacity.{k} must be an integer in [0, 4096], got {v!r}")
    for k, v in cfg["tolerances"].items():
        require(v >= 0, f"tolerances.{k} must be >= 0, got {v}")
    require(cfg["tolerances"]["delta_lin"] > 0, "tolerances.delta_lin must be > 0")
    require(cfg["tolerances"]["step_obs_margin"] > 0 or cfg["weights"]["step_obs_margin_feet"] == 0,
            "tolerances.step_obs_margin must be > 0 m while weights.step_obs_margin_feet is not 0")
    gd = cfg["goal_distance"]
    require(gd["metric"] in METRICS, f"goal_distance.metric must be one of {', '.join(METRICS)}, got {gd['metric']!r}")
    require(isinstance(gd["cells"], int) and 8 <= gd["cells"] <= 1024,
            f"goal_distance.cells must be an integer in [8, 1024], got {gd['cells']!r}")
    require(gd["inflate"] >= 0 and gd["margin"] >= 0 and gd["blocked_cost"] >= 1,
            "goal_distance needs inflate >= 0, margin >= 0 and blocked_cost >= 1")
    require(all(gd[k] >= 0 for k in ("step_over", "straddle", "hole_inflate", "detour")),
            "goal_distance.step_over, straddle, hole_inflate and detour must be >= 0")
    require(gd["rise_gain"] >= 0 and gd["rise_slack"] >= 0, "goal_distance.rise_gain and rise_slack must be >= 0")


def horizon_steps(cfg: dict[str, Any], dt: float = CONTROL_DT) -> int:
    return max(1, int(round(cfg["horizon_s"] / dt)))


#: the JAX backend plans run on when that is not this process's: set by stages.plan.service.use_service to
#: the planner service's (a worker with JAX on the CPU whose plans run on the service's GPU); None: this one's
PLANNER_BACKEND: str | None = None


def eta_search_for_backend(choice: str) -> str:
    """"auto": the reference while-loop on CPU; on accelerators the "parallel" driver, which visits the
    same midpoints with ~6 sequential device steps instead of ~25 loop round trips per update."""
    if choice != "auto":
        return choice
    backend = PLANNER_BACKEND
    if backend is None:
        import jax

        backend = jax.default_backend()
    return "while" if backend == "cpu" else "parallel"


def planner_spec(cfg: dict[str, Any], kind: str, T: int, progress_reports: int = 0) -> PlannerSpec:
    g, c = dict(cfg["gmmvi"]), cfg["collision"]
    g["eta_search"] = eta_search_for_backend(g["eta_search"])
    keys = {f.name for f in dataclasses.fields(gmmvi.Config)}
    return PlannerSpec(
        horizon_steps=T,
        num_components=cfg["components"],
        samples_per_component=cfg["samples"],
        iterations=cfg["iterations"],
        diagonal=bool(g["diagonal"]),
        init_std=g["init_std"],
        prior_mean=g["prior_mean"],
        prior_scale=g["prior_scale"],
        gmmvi=gmmvi.Config(**{k: v for k, v in g.items() if k in keys}),
        reward=RewardStatic(
            kind=kind,
            obs_rect_ells_expos=tuple(int(v) for v in c["obs_rect_ells_expos"]),
            obs_rect_ells_weights=tuple(float(v) for v in c["obs_rect_ells_weights"]),
            step_obs_rect_ells_expos=tuple(int(v) for v in c["step_obs_rect_ells_expos"]),
            step_obs_rect_ells_weights=tuple(float(v) for v in c["step_obs_rect_ells_weights"]),
            skip=tuple(n for n in OPTIONAL_TERMS if float(cfg["weights"][n]) == 0.0),
        ),
        progress_reports=progress_reports,
        polish_steps=int(cfg["polish"]["steps"]),
        polish_lr=float(cfg["polish"]["lr"]),
        polish_components=int(cfg["polish"]["components"]),
        polish_only=tuple(str(t) for t in cfg["polish"]["only_terms"]),
        polish_only_steps=int(cfg["polish"]["only_steps"]),
        polish_fine_steps=int(cfg["polish"]["fine_steps"]),
        polish_fine_lr=float(cfg["polish"]["fine_lr"]),
        select=str(cfg["select"]["rule"]),
        select_band=float(cfg["select"]["band"]),
        select_reach=float(cfg["select"]["reach"]),
        select_clean_band=float(cfg["select"]["clean_band"]),
    )


# ----------------------------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------------------------


def rotation_angle(rpy_a: Any, rpy_b: Any) -> float:
    Ra, Rb = rpy_to_matrix(np.asarray(rpy_a, float)), rpy_to_matrix(np.asarray(rpy_b, float))
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def start_mismatch(start: StartState, first: AbsTrajectory) -> float:
    """Thesis 4.3.1: mean of base position error (m), base rotation angle (rad) and mean feet position
    error (m) between the start state and the plan's first step (the spline VAE's reconstruction of the
    current step; for the autoregressive VAE the first planned step, 0.02 s ahead)."""
    pos = float(np.linalg.norm(np.asarray(first.base_pos).reshape(3) - np.asarray(start.base_pos)))
    ang = rotation_angle(np.asarray(first.base_rpy).reshape(3), start.base_rpy)
    feet = float(np.mean(np.linalg.norm(np.asarray(first.feet_pos).reshape(4, 3) - np.asarray(start.feet_pos), axis=-1)))
    return (pos + ang + feet) / 3.0


def plan_metrics(res: PlanResult, sc: Scenario, start: StartState, cfg: dict, first: AbsTrajectory,
                 seconds: float, compile_seconds: float) -> dict[str, Any]:
    end = sc.active_end_goal
    T = np.asarray(res.best_abs.base_pos).shape[0]
    xy = np.asarray(res.best_abs.base_pos)[:, :2]
    goal_err = None if end is None else float(np.linalg.norm(xy[-1] - np.asarray(end)))
    mid_d = None if sc.goal_mid is None else np.linalg.norm(xy - np.asarray(sc.goal_mid), axis=-1)  # [T]
    mid_err = None if mid_d is None else float(mid_d[max(T // 2 - 1, 0)])
    mid_pass = None if mid_d is None else float(mid_d.min())
    yaw_err = None if sc.goal_end_yaw is None else float(abs(wrap_angle(float(np.asarray(res.best_abs.base_rpy)[-1, 2]) - sc.goal_end_yaw)))
    terms = {k: float(v) for k, v in res.best_terms.items()}
    return {
        "horizon_s": float(cfg["horizon_s"]),
        "iterations": int(cfg["iterations"]),
        "components": int(cfg["components"]),
        "samples": int(cfg["samples"]),
        "plan_seconds": float(seconds),
        "compile_seconds": float(compile_seconds),
        "iterations_per_second": float(cfg["iterations"] / seconds) if seconds > 0 else None,
        "best_reward": float(res.best_reward),
        "common_reward": float(sum(terms[k] for k in COMMON_TERMS)),
        "goal_error_m": goal_err,
        "mid_goal_error_m": mid_err,
        "mid_goal_pass_m": mid_pass,  # the closest approach (open-loop success needs it within reach_tolerance)
        "end_yaw_error_rad": yaw_err,
        "obstacle_violation_steps": int(res.violations["obstacle_violation_steps"]),
        "step_obstacle_violation_steps": int(res.violations["step_obstacle_violation_steps"]),
        "start_mismatch": start_mismatch(start, first),
        "component_weights": [float(w) for w in np.exp(np.asarray(res.gmm.log_weights))],
        "component_rewards": [float(r) for r in np.asarray(res.component_reward)],
        "terms": terms,
    }


# ----------------------------------------------------------------------------------------------
# run
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass
class PlanOutput:
    result: PlanResult  # numpy
    metrics: dict[str, Any]
    config: dict[str, Any]
    scenario: Scenario
    start: StartState
    first: AbsTrajectory  # the plan's version of the current step (see start_mismatch)
    planner: Planner


def first_step(model: Any, planner: Planner, res: PlanResult, start: StartState) -> AbsTrajectory:
    """The plan's reconstruction of the current step (spline) or its first step (autoregressive)."""
    import jax.numpy as jnp

    d = planner.decode_jit(jnp.asarray(res.best_z), StartState(*(jnp.asarray(a, jnp.float32) for a in start)))
    if "start_abs" in d.aux:
        return AbsTrajectory(*(np.asarray(a) for a in d.aux["start_abs"]))
    return AbsTrajectory(*(np.asarray(a)[0] for a in res.best_abs))


def run(config: dict[str, Any], inputs: dict[str, Any], *, key: Any = None, planner: Planner | None = None,
        progress: Any = None) -> PlanOutput:
    """Plan once. inputs: model (a LatentModel), scenario (Scenario), start (StartState).

    ``planner``: reuse a compiled planner (must match the config's static settings; its own progress
    callback is used). ``progress``: a callable(iteration, best_log_density) for progress reports; it
    becomes a host callback in the compiled planner, which JAX then never writes to its persistent
    compilation cache (every process compiles it again), so the CLI passes none.
    """
    import jax

    model, sc, start = inputs["model"], inputs["scenario"], inputs["start"]
    T = horizon_steps(config, model.dt)
    if planner is None:
        planner = Planner(model, planner_spec(config, model.kind, T, 20 if progress is not None else 0), progress=progress)
    task = build_task(sc, config, T)
    key = jax.random.PRNGKey(config["seed"]) if key is None else key
    compile_s = planner.compile(start, task, key, iterations=config["iterations"])
    res, seconds = planner.plan(start, task, key, iterations=config["iterations"])
    first = first_step(model, planner, res, start)
    metrics = plan_metrics(res, sc, start, config, first, seconds, compile_s)
    return PlanOutput(res, metrics, config, sc, start, first, planner)


# ----------------------------------------------------------------------------------------------
# artifact
# ----------------------------------------------------------------------------------------------


def _put_abs(g: Any, traj: AbsTrajectory) -> None:
    for name, a in zip(AbsTrajectory._fields, traj, strict=True):
        g.create_dataset(name, data=np.asarray(a, np.float32))


def _trace_arrays(res: PlanResult, seconds: float) -> dict[str, np.ndarray]:
    tr = res.trace
    n_it = np.asarray(tr["elbo"]).shape[0]
    terms = {k: np.asarray(v) for k, v in tr["best_aux"].items()}
    return {
        "elbo": np.asarray(tr["elbo"]),
        "best_reward": np.asarray(tr["max_log_density"]),
        "mean_reward": np.asarray(tr["mean_log_density"]),
        "common_reward": sum(terms[k] for k in COMMON_TERMS),
        "log_weights": np.asarray(tr["log_weights"]),
        "kl_bounds": np.asarray(tr["kl_bounds"]),
        "update_success": np.asarray(tr["update_success"]).astype(np.int8),
        "component_mean_reward": np.asarray(tr["component_mean_log_density"]),
        "component_best_reward": np.asarray(tr["component_max_log_density"]),
        "time_s": (np.arange(1, n_it + 1) * (seconds / max(n_it, 1))).astype(np.float64),
        **{f"terms/{k}": v for k, v in terms.items()},
    }


def write_plan(path: str | Path, out: PlanOutput, manifest: artifact.Manifest, *, force: bool = False,
               vae_info: dict[str, Any] | None = None) -> None:
    res, vae_info = out.result, vae_info or {}
    manifest.metrics.update(out.metrics)
    with artifact.create(path, manifest, force=force) as w:
        h = w.h5
        b = h.create_group("best")
        b.create_dataset("z", data=np.asarray(res.best_z, np.float32))
        b.create_dataset("rel", data=np.asarray(res.best_rel, np.float32))
        _put_abs(b, res.best_abs)
        s = h.create_group("start")
        for name, a in zip(StartState._fields, out.start, strict=True):
            s.create_dataset(name, data=np.asarray(a, np.float32))
        g = h.create_group("gmm")
        g.attrs["diagonal"] = bool(res.gmm.diagonal)
        for name in ("log_weights", "means", "chols"):
            g.create_dataset(name, data=np.asarray(getattr(res.gmm, name), np.float32))
        c = h.create_group("components")
        c.create_dataset("z", data=np.asarray(res.component_z, np.float32))
        c.create_dataset("reward", data=np.asarray(res.component_reward, np.float32))
        _put_abs(c, res.component_abs)
        _put_abs(h.create_group("samples"), res.sample_abs)
        t = h.create_group("trace")
        for k, v in _trace_arrays(res, out.metrics["plan_seconds"]).items():
            t.create_dataset(k, data=v)
        artifact.save_json_attr(h, "scenario", out.scenario.raw)
        h.attrs["scenario_name"] = out.scenario.name
        h.attrs["vae_kind"] = str(vae_info.get("kind", ""))
        h.attrs["vae_model_id"] = str(vae_info.get("model_id", ""))
        h.attrs["vae_path"] = str(vae_info.get("path", ""))
        h.attrs["horizon_steps"] = int(np.asarray(res.best_rel).shape[0])
        h.attrs["dt"] = float(CONTROL_DT)


def read_plan(path: str | Path) -> dict[str, Any]:
    """Read a plan artifact -> dict(best_abs, best_rel, best_z, start (StartState), components,
    samples (AbsTrajectory [P, T]), gmm, trace, scenario (dict), attrs, manifest)."""
    with artifact.open_artifact(path, "plan") as a:
        h = a.h5
        try:
            def abs_of(g):
                return AbsTrajectory(*(np.asarray(a[f"{g}/{n}"][()]) for n in AbsTrajectory._fields))

            out = {
                "best_abs": abs_of("best"),
                "best_rel": np.asarray(a["best/rel"][()]),
                "best_z": np.asarray(a["best/z"][()]),
                "start": StartState(*(np.asarray(a[f"start/{n}"][()]) for n in StartState._fields)),
                "components": {"z": np.asarray(a["components/z"][()]), "reward": np.asarray(a["components/reward"][()]),
                               "abs": abs_of("components")},
                "samples": abs_of("samples"),
                "gmm": {k: np.asarray(a[f"gmm/{k}"][()]) for k in ("log_weights", "means", "chols")},
                "trace": {k: np.asarray(v[()]) for k, v in a["trace"].items() if not hasattr(v, "keys")},
                "terms": {k: np.asarray(v[()]) for k, v in a["trace/terms"].items()},
                "scenario": artifact.load_json_attr(h, "scenario"),
                "attrs": {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h.attrs.items()
                          if k not in (artifact.MANIFEST_ATTR, "scenario")},
                "manifest": a.manifest,
            }
        except KeyError as exc:
            raise ArtifactError(f"{path} is an incomplete plan artifact ({exc}); rerun `gmmloco plan`") from exc
    return out


def json_result(out: PlanOutput, vae_label: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``gmmloco plan --json`` object (required keys first)."""
    m = out.metrics
    res = {"scenario": out.scenario.name, "vae": vae_label}
    for k in ("horizon_s", "iterations", "plan_seconds", "iterations_per_second", "best_reward", "goal_error_m",
              "obstacle_violation_steps", "step_obstacle_violation_steps", "start_mismatch", "component_weights"):
        res[k] = m[k]
    for k, v in m.items():
        res.setdefault(k, v)
    res.update(extra or {})
    return json.loads(json.dumps(res, default=lambda o: None if isinstance(o, float) and not math.isfinite(o) else o))
