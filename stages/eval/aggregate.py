"""Success of one run and the aggregate over an evaluation's runs.

Success (the eval issue's definition):

- MPC: every goal of the sequence reached at least once within the run (``goals_visited == goals_total``),
  no fall, zero collision steps, zero foot contacts in step obstacles (a foot whose sphere touches the
  floor at a point inside a hole, :func:`stages.execute.metrics.hole_contacts`; feet passing a hole's edge
  in the air at lift-off or touchdown, within the 1 cm of the policy's contact label, are counted apart as
  ``step_obstacle_near_contacts`` and do not fail a run);
- open loop: every goal the plan passes before its end (the 2 Goal's mid goal) passed within the
  scenario's ``goals.reach_tolerance`` in order (``goals_visited >= goals_before_end``; before 2026-12-18
  only the end counted) and the final base xy within that tolerance of the end goal
  (``final_goal_error_m``), the rest the same.

The aggregate reports the success rate with a 95 % Wilson score interval (Wilson 1927: for k successes
of n, centre (p + z^2 / 2n) / (1 + z^2 / n), half width z sqrt(p (1 - p) / n + z^2 / 4n^2) / (1 + z^2 / n),
z = 1.96), the mean goals, the rates of runs with a collision / hole contact / fall, the time to complete,
plan time percentiles over all plans of all runs and the real-time factor.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n; (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # exact at the ends (k = 0: lower bound 0; k = n: upper bound 1), where rounding would leave 1e-16
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def failures(m: Mapping[str, Any], mode: str, reach_tolerance: float) -> list[str]:
    """Why a run is not a success ([] = success); each entry starts with its kind (goals, end, fell,
    collision, holes)."""
    why = []
    if mode == "mpc":
        if m["goals_visited"] < m["goals_total"] or m["goals_total"] == 0:
            why.append(f"goals {m['goals_visited']}/{m['goals_total']}")
    else:
        before = m.get("goals_before_end") or 0  # the mid goal (records before 2026-12-18: not kept)
        if m["goals_visited"] < before:  # a goal before the end not passed (the end: below)
            why.append(f"goals {m['goals_visited']}/{before} before the end")
        err = m.get("final_goal_error_m")
        if err is None or not err <= reach_tolerance:
            plan = m.get("reference_goal_error_m")
            why.append("end: no goal" if err is None else f"end {err:.2f} m from the goal"
                       + ("" if plan is None else f" (plan {plan:.2f} m)"))
    if m["fell"]:
        why.append("fell")
    if m["collision_steps"] > 0:
        why.append(f"collision {m['collision_steps']} steps")
    if m["step_obstacle_contacts"] > 0:
        ref = m.get("reference_hole_steps")
        why.append(f"holes {m['step_obstacle_contacts']} foot-steps" + ("" if ref is None else f" (reference {ref})"))
    return why


def _stats(values: Sequence[float | None]) -> dict[str, Any]:
    v = np.asarray([x for x in values if x is not None], float)
    if v.size == 0:
        return {"runs": 0, "mean": None, "median": None, "max": None}
    return {"runs": int(v.size), "mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}


def _rate(flags: Sequence[bool]) -> float | None:
    return float(np.mean(flags)) if len(flags) else None


def summarise(records: Sequence[Mapping[str, Any]], mode: str) -> dict[str, Any]:
    """The aggregate of per-run records (each: seed, success, failures, metrics), in seed order."""
    recs = sorted(records, key=lambda r: r["seed"])
    ms = [r["metrics"] for r in recs]
    n = len(recs)
    k = sum(bool(r["success"]) for r in recs)
    lo, hi = wilson_interval(k, n)
    plans = np.asarray([s for m in ms for s in m["plan_seconds"]], float)
    # MPC: each run's first plan is the cold one with the full budget; the replans are what must keep pace
    replans = np.asarray([s for m in ms for s in m["plan_seconds"][1:]], float) if mode == "mpc" else np.zeros(0)
    dur = sum(m["duration_s"] for m in ms)
    wall = sum(m["wall_seconds"] for m in ms)
    kinds = Counter(f.split(" ")[0].rstrip(":") for r in recs for f in r["failures"])
    return {
        "mode": mode,
        "runs": n,
        "successes": k,
        "success_rate": k / n if n else None,
        "success_ci95": [lo, hi],
        "goals_total": _stats([m["goals_total"] for m in ms])["mean"],
        "mean_goals_reached": _stats([m["goals_reached"] for m in ms])["mean"],
        "mean_goals_visited": _stats([m["goals_visited"] for m in ms])["mean"],
        "collision_rate": _rate([m["collision_steps"] > 0 for m in ms]),
        "mean_collision_steps": _stats([m["collision_steps"] for m in ms])["mean"],
        "hole_contact_rate": _rate([m["step_obstacle_contacts"] > 0 for m in ms]),
        "mean_hole_contacts": _stats([m["step_obstacle_contacts"] for m in ms])["mean"],
        # feet within 1 cm of the floor over a hole (the policy's contact label; absent in older records)
        "near_hole_contact_rate": _rate([m["step_obstacle_near_contacts"] > 0 for m in ms
                                         if m.get("step_obstacle_near_contacts") is not None]),
        # runs whose followed reference itself put a stance in a hole (absent in older records)
        "reference_hole_rate": _rate([m["reference_hole_steps"] > 0 for m in ms if m.get("reference_hole_steps") is not None]),
        "fall_rate": _rate([bool(m["fell"]) for m in ms]),
        "time_to_complete_s": _stats([m.get("time_all_goals_s") for m in ms]),
        "final_goal_error_m": _stats([m.get("final_goal_error_m") for m in ms]),
        "reference_goal_error_m": _stats([m.get("reference_goal_error_m") for m in ms]),
        "plans": int(plans.size),
        "plan_seconds_p50": float(np.percentile(plans, 50)) if plans.size else None,
        "plan_seconds_p95": float(np.percentile(plans, 95)) if plans.size else None,
        "replan_seconds_p50": float(np.percentile(replans, 50)) if replans.size else None,
        "replan_seconds_p95": float(np.percentile(replans, 95)) if replans.size else None,
        # MPC delays (control steps, each run's replans; absent in records written before they were kept)
        "mean_delay_steps": _stats([m.get("mean_delay_steps") for m in ms])["mean"],
        "max_delay_steps": _stats([m.get("max_delay_steps") for m in ms])["max"],
        "missed_replans": _stats([m.get("missed_replans") for m in ms])["mean"],
        "realtime_factor_mean": _stats([m.get("realtime_factor") for m in ms])["mean"],
        "realtime_factor_total": dur / wall if wall > 0 else None,
        "failure_kinds": dict(sorted(kinds.items())),
        "seeds": [r["seed"] for r in recs],
        "failed_seeds": [r["seed"] for r in recs if not r["success"]],
    }
