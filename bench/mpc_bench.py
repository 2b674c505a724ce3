"""MPC speed: the planner per replan (cold vs warm, with the plans' rewards), the loop without the planner,
and the whole ``execute --mpc`` run.

    python bench/mpc_bench.py [--scenario slalom] [--duration 20] [--seed 0] [--parts planner,loop,execute]
                              [--set mpc.replan_iterations=5 ...] [--variant NAME:KEY=V,KEY=V ...] [--no-thesis]
                              [--out FILE.json]

planner: one MPC run with the configured replans (mpc.replan_iterations, mpc.replan_samples,
mpc.warm_start, polish.*); at every replan the same request is also planned as the thesis does (cold, 70
iterations from scratch, no polish), so both are timed on identical inputs and their best rewards (same
task) compared (``--no-thesis`` skips that). Reports p50/p95 seconds of each and the configured - thesis
reward difference, and how many configured plans still violate an obstacle or hole.
``--variant fast:mpc.polish_steps=30,mpc.polish_lr=0.5`` (repeatable) plans every request once more with
those execute/plan keys on top of the configured ones: its seconds and its reward minus the configured
plan's, on the same requests (the run itself follows the configured plans).
loop: the same scenario with a planner that answers every request instantly with a replayed plan: what
the loop costs without planning (simulation + policy + reference conversions + logging), as control
steps per second and a real-time factor; the profile of one replan cycle by phase.
execute: the whole ``gmmloco execute --mpc`` (stage.run) with the configured defaults, its real-time factor.
Speed is measured here, never asserted in tests. Numbers are for the machine this runs on.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")


def _pct(v: list[float]) -> dict:
    a = np.asarray(v, float)
    if a.size == 0:
        return {}
    return {"n": int(a.size), "p50_s": float(np.percentile(a, 50)), "p95_s": float(np.percentile(a, 95)),
            "max_s": float(a.max()), "mean_s": float(a.mean())}


def _setup(args, warm: bool | None):
    from stages.execute import stage
    from stages.plan.scenario import load_scenario

    sc = load_scenario(args.scenario)
    opts = {"seed": args.seed, "duration_s": args.duration}
    if warm is not None:
        opts["mpc.warm_start"] = warm
    cfg = stage.resolve_config(sc, mode="mpc", sets=args.set, options=opts)
    return sc, cfg, stage.load_inputs(sc, cfg)


class ComparingPlanner:
    """Plans every request as configured (what the loop uses), as the thesis does and with each variant
    (for comparison); the loop gets the configured plan."""

    def __init__(self, planner, thesis_planner, variants=None):
        from stages.execute.planning import violation_steps  # stages is importable only once main() has run

        self.violation_steps = violation_steps
        self.planner, self.thesis = planner, thesis_planner
        self.variants = dict(variants or {})
        self.horizon_steps = planner.horizon_steps
        self.rows = []

    def compile(self, start, goal):
        secs = self.planner.compile(start, goal) + (self.thesis.compile(start, goal) if self.thesis else 0.0)
        return secs + sum(v.compile(start, goal) for v in self.variants.values())

    def plan(self, request):
        res, secs, was_warm = self.planner.plan(request)
        row = {"warm": was_warm, "s": secs, "reward": float(res.best_reward), "violation_steps": self.violation_steps(res)}
        if self.thesis is not None:
            res_t, s_t, _ = self.thesis.plan(request._replace(previous=None))
            row.update(thesis_s=s_t, thesis_reward=float(res_t.best_reward))
        row["variants"] = {}
        for name, v in self.variants.items():
            res_v, s_v, _ = v.plan(request)
            row["variants"][name] = (s_v, float(res_v.best_reward), self.violation_steps(res_v))
        self.rows.append(row)
        return res, secs, was_warm


def _variant_keys(args) -> dict:
    """--variant NAME:KEY=V,KEY=V -> {name: [KEY=V, ...]}."""
    out = {}
    for spec in args.variant:
        name, _, keys = spec.partition(":")
        if not name or not keys:
            raise SystemExit(f"--variant {spec!r}: expected NAME:KEY=VALUE[,KEY=VALUE]")
        out[name] = keys.split(",")
    return out


def _variant_report(name, keys, rows) -> dict:
    """One variant's replan seconds and its reward minus the configured plan's, over the replans."""
    diff = [r["variants"][name][1] - r["reward"] for r in rows]
    return {"keys": ",".join(keys), "replan": _pct([r["variants"][name][0] for r in rows]),
            "reward_minus_configured": {"mean": float(np.mean(diff)) if diff else None,
                                        "median": float(np.median(diff)) if diff else None},
            # plans whose best plan has the body in an obstacle or a foot in a hole (exact geometry), and their steps
            "violating_plans": sum(r["variants"][name][2] > 0 for r in rows),
            "violation_steps": sum(r["variants"][name][2] for r in rows)}


def bench_planner(args) -> dict:
    import jax

    from stages.execute import stage
    from stages.execute.mpc import run_mpc
    from stages.execute.planning import MpcPlanner
    from stages.execute.stage import mpc_settings

    sc, cfg, inp = _setup(args, warm=None)
    ex, pcfg, m = cfg["execute"], cfg["plan"], cfg["execute"]["mpc"]
    key = jax.random.PRNGKey(int(ex["seed"]))
    planner = stage.mpc_planner(inp.model, sc, cfg)
    thesis_cfg = {**pcfg, "iterations": 70, "polish": {**pcfg["polish"], "steps": 0}}
    thesis = None if args.no_thesis else MpcPlanner(inp.model, sc, thesis_cfg, key=key,
                                                     replan_steps=int(m["replan_steps"]))
    variant_keys = _variant_keys(args)
    opts = {"seed": args.seed, "duration_s": args.duration}
    variants = {name: stage.mpc_planner(inp.model, sc, stage.resolve_config(sc, mode="mpc", sets=[*args.set, *keys],
                                                                            options=opts))
                for name, keys in variant_keys.items()}
    cp = ComparingPlanner(planner, thesis, variants)
    t0 = time.perf_counter()
    out = run_mpc(inp.policy, sc, inp.start, cp, mpc_settings(cfg, planner.horizon_steps), ex, joint_pos0=inp.joint_pos0)
    rows = cp.rows[1:]  # the first plans
    diff = [r["reward"] - r["thesis_reward"] for r in rows if "thesis_reward" in r]
    return {"scenario": sc.name, "duration_s": ex["duration_s"], "first_iterations": pcfg["iterations"],
            "samples": pcfg["samples"], "components": pcfg["components"],
            "replan_iterations": m["replan_iterations"] or pcfg["iterations"],
            "replan_samples": m["replan_samples"] or pcfg["samples"], "warm_start": m["warm_start"],
            "polish": pcfg["polish"], "replans": len(rows),
            "first_plan_s": cp.rows[0]["s"], "replan": _pct([r["s"] for r in rows]),
            "thesis_replan": _pct([r["thesis_s"] for r in rows if "thesis_s" in r]),
            "reward_minus_thesis": {"mean": float(np.mean(diff)) if diff else None,
                                    "median": float(np.median(diff)) if diff else None,
                                    "better_fraction": float(np.mean(np.asarray(diff) > 0)) if diff else None},
            "variants": {name: _variant_report(name, keys, rows) for name, keys in variant_keys.items()},
            "fallback_replans": planner.fallbacks,
            "violating_plans": sum(r["violation_steps"] > 0 for r in rows),
            "violation_steps": sum(r["violation_steps"] for r in rows),
            "rollout_goals_visited": out.metrics["goals_visited"], "rollout_fell": out.metrics["fell"],
            "wall_s": time.perf_counter() - t0}


class ReplayPlanner:
    """Answers every request at once with one fixed plan (the first real plan)."""

    def __init__(self, real, start, goal):
        from stages.execute.mpc import PlanRequest

        self.horizon_steps = real.horizon_steps
        real.compile(start, goal)
        self.result, _, _ = real.plan(PlanRequest(start, goal, None, None, 0, None, 0))

    def compile(self, start, goal):
        return 0.0

    def plan(self, request):
        return self.result, 0.0, False


def bench_loop(args) -> dict:
    import jax

    from stages.execute.mpc import run_mpc
    from stages.execute.planning import MpcPlanner
    from stages.execute.stage import mpc_settings

    sc, cfg, inp = _setup(args, warm=False)
    ex, pcfg, m = cfg["execute"], cfg["plan"], cfg["execute"]["mpc"]
    real = MpcPlanner(inp.model, sc, pcfg, key=jax.random.PRNGKey(0), replan_steps=int(m["replan_steps"]))
    goal = tuple(sc.goal_sequence[0]) if sc.goal_sequence else sc.active_end_goal
    rp = ReplayPlanner(real, inp.start, goal)
    settings = mpc_settings(cfg, real.horizon_steps)
    run_mpc(inp.policy, sc, inp.start, rp, settings, {**ex, "duration_s": 2.0})  # warm-up (allocations, first calls)
    t0 = time.perf_counter()
    out = run_mpc(inp.policy, sc, inp.start, rp, settings, ex, joint_pos0=inp.joint_pos0)
    wall = time.perf_counter() - t0
    steps = len(out.log["time"]) - 1
    prof = cProfile.Profile()  # a second, profiled run for the breakdown (the profiler slows it down)
    prof.enable()
    run_mpc(inp.policy, sc, inp.start, rp, settings, ex, joint_pos0=inp.joint_pos0)
    prof.disable()
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(18)
    phases = {}
    st = pstats.Stats(prof)
    for (fname, _, func), (_, _, _, cum, _) in st.stats.items():
        for label, (f, fn) in {"runner.step": ("runner.py", "step"), "mj_step": ("~", "<built-in method mujoco._functions.mj_step>"),
                               "observe": ("runner.py", "observe"), "policy.act": ("store.py", "act"),
                               "collisions": ("scene.py", "robot_obstacle_contacts"),
                               "start_optimisation": ("mpc.py", "start_optimisation"), "apply_plan": ("mpc.py", "apply_plan"),
                               "record": ("run.py", "_record")}.items():
            if fname.endswith(f) and func == fn:
                phases[label] = phases.get(label, 0.0) + cum
    return {"scenario": sc.name, "control_steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
            "realtime_factor": steps * 0.02 / wall,
            "profiled_phase_seconds_per_replan_cycle": {k: v / max(1, steps / 50) for k, v in sorted(phases.items())},
            "profile_top": s.getvalue().splitlines()[:40]}


def bench_execute(args) -> dict:
    from stages.execute import stage

    sc, cfg, inp = _setup(args, warm=None)
    t0 = time.perf_counter()
    out = stage.run(cfg, inp)
    mt = out.metrics
    return {"scenario": sc.name, "duration_s": mt["duration_s"], "wall_s": time.perf_counter() - t0,
            "loop_wall_s": mt["wall_seconds"], "realtime_factor": mt["realtime_factor"],
            "plan": _pct(mt["plan_seconds"][1:]), "first_plan_s": mt["plan_seconds"][0],
            "warm_start": cfg["execute"]["mpc"]["warm_start"], "goals_visited": mt["goals_visited"],
            "goals_total": mt["goals_total"], "fell": mt["fell"], "collision_steps": mt["collision_steps"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--parts", default="planner,loop,execute")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--no-thesis", action="store_true", help="planner: skip the thesis-budget comparison plan")
    ap.add_argument("--variant", action="append", default=[], help="NAME:KEY=V,KEY=V (planner part; repeatable)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    import jax

    res = {"machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
                       "jax_backend": jax.default_backend(), "devices": [str(d) for d in jax.devices()],
                       "jax": jax.__version__},
           "args": vars(args)}
    for part in args.parts.split(","):
        t0 = time.perf_counter()
        res[part] = {"planner": bench_planner, "loop": bench_loop, "execute": bench_execute}[part](args)
        print(f"{part}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    text = json.dumps(res, indent=1)
    if args.out:
        Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
