"""Where a rollout's goals, collisions and step-obstacle contacts came from.

    python bench/rollout_report.py ROLLOUT.h5 [ROLLOUT.h5 ...] [--json]

For each ``gmmloco execute`` rollout artifact:

- ``goal_times_s``: simulated time at which each goal of the sequence was reached (the goal index
  switches), and the longest leg;
- ``collisions_by_body``: the logged robot states replayed through the scenario's MuJoCo scene
  (``mj_forward`` on ``qpos``), with every robot-obstacle contact counted by the robot body it touches;
- ``step_contacts``: (step, foot) pairs with the foot in contact inside a step obstacle, split by whether
  the *reference* foot of that step was inside a step obstacle too (``from_plan``) or outside it
  (``from_tracking``: the policy put the foot elsewhere than the plan), and per foot.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FEET = ("FL", "FR", "RL", "RR")


def collisions_by_body(scene, qpos: np.ndarray, time: np.ndarray | None = None) -> dict[str, int]:
    """Contacts by robot body over the replayed states; moving obstacles where they were at ``time`` [N]
    (default 0.02 s apart)."""
    import mujoco

    from stages.execute.scene import build_model, mocap_ids, place_obstacles, robot_obstacle_contact_bodies

    if not scene.obstacles:
        return {}
    model, ids = build_model(scene)
    data = mujoco.MjData(model)
    mocap = mocap_ids(model, scene)
    time = np.arange(len(qpos)) * 0.02 if time is None else np.asarray(time, float)
    counts: Counter = Counter()
    for q, t in zip(qpos, time, strict=True):
        data.qpos[:] = q
        place_obstacles(data, scene, mocap, float(t))
        mujoco.mj_forward(model, data)
        counts.update(model.body(int(b)).name for b in robot_obstacle_contact_bodies(model, data, ids))
    return dict(counts.most_common())


def step_contacts(scene, feet: np.ndarray, contact: np.ndarray, ref_feet: np.ndarray) -> dict:
    """Feet touching the floor in a hole (the run metric), split by whether the reference foot was in it
    too; ``near``: feet over a hole within 1 cm of the floor (the contact label ``contact``)."""
    from stages.execute.metrics import in_step_obstacle, touching

    if not scene.step_obstacles:
        return {"total": 0}
    inside = in_step_obstacle(scene, feet)
    hit = inside & touching(feet)
    ref_in = in_step_obstacle(scene, ref_feet)
    return {"total": int(hit.sum()), "near": int((inside & contact.astype(bool)).sum()),
            "from_plan": int((hit & ref_in).sum()), "from_tracking": int((hit & ~ref_in).sum()),
            "by_foot": {f: int(n) for f, n in zip(FEET, hit.sum(0), strict=True)}}


def report(path: Path) -> dict:
    from stages.execute.store import read_rollout

    r = read_rollout(path)
    scene = r["scene"]
    t = r["robot"]["time"]
    g = r["errors"]["goal_index"]
    switch = np.nonzero(np.diff(g))[0] + 1
    times = [round(float(t[i]), 2) for i in switch]
    legs = np.diff([0.0, *times]) if times else np.array([])
    return {
        "file": str(path),
        "scenario": r["metrics"].get("scenario"),
        "goals_reached": r["metrics"].get("goals_reached"),
        "goal_times_s": times,
        "longest_leg_s": round(float(legs.max()), 2) if len(legs) else None,
        "collision_steps": int(np.sum(r["errors"]["collisions"] > 0)),
        "collisions_by_body": collisions_by_body(scene, r["robot"]["qpos"], r["robot"]["time"]),
        "step_contacts": step_contacts(scene, r["robot"]["feet_pos"], r["robot"]["contact"], r["reference"]["feet_pos"]),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rollouts", nargs="+", type=Path)
    ap.add_argument("--json", action="store_true", help="one JSON object per line instead of text")
    args = ap.parse_args()
    from stages.errors import GmmlocoError

    for p in args.rollouts:
        try:
            rep = report(p)
        except GmmlocoError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 3
        if args.json:
            print(json.dumps(rep))
            continue
        sc = rep["step_contacts"]
        print(f"{p}: {rep['scenario']}, goals {rep['goals_reached']} at {rep['goal_times_s']} s "
              f"(longest leg {rep['longest_leg_s']} s)")
        print(f"  collision steps {rep['collision_steps']}, contacts by body {rep['collisions_by_body'] or '-'}")
        if sc["total"]:
            print(f"  step-obstacle contacts {sc['total']}: {sc['from_plan']} with the reference foot inside too, "
                  f"{sc['from_tracking']} with it outside; by foot {sc['by_foot']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
