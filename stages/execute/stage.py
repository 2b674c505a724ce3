"""The execute stage as a library: ``default_config()``, ``resolve_config()``, ``load_inputs()``, ``run()``.

Open loop (thesis 4.3.2): plan once from the start (or take a plan artifact) and track the plan to its
end. Closed-loop MPC (3.4.6, 4.4): plan a ``mpc.horizon_s`` horizon from the current state every
``mpc.replan_steps`` control steps (:mod:`stages.execute.mpc`).

Config precedence: defaults <- the scenario's ``mpc`` section (duration_s, replan_steps) <- ``--config``
file <- ``--set`` <- options. One config file or ``--set`` list holds both the execute keys (below)
and the plan keys of :func:`stages.plan.stage.default_config` (weights, tolerances, ...): a key goes
to the execute config when its top-level name is an execute key, else to the plan config (``seed``
goes to both). The resolved config is ``{"execute": {...}, "plan": {...}}``.

Execute keys::

    mode: open_loop | mpc
    duration_s: 0          # open loop: 0 tracks the plan to its end; MPC: 0 takes the scenario's mpc.duration_s (else 10 s)
    seed: 0                # planner and pushes
    pushes: false          # push the robot as in training (Table A.7)
    vae: ""                # "" = MPC: autoregressive-nocontact, open loop: the scenario's vae (else autoregressive)
    start: standing        # or dataset:NAME:STEP
    mpc:
      horizon_s: 2.0       # planning horizon of every replan
      replan_steps: 50     # control steps between replans (the scenario's mpc.replan_steps)
      iterations: 70       # GMMVI iterations of the first plan (cold, thesis 70)
      replan_iterations: 5 # GMMVI iterations of every later replan (0: as iterations)
      replan_samples: 20   # samples per component of a replan (0: the plan config's samples)
      delay: 15            # simulated optimisation delay (control steps) with delay_mode fixed; below replan_steps
      delay_mode: fixed    # fixed | auto (the measured planning time) | realtime (wall-clock simulation)
      match_old_ref: true  # the match-old-reference reward (3.4.6)
      replan_on_goal: false
      warm_start: false    # replans start from the previous plan (stages.execute.planning)
      warm_std: 0.5        # standard deviation of the warm component
      warm_init: encode    # encode: the rest of the previous plan re-encoded; shift: its latents moved on
      polish_steps: 60     # Adam steps refining the final samples of every MPC plan (sets the plan's polish.steps)
      polish_lr: 0.4       # their learning rate (sets the plan's polish.lr)
      fallback: true       # a replan whose plan violates an obstacle or hole is planned again, cold, with the first
                           # plan's samples (--realtime: only where that is expected to finish within the replan interval)
      fallback_iterations: 20 # GMMVI iterations of that re-plan (0: the first plan's, mpc.iterations)
      context_clip: 3.0    # every plan's decoder context clipped to the VAE's training mean +- this many std (0: off)
      blend_steps: 0       # a new plan takes over from the old reference linearly over this many steps (0: at once)
      predict_start: true  # replans start from the state predicted for the step they are applied at (the
                           # current reference followed over the expected delay, anchored on the measured pose)
      rise_gain: 5.0       # MPC plans pay for climbing the path distance on their way (sets the plan's
                           # goal_distance.rise_gain; stages/plan/navigation.py); 0: the end point only
      select: reward       # which final component an MPC plan takes (sets the plan's select.rule; open-loop
                           # plans take the plan config's, feasible); feasible measured no better in MPC
      hole_margin: false   # keep the plan's step_obs_margin_feet term in MPC plans (open-loop plans have it;
                           # false: its weight is 0 in MPC, where it has not been measured)
    footholds:             # planned footholds moved away from hole edges (stages.execute.footholds)
      clearance: 0.05      # m from the foot centre to the nearest hole; 0: off
      max_shift: 0.03      # m: the largest move of one foothold
    tracking:
      xy_err_gain: 0.0     # the base xy position error the policy observes is scaled by this (1: as in training);
                           # 0: auto = 3 for open-loop runs in scenes with holes (it halves the feet's touchdown
                           # error; bench/results/cpu-eval-hole-margin.md), else 1 (hole-free scenes and MPC were
                           # measured at 1; bench/results/cpu-eval-xy-gain.md)
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import jax
import numpy as np

from stages import limits
from stages.config import load_file, merge, nest, parse_set, require
from stages.errors import ArtifactError, UsageError
from stages.execute.footholds import DEFAULTS as FOOTHOLD_DEFAULTS
from stages.execute.mpc import MpcSettings, run_mpc
from stages.execute.planning import MpcPlanner, cached_planner
from stages.execute.realtime import RealtimeDriver
from stages.execute.run import ExecuteOutput, run_open_loop
from stages.plan import stage as plan_stage
from stages.plan.planner import SELECT_RULES
from stages.plan.scenario import Scenario, parse_scenario, scene_fingerprint
from stages.plan.start import make_start, parse_start
from stages.robot.constants import CONTROL_DT
from stages.shipped import DATASET, shipped, vae_path
from stages.shipped import policy_path as resolve_policy
from stages.vae.api import StartState

MODES = ("open_loop", "mpc")
#: tracking.xy_err_gain default (see the module docstring): 0 = auto, which resolves to XY_ERR_GAIN_HOLES for
#: open-loop runs in scenes with holes and to 1 (as in training) otherwise
XY_ERR_GAIN = 0.0
#: the longest run (s) --duration takes (stages.limits, docs/limits.md)
MAX_DURATION_S = limits.MAX_DURATION_S
MAX_HORIZON_S = plan_stage.MAX_HORIZON_S
XY_ERR_GAIN_HOLES = 3.0
DELAY_MODES = ("fixed", "auto", "realtime")
#: the --vae of MPC runs when neither the config nor the scenario names one
MPC_VAE = "autoregressive-nocontact"
#: MPC duration when neither the config nor the scenario gives one (s)
MPC_DURATION_S = 10.0


def default_config() -> dict[str, Any]:
    return {
        "mode": "open_loop",
        "duration_s": 0.0,
        "seed": 0,
        "pushes": False,
        "vae": "",
        "start": "standing",
        "mpc": {
            "horizon_s": 2.0,
            "replan_steps": 50,
            "iterations": 70,
            "delay": 15,
            "delay_mode": "fixed",
            "match_old_ref": True,
            "replan_on_goal": False,
            "replan_iterations": 5,
            "replan_samples": 20,
            "warm_start": False,
            "warm_std": 0.5,
            "warm_init": "encode",
            "polish_steps": 60,
            "polish_lr": 0.4,
            "fallback": True,
            "fallback_iterations": 20,
            "context_clip": 3.0,
            "blend_steps": 0,
            "predict_start": True,
            "rise_gain": 5.0,
            "select": "reward",
            "hole_margin": False,
        },
        "footholds": dict(FOOTHOLD_DEFAULTS),
        "tracking": {"xy_err_gain": XY_ERR_GAIN},
    }


EXECUTE_KEYS = frozenset(default_config())


def split_overrides(d: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Route a mapping of overrides by top-level key: (execute part, plan part); ``seed`` goes to both."""
    ex = {k: v for k, v in d.items() if k in EXECUTE_KEYS}
    pl = {k: v for k, v in d.items() if k not in EXECUTE_KEYS or k == "seed"}
    return ex, pl


def check_config(cfg: dict[str, Any]) -> None:
    require(cfg["mode"] in MODES, f"mode must be one of {', '.join(MODES)}, got {cfg['mode']!r}")
    require(0 <= cfg["duration_s"] <= MAX_DURATION_S,
            f"duration_s (--duration) must be in [0, {MAX_DURATION_S:g}] s, got {cfg['duration_s']}")
    require(0 <= cfg["seed"] <= limits.MAX_SEED, f"seed (--seed) must be an integer in [0, {limits.MAX_SEED}], got {cfg['seed']}")
    fh = cfg["footholds"]
    require(fh["clearance"] >= 0 and fh["max_shift"] >= 0,
            f"footholds.clearance and footholds.max_shift must be >= 0 m, got {fh['clearance']} and {fh['max_shift']}")
    g = cfg["tracking"]["xy_err_gain"]
    require(isinstance(g, (int, float)) and not isinstance(g, bool) and math.isfinite(g) and g >= 0,
            f"tracking.xy_err_gain must be a finite number >= 0 (1: as in training, 0: auto), got {g!r}")
    parse_start(cfg["start"])
    m = cfg["mpc"]
    require(0 < m["horizon_s"] <= MAX_HORIZON_S, f"mpc.horizon_s must be in (0, {MAX_HORIZON_S:g}] s, got {m['horizon_s']}")
    require(m["replan_steps"] >= 1, f"mpc.replan_steps must be >= 1, got {m['replan_steps']}")
    require(1 <= m["iterations"] <= limits.MAX_ITERATIONS and 0 <= m["replan_iterations"] <= limits.MAX_ITERATIONS,
            f"mpc.iterations must be in [1, {limits.MAX_ITERATIONS}] and mpc.replan_iterations in [0, "
            f"{limits.MAX_ITERATIONS}] (0: as iterations), got {m['iterations']} and {m['replan_iterations']}")
    require(isinstance(m["context_clip"], (int, float)) and m["context_clip"] >= 0,
            f"mpc.context_clip must be a number >= 0 (0: off), got {m['context_clip']!r}")
    require(isinstance(m["fallback_iterations"], int) and 0 <= m["fallback_iterations"] <= limits.MAX_ITERATIONS,
            f"mpc.fallback_iterations must be an integer in [0, {limits.MAX_ITERATIONS}] (0: as mpc.iterations), "
            f"got {m['fallback_iterations']!r}")
    require(m["warm_std"] > 0, f"mpc.warm_std must be > 0, got {m['warm_std']}")
    require(m["select"] in SELECT_RULES, f"mpc.select must be one of {', '.join(SELECT_RULES)}, got {m['select']!r}")
    require(isinstance(m["rise_gain"], (int, float)) and not isinstance(m["rise_gain"], bool) and m["rise_gain"] >= 0,
            f"mpc.rise_gain must be a number >= 0 (0: off), got {m['rise_gain']!r}")
    require(isinstance(m["polish_steps"], int) and 0 <= m["polish_steps"] <= limits.MAX_ITERATIONS,
            f"mpc.polish_steps must be an integer in [0, {limits.MAX_ITERATIONS}], got {m['polish_steps']!r}")
    require(isinstance(m["polish_lr"], (int, float)) and m["polish_lr"] > 0,
            f"mpc.polish_lr must be a number > 0, got {m['polish_lr']!r}")
    require(m["warm_init"] in ("shift", "encode"), f"mpc.warm_init must be shift or encode, got {m['warm_init']!r}")
    require(m["replan_samples"] == 0 or 2 <= m["replan_samples"] <= limits.MAX_SAMPLES,
            f"mpc.replan_samples must be 0 (the plan's samples) or in [2, {limits.MAX_SAMPLES}], got {m['replan_samples']}")
    require(m["delay_mode"] in DELAY_MODES, f"mpc.delay_mode must be one of {', '.join(DELAY_MODES)}, got {m['delay_mode']!r}")
    require(isinstance(m["blend_steps"], int) and 0 <= m["blend_steps"] <= m["replan_steps"],
            f"mpc.blend_steps must be an integer in [0, mpc.replan_steps], got {m['blend_steps']!r}")
    require(isinstance(m["predict_start"], bool), f"mpc.predict_start must be true or false, got {m['predict_start']!r}")
    require(m["delay"] >= 0, f"mpc.delay (--delay) must be >= 0 control steps, got {m['delay']}")
    require(cfg["mode"] != "mpc" or m["delay_mode"] != "fixed" or m["delay"] < m["replan_steps"],
            f"mpc.delay (--delay {m['delay']}) must be shorter than mpc.replan_steps ({m['replan_steps']}): a plan is "
            f"applied before the next replan starts; pass --delay {m['replan_steps'] - 1} or less, or --delay auto")
    steps = int(round(m["horizon_s"] / CONTROL_DT))
    require(m["replan_steps"] < steps, f"mpc.replan_steps ({m['replan_steps']}) must be shorter than the horizon ({steps} steps)")
    require(m["delay_mode"] != "fixed" or m["delay"] + m["replan_steps"] < steps,
            f"delay ({m['delay']}) + replan_steps ({m['replan_steps']}) must be shorter than the horizon ({steps} steps)")


def resolve_config(sc: Scenario, *, mode: str | None = None, config_file: str | Path | None = None,
                   sets: list[str] | None = None, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """defaults <- scenario <- config file <- --set <- options (dotted keys, None skipped) for both
    configs. The plan config takes the scenario's settings for the kind of the VAE the run plans with;
    in MPC the execute keys mpc.horizon_s / mpc.iterations / mpc.polish_* set the plan's horizon_s,
    iterations and polish section."""
    ex_file, pl_file = split_overrides(load_file(config_file) if config_file else {})
    ex_set, pl_set = split_overrides(parse_set(sets))
    ex_opt, pl_opt = split_overrides(nest(options or {}))
    if mode is not None:
        ex_opt["mode"] = mode
    scen = {k: v for k, v in sc.mpc.items() if k in ("duration_s", "replan_steps")}
    cfg = merge(default_config(), {"mpc": {"replan_steps": scen["replan_steps"]}} if "replan_steps" in scen else None)
    for part in (ex_file, ex_set, ex_opt):
        cfg = merge(cfg, part)
    if cfg["mode"] == "mpc" and cfg["duration_s"] <= 0:
        cfg["duration_s"] = float(scen.get("duration_s", MPC_DURATION_S))
    check_config(cfg)
    if cfg["tracking"]["xy_err_gain"] == 0:  # auto
        holes = bool(sc.step_circles or sc.step_rectangles)
        cfg["tracking"]["xy_err_gain"] = XY_ERR_GAIN_HOLES if cfg["mode"] == "open_loop" and holes else 1.0
    kind = vae_kind(vae_choice(cfg, sc))
    plan_opts: dict[str, Any] = {}
    if cfg["mode"] == "mpc":
        plan_opts = {"horizon_s": cfg["mpc"]["horizon_s"], "iterations": cfg["mpc"]["iterations"],
                     "polish": {"steps": cfg["mpc"]["polish_steps"], "lr": cfg["mpc"]["polish_lr"],
                                "only_steps": cfg["mpc"]["polish_steps"], "fine_steps": 0},
                     "goal_distance": {"rise_gain": cfg["mpc"]["rise_gain"]}, "select": {"rule": cfg["mpc"]["select"]}}
    pcfg = merge(plan_stage.default_config(), plan_stage.scenario_overrides(sc, kind))
    for part in (pl_file, pl_set, pl_opt, plan_opts, {"seed": cfg["seed"]}):
        pcfg = merge(pcfg, part)
    if cfg["mode"] == "mpc" and not cfg["mpc"]["match_old_ref"]:
        pcfg["weights"]["match_old_ref_abs"] = 0.0
    if cfg["mode"] == "mpc" and not cfg["mpc"]["hole_margin"]:
        pcfg["weights"]["step_obs_margin_feet"] = 0.0
    plan_stage.check_config(pcfg)
    return {"execute": cfg, "plan": pcfg}


def vae_choice(cfg: dict[str, Any], sc: Scenario) -> str:
    """The --vae name or path a run plans with."""
    if cfg["vae"]:
        return cfg["vae"]
    return MPC_VAE if cfg["mode"] == "mpc" else (sc.vae or "autoregressive")


def vae_kind(choice: str) -> str:
    """The model kind (autoregressive | spline) of a --vae name or path, from the artifact's attributes."""
    from stages import artifact

    path, _ = vae_path(choice)
    with artifact.open_artifact(path, "vae") as a:
        kind = a.h5.attrs.get("model", "")
    return kind.decode() if isinstance(kind, bytes) else str(kind)


@dataclasses.dataclass
class Inputs:
    """What :func:`run` needs, loaded. ``paths``: the input artifacts by role (for the manifest)."""

    scenario: Scenario
    policy: Any
    start: StartState
    model: Any = None  # a LatentModel, when the run plans
    vae_label: str = ""
    plan: dict | None = None  # a read plan artifact (open loop, or MPC's first plan)
    joint_pos0: np.ndarray | None = None
    start_info: dict = dataclasses.field(default_factory=dict)
    paths: dict[str, Path] = dataclasses.field(default_factory=dict)


def load_inputs(sc: Scenario, cfg: dict[str, Any], *, policy: str | Path | None = None, plan: str | Path | None = None,
                dataset: str | Path | None = None) -> Inputs:
    """Load the policy, the VAE (when the run plans), a plan artifact and the start state."""
    from stages.policy.store import load_policy
    from stages.vae import load_latent_model

    ex = cfg["execute"]
    policy_file = resolve_policy(policy)
    inp = Inputs(scenario=sc, policy=load_policy(policy_file), start=None, paths={"policy": policy_file})  # type: ignore[arg-type]
    if plan is not None:
        inp.plan = plan_stage.read_plan(plan)
        inp.paths["plan"] = Path(plan)
        check_plan_scene(inp.plan, sc, plan)
    if ex["mode"] == "mpc" or inp.plan is None or ex["vae"]:
        vae_file, inp.vae_label = vae_path(vae_choice(ex, sc))
        inp.model = load_latent_model(vae_file)
        inp.paths["vae"] = vae_file
        if inp.plan is not None:
            pid, mid = inp.plan["attrs"].get("vae_model_id", ""), getattr(inp.model, "model_id", "")
            if pid and mid and pid != mid:
                raise ArtifactError(f"{plan} was planned with VAE {inp.plan['attrs'].get('vae_path', '?')} (model id {pid}); "
                                    f"--vae {vae_choice(ex, sc)} is model {mid}: pass the VAE the plan was made with")
    ds = Path(dataset) if dataset is not None else shipped(DATASET)
    spec = ex["start"]
    if inp.plan is not None:
        inp.start = inp.plan["start"]
        inp.start_info = {"start": "plan"}
    else:
        inp.start, inp.start_info = make_start(spec, sc.start_xy, sc.start_yaw, ds if spec != "standing" else None)
        if spec != "standing":
            inp.paths["dataset"] = ds
            inp.joint_pos0 = dataset_joints(ds, spec)
    return inp


def check_plan_scene(plan: dict[str, Any], sc: Scenario, path: str | Path) -> None:
    """ArtifactError unless the plan artifact ``plan`` (:func:`stages.plan.stage.read_plan`) was planned for the
    scene of ``sc``: the same start, goals, obstacles and holes (:func:`stages.plan.scenario.scene_fingerprint`);
    a plan for another scene would be tracked and scored against goals it never aimed at."""
    stored = plan["scenario"]
    name = stored.get("name", "?") if isinstance(stored, dict) else "?"
    try:
        planned = parse_scenario(stored, f"{path}:scenario")
    except UsageError as exc:
        raise ArtifactError(f"{path} holds no readable scenario ({exc}); plan again with `gmmloco plan`") from None
    if scene_fingerprint(planned) != scene_fingerprint(sc):
        differ = [what for what, keys in (("start", ("start_xy", "start_yaw")),
                                          ("goals", ("goal_end", "goal_mid", "goal_sequence")),
                                          ("obstacles", ("circles", "rectangles")),
                                          ("holes", ("step_circles", "step_rectangles")))
                  if any(getattr(planned, k) != getattr(sc, k) for k in keys)] or ["geometry"]
        raise ArtifactError(f"{path} was planned for scenario {name!r}, not for {sc.name!r} "
                            f"({sc.source}): their {', '.join(differ)} differ; pass the plan's scenario or plan this "
                            f"one with `gmmloco plan --scenario {sc.source}`")


def dataset_joints(ds: Path, spec: str) -> np.ndarray:
    """Joint angles of a dataset start state (so the simulated robot starts exactly there)."""
    from stages.dataset.layout import open_dataset

    _, name, step = parse_start(spec)
    with open_dataset(ds) as d:
        return d.load(name, ("joint_pos",))["joint_pos"][step]


def mpc_settings(cfg: dict[str, Any], horizon_steps: int) -> MpcSettings:
    m = cfg["execute"]["mpc"]
    return MpcSettings(horizon_steps=horizon_steps, replan_steps=int(m["replan_steps"]), delay=int(m["delay"]),
                       delay_mode=str(m["delay_mode"]), match_old_ref=bool(m["match_old_ref"]),
                       replan_on_goal=bool(m["replan_on_goal"]), blend_steps=int(m["blend_steps"]),
                       predict_start=bool(m["predict_start"]))


def mpc_planner(model: Any, sc: Scenario, cfg: dict[str, Any]) -> MpcPlanner:
    """The MPC run's planner from a resolved config (:func:`resolve_config`), seeded by its ``seed``."""
    m = cfg["execute"]["mpc"]
    return MpcPlanner(model, sc, cfg["plan"], key=jax.random.PRNGKey(int(cfg["execute"]["seed"])),
                      replan_steps=int(m["replan_steps"]), replan_iterations=int(m["replan_iterations"]),
                      replan_samples=int(m["replan_samples"]), warm_start=bool(m["warm_start"]),
                      warm_std=float(m["warm_std"]), warm_init=str(m["warm_init"]), fallback=bool(m["fallback"]),
                      fallback_iterations=int(m["fallback_iterations"]), context_clip=float(m["context_clip"]),
                      # realtime: a fallback re-plan that cannot finish before the next slot is skipped
                      fallback_within_s=int(m["replan_steps"]) * CONTROL_DT if m["delay_mode"] == "realtime" else None)


def run(cfg: dict[str, Any], inputs: Inputs, *, progress: Any = None) -> ExecuteOutput:
    """Run one execution. cfg: :func:`resolve_config`'s result; inputs: :func:`load_inputs`'s."""
    ex, pcfg, sc = cfg["execute"], cfg["plan"], inputs.scenario
    if ex["mode"] == "open_loop":
        secs = 0.0
        if inputs.plan is None:
            spec = plan_stage.planner_spec(pcfg, inputs.model.kind, plan_stage.horizon_steps(pcfg, inputs.model.dt))
            res = plan_stage.run(pcfg, {"model": inputs.model, "scenario": sc, "start": inputs.start},
                                 planner=cached_planner(inputs.model, spec))
            plan_abs, secs = res.result.best_abs, res.metrics["plan_seconds"]
        else:
            plan_abs = inputs.plan["best_abs"]
        out = run_open_loop(inputs.policy, sc, inputs.start, plan_abs, ex, joint_pos0=inputs.joint_pos0,
                            plan_seconds=secs, progress=progress)
        return out
    planner = mpc_planner(inputs.model, sc, cfg)
    settings = mpc_settings(cfg, planner.horizon_steps)
    driver = RealtimeDriver(planner, settings) if ex["mpc"]["delay_mode"] == "realtime" else None
    return run_mpc(inputs.policy, sc, inputs.start, planner, settings, ex, joint_pos0=inputs.joint_pos0,
                   driver=driver, progress=progress)
