"""Batched planning speed (issue 39): ``Planner.plan_batch`` at several batch sizes, and whole evals with the
planner service on and off.

    python bench/plan_batch.py batch [--spec mpc|open_loop|both] [--sizes 1,4,16,64] [--iterations N]
                                     [--repeats 3] [--out FILE.json]
    python bench/plan_batch.py eval --scenario slalom [--mpc] [--seeds 0-63] [--service on,off]
                                    [--off-seeds 0-15] [--workers N] [--set KEY=V ...] [--vae NAME]
                                    [--duration S] [--out FILE.json]

batch: the planner of one spec on the shipped VAE, on whatever device JAX has. ``mpc``: an MPC replan
(slalom, 2 s horizon, the execute defaults: 5 GMMVI iterations, 20 samples per component, polish 60),
``open_loop``: an open-loop plan (step_crosswalk, AR VAE, its plan config: 6 s, 600 iterations;
``--iterations`` shortens it). For every batch size B: the compilation of the batched planner, then
``--repeats`` batches of B requests (the scene's start and task, B different seeds); per batch size the
median batch seconds, plans per second (B / batch seconds) and the latency of a plan in the batch (the
batch seconds: each plan waits for its batch). Row ``lone`` is ``Planner.plan`` (unbatched) for
comparison.

eval: ``gmmloco eval`` of the given scenario with ``--planner-service`` and with ``--no-planner-service``
(``--service``: which, in that order, e.g. ``on,off,on``), each a fresh process with its own output and
a fresh compilation cache folder (``--cache``: one for all, e.g. to compare runs on a warm cache); the off run may take fewer seeds
(``--off-seeds``, e.g. on a GPU where per-process planners are slow). Reports each run's wall seconds
(compilation included), success, plan seconds p50 / p95 (for MPC: the replans, as the runs waited for
them) and the service's batch statistics.

Speed is measured here, never asserted in tests. Numbers are for the machine this runs on (say how
loaded it was).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")


def machine() -> str:
    import jax

    d = jax.devices()[0]
    dev = "cpu" if d.platform == "cpu" else str(getattr(d, "device_kind", d.platform))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{platform.node()} {platform.machine()} {os.cpu_count()} cores, JAX device {dev}, load {load:.1f}"


def spec_setup(which: str, iterations: int | None):
    """(planner, start, task, iterations) of the bench spec ``which``."""
    import dataclasses

    from stages.execute import stage as ex_stage
    from stages.execute.planning import MpcPlanner
    from stages.plan import stage as plan_stage
    from stages.plan.planner import build_task, shared_planner
    from stages.plan.scenario import load_scenario
    from stages.plan.start import make_start
    from stages.shipped import vae_path
    from stages.vae import load_latent_model

    if which == "mpc":
        sc = load_scenario("slalom")
        cfg = ex_stage.resolve_config(sc, mode="mpc")
        model = load_latent_model(vae_path(ex_stage.vae_choice(cfg["execute"], sc))[0])
        mp = ex_stage.mpc_planner(model, sc, cfg)
        m = cfg["execute"]["mpc"]
        start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
        n = iterations or mp.replan_iterations
        assert isinstance(mp, MpcPlanner) and mp.replan.spec.samples_per_component == int(m["replan_samples"])
        return mp.replan, start, mp.task(tuple(sc.goal_sequence[0])), n
    sc = load_scenario("step_crosswalk")
    cfg = ex_stage.resolve_config(sc, mode="open_loop", options={"vae": "autoregressive"})
    pcfg = cfg["plan"]
    model = load_latent_model(vae_path("autoregressive")[0])
    T = plan_stage.horizon_steps(pcfg, model.dt)
    spec = plan_stage.planner_spec(pcfg, model.kind, T)
    if iterations:
        spec = dataclasses.replace(spec, iterations=max(spec.iterations, iterations))
    start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
    return shared_planner(model, spec), start, build_task(sc, pcfg, T), iterations or int(pcfg["iterations"])


def bench_batch(args) -> dict:
    import jax

    from stages.compile_cache import use_compile_cache

    use_compile_cache()
    specs = ("mpc", "open_loop") if args.spec == "both" else (args.spec,)
    report = {"machine": machine(), "part": "batch", "specs": {}}
    for which in specs:
        planner, start, task, n = spec_setup(which, args.iterations)
        key = np.asarray(jax.random.PRNGKey(0))
        rows = []
        t0 = time.perf_counter()
        c = planner.compile(start, task, key)
        lone = [planner.plan(start, task, np.asarray(jax.random.PRNGKey(r)), iterations=n)[1] for r in range(args.repeats)]
        rows.append({"batch": "lone", "compile_s": round(c, 2), "batch_s": float(np.median(lone)),
                     "plans_per_s": 1.0 / float(np.median(lone)), "latency_s": float(np.median(lone))})
        print(json.dumps({"spec": which, **rows[-1]}), file=sys.stderr, flush=True)
        for B in args.sizes:
            c = planner.compile_batch(start, task, key, B)
            secs = []
            for r in range(args.repeats):
                keys = [np.asarray(jax.random.PRNGKey(1000 * r + i)) for i in range(B)]
                secs.append(planner.plan_batch([start] * B, [task] * B, keys, [n] * B, batch_size=B)[1])
            s = float(np.median(secs))
            rows.append({"batch": B, "compile_s": round(c, 2), "batch_s": s, "plans_per_s": B / s, "latency_s": s,
                         "latency_vs_lone": s / rows[0]["latency_s"]})
            print(json.dumps({"spec": which, **rows[-1]}), file=sys.stderr, flush=True)
        report["specs"][which] = {"iterations": n, "samples": planner.spec.samples_per_component,
                                  "components": planner.spec.num_components, "horizon_steps": planner.horizon_steps,
                                  "polish_steps": planner.spec.polish_steps, "repeats": args.repeats,
                                  "wall_s": round(time.perf_counter() - t0, 1), "rows": rows}
    return report


def bench_eval(args) -> dict:
    work = Path(tempfile.mkdtemp(prefix="gmmloco-plan-batch-"))
    report = {"machine": machine(), "part": "eval", "scenario": args.scenario, "mode": "mpc" if args.mpc else "open_loop",
              "runs": []}
    for i, mode in enumerate(args.service.split(",")):
        if mode not in ("on", "off"):
            raise SystemExit(f"--service takes on and/or off (e.g. on,off,on), got {mode!r}")
        seeds = args.off_seeds if mode == "off" and args.off_seeds else args.seeds
        out = work / f"eval-{i}-{mode}.h5"
        cmd = [sys.executable, "-m", "gmmloco_cli", "eval", "--scenario", args.scenario, "--seeds", seeds,
               "--out", str(out), "--json", "--planner-service" if mode == "on" else "--no-planner-service"]
        cmd += ["--mpc"] if args.mpc else []
        cmd += ["--workers", str(args.workers)] if args.workers else []
        cmd += ["--vae", args.vae] if args.vae else []
        cmd += ["--duration", str(args.duration)] if args.duration else []
        for s in args.set:
            cmd += ["--set", s]
        cache = args.cache or str(work / f"jaxcache-{i}-{mode}")
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]),
               "JAX_COMPILATION_CACHE_DIR": cache}
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
        row = {"service": mode, "seeds": seeds, "wall_s": round(time.perf_counter() - t0, 1), "rc": proc.returncode}
        try:
            res = json.loads(proc.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            row["error"] = (proc.stderr.strip().splitlines() or ["(no output)"])[-1][:300]
        else:
            row.update({k: res.get(k) for k in ("runs", "successes", "success_rate", "plan_seconds_p50", "plan_seconds_p95",
                                                "realtime_factor_total", "wall_seconds", "planner_service")})
        report["runs"].append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="part", required=True)
    b = sub.add_parser("batch")
    b.add_argument("--spec", default="both", choices=("mpc", "open_loop", "both"))
    b.add_argument("--sizes", default="1,4,16,64", type=lambda s: [int(x) for x in s.split(",")])
    b.add_argument("--iterations", type=int, default=None, help="GMMVI iterations of every plan [the spec's]")
    b.add_argument("--repeats", type=int, default=3)
    e = sub.add_parser("eval")
    e.add_argument("--scenario", required=True)
    e.add_argument("--mpc", action="store_true")
    e.add_argument("--seeds", default="0-63")
    e.add_argument("--off-seeds", default=None, help="seeds of the service-off run [--seeds]")
    e.add_argument("--service", default="on,off")
    e.add_argument("--workers", type=int, default=None)
    e.add_argument("--vae", default=None)
    e.add_argument("--duration", type=float, default=None)
    e.add_argument("--set", action="append", default=[])
    e.add_argument("--cache", default=None, help="one compilation cache folder for both runs [a fresh one each]")
    for p in (b, e):
        p.add_argument("--out", default=None)
    args = ap.parse_args()
    report = bench_batch(args) if args.part == "batch" else bench_eval(args)
    text = json.dumps(report, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
