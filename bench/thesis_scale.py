"""Where the thesis-scale models stand, and the command of the next chunk (issue: thesis-scale models that
accumulate across short GPU calls).

    python bench/thesis_scale.py [status] [--artifacts artifacts] [--json]
    python bench/thesis_scale.py next            # the next chunk's command, to run as printed

Reads the manifests of the shipped artifacts (and of newer checkpoints under ``artifacts/checkpoints/``
when they exist) and compares them with the thesis's scale: 1000 recorded trajectories of 15 s (3.1; 906
kept by the fall filter), 400 epochs for both autoregressive VAEs (Table A.2), the spline VAE at its
thesis settings on that dataset (Table A.3), at least 0.8e9 policy env steps (Table A.9) and a fine-tune
on planned references (4.4 / 5). The steps are ordered: the dataset first (the VAEs and the policy train
on it), then the models, then the fine-tune (which needs batched planning for its references).

``next`` prints the one command that moves the first unfinished step by one chunk: a CPU command for the
dataset (``gen-dataset --resume`` extends the dataset trajectory by trajectory, seed (0, i) for
trajectory i, so the shipped 250 stay its first 250), or a device call (``bash bench/gpu_session.sh ...``,
at most ~9 minutes, returning its checkpoint through ``$OUT``) for the models. It never runs anything.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stages.artifact import read_manifest  # noqa: E402
from stages.errors import GmmlocoError  # noqa: E402

TARGETS = {"dataset_trajectories": 1000, "ar_epochs": 400, "spline_iterations": 14000, "policy_steps": 800_000_000,
           "finetune_references": 100}
CHUNK_S = 470  # PPO seconds per device call: ~9 minutes with wheel install, compile and shipping


def _manifest(folder: Path, name: str) -> tuple[Path, dict[str, Any]] | None:
    """The newest of artifacts/checkpoints/NAME and artifacts/NAME (by created_at), with its manifest."""
    found = []
    for p in (folder / "checkpoints" / name, folder / name):
        if p.exists():
            try:
                found.append((p, dataclasses.asdict(read_manifest(p))))
            except GmmlocoError as exc:
                print(f"warning: {p}: {exc}", file=sys.stderr)
    return max(found, key=lambda f: str(f[1].get("created_at", ""))) if found else None


def _dataset_size(m: dict[str, Any]) -> int:
    return int(m.get("metrics", {}).get("kept") or m.get("metrics", {}).get("trajectories") or 0)


def status(folder: Path) -> list[dict[str, Any]]:
    rows = []
    ds = _manifest(folder, "dataset.h5")
    n_ds = _dataset_size(ds[1]) if ds else 0
    rows.append({"step": "dataset", "have": f"{n_ds} trajectories", "target": "1000 x 15 s (906 kept in the thesis)",
                 "done": n_ds >= 900, "path": str(ds[0]) if ds else None})
    for name, label in (("vae-ar.h5", "VAE autoregressive"), ("vae-ar-nocontact.h5", "VAE autoregressive (no contact)")):
        v = _manifest(folder, name)
        cfg = v[1].get("config", {}) if v else {}
        epochs = int(cfg.get("train", {}).get("epochs", 0))
        trained_on = int(v[1].get("metrics", {}).get("train", {}).get("trajectories", 0)) if v else 0
        rows.append({"step": label, "have": f"{epochs} epochs on a {trained_on}-trajectory training split",
                     "target": "400 epochs on the 1000-trajectory set", "done": epochs >= TARGETS["ar_epochs"] and n_ds >= 900,
                     "path": str(v[0]) if v else None})
    v = _manifest(folder, "vae-spline.h5")
    it = int(v[1].get("config", {}).get("train", {}).get("iterations", 0)) if v else 0
    trained_on = int(v[1].get("metrics", {}).get("train", {}).get("trajectories", 0)) if v else 0
    rows.append({"step": "VAE spline", "have": f"{it} iterations on a {trained_on}-trajectory training split",
                 "target": "thesis settings (14 000 iterations) on the 1000-trajectory set",
                 "done": it >= TARGETS["spline_iterations"] and n_ds >= 900, "path": str(v[0]) if v else None})
    p = _manifest(folder, "policy.h5")
    met = p[1].get("metrics", {}) if p else {}
    steps = int(met.get("env_steps_total", 0))
    rows.append({"step": "policy", "have": f"{steps / 1e6:.0f} M env steps, {met.get('references', '?')} references",
                 "target": "0.8e9 env steps on the 1000-trajectory set", "done": steps >= TARGETS["policy_steps"] and n_ds >= 900,
                 "path": str(p[0]) if p else None})
    planned = int(met.get("planned_references", 0) or 0)
    rows.append({"step": "fine-tune on planned references", "have": f"{planned} planned references",
                 "target": "hundreds of tuning-seed plans (needs batched planning)", "done": planned >= TARGETS["finetune_references"],
                 "path": None})
    return rows


def next_command(rows: list[dict[str, Any]]) -> str:
    todo = next((r for r in rows if not r["done"]), None)
    if todo is None:
        return "# every step is at the thesis's scale"
    if todo["step"] == "dataset":
        return ("# CPU, in the background, resumable (2-2.5 h for 750 more trajectories on a quiet 2-core machine);\n"
                "# --resume extends a finished dataset, so start from a copy of the shipped one:\n"
                "mkdir -p runs && cp -n artifacts/dataset.h5 runs/dataset-1000.h5 && "
                "gmmloco gen-dataset --out runs/dataset-1000.h5 -n 1000 --duration 15 --resume")
    if todo["step"] == "policy":
        return (f"# device call (carry .whl .go2; bash bench/gpu_wheels.sh makes them): {CHUNK_S} s of PPO from the "
                "newest policy, its checkpoint back in $OUT/policy.h5\n"
                f'POLICY_STEPS=900000000 POLICY_ARGS="--num-envs 4096 --set ppo.eval_every=10000000 --set ppo.num_eval_envs=128" '
                f"RESUME={todo['path'] or 'artifacts/policy.h5'} bash bench/gpu_session.sh resume {CHUNK_S}")
    if todo["step"].startswith("VAE"):
        return f"# device call: bash bench/gpu_session.sh train {CHUNK_S} 450 (the VAEs resume from their checkpoints)"
    return "# device call: bash bench/gpu_session.sh finetune 170 200 (after batched planning: references first)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("action", nargs="?", default="status", choices=("status", "next"))
    ap.add_argument("--artifacts", default=str(Path(__file__).resolve().parents[1] / "artifacts"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = status(Path(args.artifacts))
    if args.action == "next":
        print(next_command(rows))
        return
    if args.json:
        print(json.dumps({"rows": rows, "next": next_command(rows)}))
        return
    for r in rows:
        print(f"[{'x' if r['done'] else ' '}] {r['step']:<34} {r['have']:<48} target: {r['target']}")
    print("\nnext:\n" + next_command(rows))


if __name__ == "__main__":
    main()
