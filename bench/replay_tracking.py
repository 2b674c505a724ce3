"""Track the same open-loop plans with different execute settings (the policy side of open-loop success).

Planning is the slow part of an open-loop eval on a CPU (2-5 min per Step Crosswalk plan), and plans are
deterministic per seed, so tracking settings are compared on saved plans: each scene file
``SCENES/NAME.yaml`` (from ``gmmloco eval --scenario S --seeds ... --write-scene SCENES --scenes-only``)
with its plan ``PLANS/NAME.h5`` (``gmmloco plan --scenario SCENES/NAME.yaml --seed N --out PLANS/NAME.h5``,
N the seed in NAME) is executed once per ``--set`` variant by ``gmmloco execute --plan``, the same
tracking ``gmmloco eval`` runs after its plan. Prints a markdown table: successes (the open-loop rule of
``gmmloco eval``, :func:`stages.eval.aggregate.failures`), foot-in-hole steps per run (the reference's own in brackets), and the
feet's touchdown error against the reference (first contact step of every stance, xy).

  python bench/replay_tracking.py --scenes S --plans P --out runs/replay \\
      --variant "gain 1=tracking.xy_err_gain=1" --variant "gain 3=tracking.xy_err_gain=3"

A variant's ``policy=PATH`` tracks with another policy artifact (e.g. one fine-tuned on planned references,
``gmmloco train-policy --resume artifacts/policy.h5 --references DIR``).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from stages.eval.aggregate import failures
from stages.plan.scenario import load_scenario


def touchdown_errors(rollout: Path) -> np.ndarray:
    with h5py.File(rollout, "r") as h:
        feet, contact = h["robot/feet_pos"][:, :, :2], h["robot/contact"][:] > 0.5
        ref = h["reference/feet_pos"][:, :, :2]
    t, leg = np.nonzero(contact[1:] & ~contact[:-1])
    return np.linalg.norm(feet[t + 1, leg] - ref[t + 1, leg], axis=-1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=Path, required=True)
    ap.add_argument("--plans", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variant", action="append", required=True, help="LABEL=KEY=VALUE[,KEY=VALUE...] (--set of execute; policy=PATH: execute --policy PATH)")
    ap.add_argument("--per-run", action="store_true", help="after each row, one line per run: seed and its failures")
    args = ap.parse_args()
    pairs = [(s, args.plans / f"{s.stem}.h5") for s in sorted(args.scenes.glob("*.yaml"))]
    pairs = [(s, p) for s, p in pairs if p.exists()]
    if not pairs:
        print(f"no scene in {args.scenes} has its plan in {args.plans}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    print("| scenes | variant | success | foot-in-hole steps per run (reference's) | touchdown error rms / p95 | touchdowns > 4 cm |")
    print("| --- | --- | --- | --- | --- | --- |")
    for spec in args.variant:
        label, _, sets = spec.partition("=")
        ok, cells, errs, runs = 0, [], [], []
        for scene, plan in pairs:
            seed = int(re.findall(r"\d+", scene.stem)[-1])
            out = args.out / f"{scene.stem}-{re.sub(r'[^A-Za-z0-9]+', '_', label)}.h5"
            cmd = [sys.executable, "-m", "gmmloco_cli", "execute", "--scenario", str(scene), "--plan", str(plan),
                   "--seed", str(seed), "--out", str(out), "--force", "--json"]
            for kv in filter(None, sets.split(",")):
                key, _, value = kv.partition("=")
                cmd += ["--policy", value] if key == "policy" else ["--set", kv]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode:
                print(f"{scene.name}: execute failed: {res.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
                return 1
            m = json.loads(res.stdout)
            m = m.get("metrics", m)
            why = failures(m, "open_loop", load_scenario(scene).reach_tolerance)
            ok += not why
            runs.append(f"  {scene.stem}: {'; '.join(why) if why else 'success'}")
            ref = m.get("reference_hole_steps") or 0
            cells.append(f"{m['step_obstacle_contacts']}" + (f" ({ref})" if ref else ""))
            errs.append(touchdown_errors(out))
        e = np.concatenate(errs)
        names = f"{pairs[0][0].stem} .. {pairs[-1][0].stem}" if len(pairs) > 1 else pairs[0][0].stem
        print(f"| {names} | {label} | {ok}/{len(pairs)} | {', '.join(cells)} | {100 * np.sqrt(np.mean(e ** 2)):.1f} / "
              f"{100 * np.percentile(e, 95):.1f} cm | {100 * np.mean(e > 0.04):.1f} % of {len(e)} |", flush=True)
        if args.per_run:
            print("\n".join(runs), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
