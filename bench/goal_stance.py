"""How much room a scene's goals leave for the Go2 to stand: the best clearance of a standing stance near each goal.

For every goal of each scenario file, the nominal standing feet (the default joint pose: +-0.19 m along the
body, +-0.142 m across) are placed around base positions within R of the goal (a 1 cm grid) at every
heading (3 degree steps). The stance's clearance is the smallest signed distance of its four foot centres to
the step obstacles (holes; > 0 outside); the table gives the best clearance found for each R. A goal whose
best clearance within the open-loop success radius (``goals.reach_tolerance``, 0.15 m) is near 0 asks for a
stance no robot holds reliably: the Step Crosswalk goals in the 0.2 m corridors between two strips are such
(the feet are 0.284 m apart, a corridor is 0.2 m wide).

    python bench/goal_stance.py SCENES/step_crosswalk-seed1*.yaml [--radii 0,0.05,0.1,0.15]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from stages.plan.obstacles import make_obstacles, signed_distances
from stages.plan.scenario import load_scenario
from stages.robot import constants
from stages.robot.kinematics import feet_in_base


def best_clearance(goal: np.ndarray, holes, radius: float, step: float = 0.01, yaw_step_deg: float = 3.0) -> float:
    """The largest, over base positions within ``radius`` of ``goal`` and headings, of the smallest foot clearance (m)."""
    feet = np.asarray(feet_in_base(np.asarray(constants.DEFAULT_JOINT_POS)))[:, :2]  # [4, 2]
    g = np.arange(-radius, radius + 1e-9, step) if radius > 0 else np.zeros(1)
    bx, by = np.meshgrid(g, g)
    keep = bx ** 2 + by ** 2 <= radius ** 2 + 1e-12
    base = np.stack([bx[keep], by[keep]], -1) + goal  # [B, 2]
    th = np.radians(np.arange(0.0, 360.0, yaw_step_deg))
    rot = np.stack([np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], -2)  # [Y, 2, 2]
    pts = base[:, None, None, :] + np.einsum("yij,fj->yfi", rot, feet)[None]  # [B, Y, 4, 2]
    d = np.asarray(signed_distances(pts, holes))  # [B, Y, 4, shapes]
    return float(np.max(np.min(np.min(d, -1), -1)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+", help="scenario files or built-in names")
    ap.add_argument("--radii", default="0,0.05,0.1,0.15", help="base distances from the goal to search within (m)")
    args = ap.parse_args()
    radii = [float(r) for r in args.radii.split(",")]
    print("| scenario | goal | " + " | ".join(f"best clearance within {r:g} m" for r in radii) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in radii) + " |")
    for name in args.scenarios:
        sc = load_scenario(name)
        if not (sc.step_circles or sc.step_rectangles):
            print(f"{name}: no step obstacles", file=sys.stderr)
            continue
        holes = make_obstacles(sc.step_circles, sc.step_rectangles)
        for goal in sc.goal_points:
            g = np.asarray(goal, float)
            cells = [f"{100 * best_clearance(g, holes, r):.1f} cm" for r in radii]
            print(f"| {name} | ({g[0]:.2f}, {g[1]:.2f}) | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
