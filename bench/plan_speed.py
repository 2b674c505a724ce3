"""Planner wall time (thesis 4.4 / Fig. 42; issue #7): prints one JSON object.

Cases (K = 5 components x 50 samples per component, diagonal covariances, Table A.13):
  a  mpc      autoregressive VAE, 2 s horizon, 70 iterations    (Slalom: 3 boxes)
  b  ar6      autoregressive VAE, 6 s horizon, 200 iterations   (Wall Gap: 2 walls)
  c  spline6  spline VAE, 6 s horizon, 150 iterations           (Wall Gap)

Compile time is measured separately (ahead-of-time lowering + compilation); run times are the wall
time of the compiled call until the result is on the device (``block_until_ready``), repeated with
new PRNG keys. VAEs: ``--vae-ar`` / ``--vae-spline`` artifacts, else the shipped
``artifacts/vae-ar.h5`` / ``artifacts/vae-spline.h5`` if present, else untrained VAEs of the thesis
architecture (random weights: the same arithmetic, so the same timing; reported as "untrained").

Runs with only numpy, jax, flax, h5py, pyyaml on the path (GPU machine: ``PYTHONPATH=$PWD``)::

    python bench/plan_speed.py [--cases a,b,c] [--eta-search while,unrolled,parallel] [--repeats 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASES = {
    "a": {"name": "mpc", "kind": "autoregressive", "horizon_s": 2.0, "iterations": 70, "scenario": "slalom"},
    "b": {"name": "ar6", "kind": "autoregressive", "horizon_s": 6.0, "iterations": 200, "scenario": "wall_gap"},
    "c": {"name": "spline6", "kind": "spline", "horizon_s": 6.0, "iterations": 150, "scenario": "wall_gap"},
}


def load_model(kind: str, path: str | None):
    from stages.plan.testing import untrained_model

    default = ROOT / ("artifacts/vae-ar.h5" if kind == "autoregressive" else "artifacts/vae-spline.h5")
    p = Path(path) if path else default
    if p.exists():
        from stages.vae import load_latent_model

        m = load_latent_model(p)
        if m.kind != kind:
            raise SystemExit(f"{p} is a {m.kind} VAE, expected {kind}")
        return m, {"vae": str(p), "model_id": getattr(m, "model_id", "")}
    if path:
        raise SystemExit(f"{p} does not exist")
    return untrained_model(kind, size="thesis"), {"vae": "untrained (thesis architecture, random weights)"}


def run_case(case: dict, model, eta_search: str, repeats: int, components: int, samples: int) -> dict:
    import jax
    import numpy as np

    from stages.plan import stage
    from stages.plan.planner import Planner, build_task
    from stages.plan.scenario import load_scenario
    from stages.plan.start import make_start

    sc = load_scenario(case["scenario"])
    cfg = stage.resolve_config(sc, case["kind"], options={
        "horizon_s": case["horizon_s"], "iterations": case["iterations"], "components": components,
        "samples": samples}, sets=[f"gmmvi.eta_search={eta_search}"])
    T = stage.horizon_steps(cfg)
    planner = Planner(model, stage.planner_spec(cfg, case["kind"], T))
    start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
    task = build_task(sc, cfg, T)
    compile_s = planner.compile(start, task, jax.random.PRNGKey(0))
    times, cpu, rewards = [], [], []
    for r in range(repeats + 1):  # the first run also warms up (allocations, autotuning)
        c0 = time.process_time()
        out, dt = planner(start, task, jax.random.PRNGKey(r))
        if r > 0 or repeats == 0:
            times.append(dt)
            cpu.append(time.process_time() - c0)
            rewards.append(float(out.best_reward))
    times = np.asarray(times)
    return {
        "case": case["name"], "vae_kind": case["kind"], "horizon_s": case["horizon_s"], "horizon_steps": T,
        "iterations": case["iterations"], "components": components, "samples_per_component": samples,
        "param_dim": planner.dim, "eta_search": eta_search, "eta_search_used": planner.spec.gmmvi.eta_search,
        "compile_s": round(compile_s, 3),
        "run_s_min": float(times.min()), "run_s_median": float(np.median(times)), "run_s_all": times.round(5).tolist(),
        "process_cpu_s_median": float(np.median(cpu)),
        "ms_per_iteration_median": float(1e3 * np.median(times) / case["iterations"]),
        "iterations_per_second": float(case["iterations"] / np.median(times)),
        "best_reward_median": float(np.median(rewards)), "compilations": planner.num_compilations,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="a,b,c", help="comma list of a (mpc), b (ar6), c (spline6)")
    ap.add_argument("--eta-search", default="auto", help="comma list of auto, while, unrolled, parallel "
                    "(auto: while on CPU, parallel elsewhere; all give the same result)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs after a warm-up run")
    ap.add_argument("--components", type=int, default=5)
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--vae-ar", default=None)
    ap.add_argument("--vae-spline", default=None)
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args(argv)

    import jax

    models, sources = {}, {}
    results = []
    for c in args.cases.split(","):
        case = CASES[c.strip()]
        kind = case["kind"]
        if kind not in models:
            models[kind], sources[kind] = load_model(kind, args.vae_ar if kind == "autoregressive" else args.vae_spline)
        for eta in args.eta_search.split(","):
            t0 = time.perf_counter()
            r = run_case(case, models[kind], eta.strip(), args.repeats, args.components, args.samples)
            r.update(sources[kind])
            r["case_total_s"] = round(time.perf_counter() - t0, 2)
            results.append(r)
            print(f"# {r['case']} eta={r['eta_search']}: compile {r['compile_s']:.1f} s, run {r['run_s_median'] * 1e3:.1f} ms "
                  f"({r['iterations_per_second']:.1f} it/s)", file=sys.stderr, flush=True)
    dev = jax.devices()[0]
    doc = {
        "bench": "plan_speed",
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__, "python": platform.python_version(), "cpu_count": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "results": results,
    }
    text = json.dumps(doc, indent=1)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
