"""Planner evaluation like thesis 4.3: N start states x G goals x S seeds on one compiled planner.

Start states come from the dataset (random validation trajectories and steps, placed at the scenario's
start, or at positions drawn from ``start.sample``); without a dataset the standing pose is used with
sampled start positions. Goals are drawn from the scenario's ``goals.sample`` section.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import numpy as np

from stages.plan.planner import Planner, build_task
from stages.plan.rewards import COMMON_TERMS
from stages.plan.scenario import Scenario
from stages.plan.stage import first_step, horizon_steps, plan_metrics, planner_spec
from stages.plan.start import make_start, sample_cases


def _stats(values: list[float | None]) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None], float)
    if v.size == 0:
        return {"mean": None, "std": None, "median": None, "max": None}
    return {"mean": float(v.mean()), "std": float(v.std()), "median": float(np.median(v)), "max": float(v.max())}


def evaluate(cfg: dict[str, Any], model: Any, scenario: Scenario, *, starts: int, goals: int = 2, seeds: int = 2,
             dataset: str | Path | None = None, seed: int = 0, progress: Any = None) -> tuple[dict, list[dict]]:
    """Returns (summary, runs). ``progress(done, total)`` is called after every run."""
    rng = np.random.default_rng(seed)
    T = horizon_steps(cfg, model.dt)
    planner = Planner(model, planner_spec(cfg, model.kind, T))
    use_dataset = dataset is not None and Path(dataset).exists()
    cases = sample_cases(scenario, rng, starts=starts, goals=goals, dataset_path=dataset if use_dataset else None)
    total, runs = starts * goals * seeds, []
    start = None
    for i, (spec, sc_ij) in enumerate(cases):
        if i % goals == 0:  # a new start state (cases are start-major)
            start, _ = make_start(spec, sc_ij.start_xy, sc_ij.start_yaw, dataset)
        task = build_task(sc_ij, cfg, T)
        for s in range(seeds):
            key = jax.random.PRNGKey(cfg["seed"] + 1000 * s)
            compile_s = planner.compile(start, task, key)
            res, seconds = planner.plan(start, task, key)
            m = plan_metrics(res, sc_ij, start, cfg, first_step(model, planner, res, start), seconds, compile_s)
            comp_terms = planner.terms(res.component_z, start, task)
            terms = {k: np.asarray(v) for k, v in res.trace["best_aux"].items()}
            runs.append({
                "start": spec, "start_xy": list(sc_ij.start_xy), "goal_end": sc_ij.active_end_goal,
                "goal_mid": sc_ij.goal_mid, "seed": s, **m,
                "common_reward": sum(terms[k] for k in COMMON_TERMS),
                "final_common_reward": m["common_reward"],
                "time_s": np.arange(1, cfg["iterations"] + 1) * (seconds / cfg["iterations"]),
                "component_common_reward": sum(np.asarray(comp_terms[k]) for k in COMMON_TERMS),
            })
            if progress is not None:
                progress(len(runs), total)
    summary = {
        "scenario": scenario.name,
        "runs": len(runs),
        "start_states": starts, "goals_per_start": goals, "seeds": seeds,
        "start_source": "dataset" if use_dataset else "standing",
        "compilations": planner.num_compilations,
        "common_reward": _stats([r["final_common_reward"] for r in runs]),
        "start_mismatch": _stats([r["start_mismatch"] for r in runs]),
        "obstacle_violation_steps": _stats([r["obstacle_violation_steps"] for r in runs]),
        "step_obstacle_violation_steps": _stats([r["step_obstacle_violation_steps"] for r in runs]),
        "iterations_per_second": _stats([r["iterations_per_second"] for r in runs]),
        "plan_seconds": _stats([r["plan_seconds"] for r in runs]),
        "goal_error_m": _stats([r["goal_error_m"] for r in runs]),
        "runs_with_obstacle_violations": int(sum(r["obstacle_violation_steps"] > 0 for r in runs)),
        "runs_with_step_violations": int(sum(r["step_obstacle_violation_steps"] > 0 for r in runs)),
    }
    return summary, runs
