"""Time to the first plan of a scene never planned before, with JAX's persistent compilation cache warm
from an earlier run of the same model (issue: one compiled planner for every scene).

    python bench/first_plan.py [--vae autoregressive] [--mode open_loop|mpc|both] [--iterations 20]
                               [--polish 40] [--cache DIR] [--out FILE.json]

Each case runs ``gmmloco plan`` (open loop) or ``gmmloco execute --mpc --duration 1`` (MPC: the first plan
and one replan) as a fresh process, with ``JAX_COMPILATION_CACHE_DIR`` set to a cache folder that starts
empty (``--cache``, default a new temporary folder): first the *warm-up* scene (a built-in, which fills
the cache), then several scenes written here that no run has seen (other obstacle and hole counts,
circles, rotated strips, no obstacle at all, another iteration budget). For each it reports the wall
time of the whole command (imports, model loading, tracing, compiling or loading from the cache,
planning), the command's own ``compile_seconds`` (tracing + compiling or cache loading of the planner),
``plan_seconds``, and ``planners_compiled``: how many planner executables the run added to the cache (0:
it loaded every planner it used; a load-independent check, where timings on a busy machine are not).
``--iterations`` and ``--polish`` (the open-loop polish stages' Adam steps, each; every case uses the
same, so they share one compiled planner) keep the plans short: the point is what comes before them.
Speed is measured here, never asserted in tests. Numbers are for the machine this runs on.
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

import yaml

REPO = Path(__file__).resolve().parents[1]

#: scenes nobody has planned before: (name, scenario mapping); start (0, 0) facing +x unless set
NEW_SCENES: list[tuple[str, dict]] = [
    ("posts5", {"goals": {"end": [2.0, 0.3]},
                "obstacles": {"circles": [{"center": [0.8, 0.3 * i - 0.6], "radius": 0.08} for i in range(5)]}}),
    ("wall_and_post", {"goals": {"end": [2.2, -0.4]},
                       "obstacles": {"rectangles": [{"center": [1.0, 0.6], "size": [0.2, 1.0]}],
                                     "circles": [{"center": [1.2, -0.8], "radius": 0.15}]}}),
    ("rotated_strip", {"goals": {"end": [1.8, 0.0]},
                       "step_obstacles": {"rectangles": [{"center": [0.9, 0.0], "size": [0.1, 1.6], "yaw": 0.35}]}}),
    ("patches3", {"goals": {"end": [1.5, 1.0]},
                  "step_obstacles": {"circles": [{"center": [0.6, 0.4], "radius": 0.1},
                                                 {"center": [1.0, 0.8], "radius": 0.12}],
                                     "rectangles": [{"center": [0.4, -0.3], "size": [0.3, 0.2]}]}}),
    ("open_floor", {"goals": {"end": [1.2, -1.0]}}),
]


def scene_file(folder: Path, name: str, body: dict, mpc: bool) -> Path:
    raw = {"name": f"bench {name}", "description": f"bench/first_plan.py scene {name}",
           "start": {"pose": "standing", "xy": [0.0, 0.0], "yaw": 0.0}, **body}
    if mpc:
        raw["goals"] = {"sequence": [body["goals"]["end"]], "reach_tolerance": 0.15}
        raw["horizon_s"] = 2.0
    path = folder / f"{name}{'-mpc' if mpc else ''}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _planner_entries(cache: str) -> set[str]:
    """The planner executables in the cache folder (JAX names an entry after its jitted function)."""
    folder = Path(cache)
    return {p.name for p in folder.glob("jit__impl-*")} if folder.is_dir() else set()


def run_case(cmd: list[str], env: dict) -> dict:
    before = _planner_entries(env["JAX_COMPILATION_CACHE_DIR"])
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
    wall = time.perf_counter() - t0
    # a planner compiled (and written to the cache) in this run, rather than loaded from it
    compiled = len(_planner_entries(env["JAX_COMPILATION_CACHE_DIR"]) - before)
    row: dict = {"wall_s": round(wall, 2), "rc": proc.returncode, "planners_compiled": compiled}
    try:
        out = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        row["error"] = (proc.stderr.strip().splitlines() or ["(no output)"])[-1][:300]
        return row
    metrics = out.get("metrics", out)
    for k in ("compile_seconds", "plan_seconds", "first_plan_seconds", "compile_s"):
        if k in metrics and metrics[k] is not None:
            row[k] = round(float(metrics[k]), 2)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vae", default="autoregressive")
    ap.add_argument("--mode", default="both", choices=("open_loop", "mpc", "both"))
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--polish", type=int, default=40, help="open loop: polish.steps, only_steps and fine_steps")
    ap.add_argument("--cache", default=None, help="compilation cache folder (default: a new, empty one)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="gmmloco-first-plan-"))
    cache = args.cache or str(work / "jaxcache")
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": cache, "PYTHONPATH": str(REPO)}
    gm = [sys.executable, "-m", "gmmloco_cli"]
    report: dict = {"machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
                    "jax_platforms": os.environ.get("JAX_PLATFORMS", ""), "cache": cache, "rows": []}
    modes = ("open_loop", "mpc") if args.mode == "both" else (args.mode,)
    for mode in modes:
        mpc = mode == "mpc"
        cases = [("warm-up: " + ("slalom" if mpc else "wall_gap"), "slalom" if mpc else "wall_gap")]
        cases += [(name, str(scene_file(work, name, body, mpc))) for name, body in NEW_SCENES]
        if not mpc:  # another iteration budget of a seen scene
            cases.append((f"wall_gap, {2 * args.iterations} iterations", "wall_gap"))
        for i, (label, scen) in enumerate(cases):
            if mpc:
                cmd = gm + ["execute", "--mpc", "--scenario", scen, "--vae", args.vae, "--duration", "1",
                            "--iterations", str(args.iterations), "--out", str(work / f"r{i}.h5"), "--json", "--force"]
            else:
                iters = 2 * args.iterations if "iterations" in label else args.iterations
                cmd = gm + ["plan", "--scenario", scen, "--vae", args.vae, "--iterations", str(iters),
                            "--out", str(work / f"p{i}.h5"), "--json", "--force"]
                cmd += [a for k in ("steps", "only_steps", "fine_steps") for a in ("--set", f"polish.{k}={args.polish}")]
            row = {"mode": mode, "scene": label, **run_case(cmd, env)}
            report["rows"].append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    text = json.dumps(report, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
