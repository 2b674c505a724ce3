"""Plan every built-in scenario with the shipped (or given) VAEs; write plan artifacts and print one
JSON object with goal error, obstacle / step-obstacle violations, reward and timing per plan.

The 4.3 scenarios run with both VAEs (their thesis iteration counts: AR 600 on the step scenarios,
200 otherwise; spline 150) and a 6 s horizon; the 4.4 MPC scenarios make one open-loop 2 s plan
towards their first goal with the autoregressive VAE (70 iterations). Needs only numpy, jax, flax,
h5py, pyyaml (no matplotlib: draw the PNGs afterwards with ``gmmloco plan --replot PLAN --plot PNG``)::

    python bench/plan_scenarios.py --out-dir plans [--vae-ar artifacts/vae-ar.h5] [--vae-spline ...]
        [--scenarios wall_gap,slalom] [--kinds autoregressive,spline] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SHIPPED = {"autoregressive": ROOT / "artifacts/vae-ar.h5", "spline": ROOT / "artifacts/vae-spline.h5"}
SHORT = {"autoregressive": "ar", "spline": "spline"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out-dir", required=True)
    ap.add_argument("--vae-ar", default=str(SHIPPED["autoregressive"]))
    ap.add_argument("--vae-spline", default=str(SHIPPED["spline"]))
    ap.add_argument("--scenarios", default="", help="comma list of scenario ids (default: all built-ins)")
    ap.add_argument("--kinds", default="autoregressive,spline")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=None, help="override every scenario's iteration count")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)

    import jax

    from stages import artifact
    from stages.plan import stage
    from stages.plan.scenario import builtin_paths, load_scenario
    from stages.plan.start import make_start
    from stages.vae import load_latent_model

    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"autoregressive": Path(args.vae_ar), "spline": Path(args.vae_spline)}
    kinds = [k for k in args.kinds.split(",") if k]
    models = {}
    for k in kinds:
        if not paths[k].exists():
            print(f"# {k}: {paths[k]} missing, skipped", file=sys.stderr)
            continue
        models[k] = load_latent_model(paths[k])
    ids = [s for s in args.scenarios.split(",") if s] or list(builtin_paths())
    rows = []
    for sid in ids:
        sc = load_scenario(sid)
        for kind, model in models.items():
            if sc.thesis == "4.4" and kind != "autoregressive":
                continue  # the thesis runs the MPC scenarios with the autoregressive VAE only
            options = {"seed": args.seed, "iterations": args.iterations}
            cfg = stage.resolve_config(sc, kind, options=options)
            start, info = make_start("standing", sc.start_xy, sc.start_yaw)
            t0 = time.perf_counter()
            res = stage.run(cfg, {"model": model, "scenario": sc, "start": start}, key=jax.random.PRNGKey(args.seed))
            path = out_dir / f"{sid}-{SHORT[kind]}.h5"
            m = artifact.make_manifest("plan", config=cfg, seed=args.seed, inputs={"vae": paths[kind]},
                                       command="bench/plan_scenarios.py")
            m.metrics.update({"start": info, "vae_model_id": getattr(model, "model_id", "")})
            stage.write_plan(path, res, m, force=args.force,
                             vae_info={"kind": kind, "model_id": getattr(model, "model_id", ""), "path": str(paths[kind])})
            r = stage.json_result(res, kind, {"id": sid, "plan": str(path), "total_s": round(time.perf_counter() - t0, 2)})
            r.pop("terms", None)
            rows.append(r)
            print(f"# {sid} {kind}: goal error {r['goal_error_m']}, violations {r['obstacle_violation_steps']}/"
                  f"{r['step_obstacle_violation_steps']}, {r['plan_seconds']:.2f} s", file=sys.stderr, flush=True)
    dev = jax.devices()[0]
    doc = {"bench": "plan_scenarios", "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
           "jax": jax.__version__, "vaes": {k: str(paths[k]) for k in models}, "plans": rows}
    text = json.dumps(doc, indent=1)
    (out_dir / "summary.json").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
