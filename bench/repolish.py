"""More polish steps from a saved plan's final components: how far the plan's own full reward climbs at
a given Adam learning rate, and the components' exact violation steps and end-goal error after each block.

Used to find the fine polish stage (``polish.fine_steps`` / ``polish.fine_lr``, 2026-12-18): from the end
of the hole-margin stage, Adam at the polish's 0.1 found no better point in 1 600 steps, at 0.02 it moved
feet out of holes. The plan's scenario and the shipped VAE of its kind give the reward (the plan config's
defaults), the plan file gives the starting points (``components/z``):

  python bench/repolish.py --scenario SCENE.yaml --plan PLAN.h5 --vae autoregressive --steps 400,800 --lr 0.02

Prints one line per block: per component [reward, violation steps, end-goal error m].
"""

from __future__ import annotations

import argparse
import time

import h5py
import jax
import jax.numpy as jnp
import numpy as np

from gmmloco_cli.plan import load_vae
from stages.plan import stage
from stages.plan.planner import Planner, _f32, build_task, polish
from stages.plan.rewards import violations
from stages.plan.scenario import load_scenario
from stages.plan.start import make_start
from stages.shipped import vae_path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--plan", required=True)
    ap.add_argument("--vae", default="autoregressive", help="shipped VAE kind (autoregressive, spline) or a VAE file")
    ap.add_argument("--steps", default="400,800", help="cumulative step counts to report at")
    ap.add_argument("--lr", type=float, default=0.02)
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    model = load_vae(vae_path(args.vae)[0])
    cfg = stage.resolve_config(sc, model.kind)
    T = stage.horizon_steps(cfg, model.dt)
    planner = Planner(model, stage.planner_spec(cfg, model.kind, T))
    start, _ = make_start("standing", sc.start_xy, sc.start_yaw, None)
    s32, t32 = _f32(start), _f32(build_task(sc, cfg, T))
    with h5py.File(args.plan, "r") as h:
        z, r = jnp.asarray(h["components/z"][:]), jnp.asarray(h["components/reward"][:])
    goal = np.asarray(sc.active_end_goal)

    @jax.jit
    def report(z):
        d = jax.vmap(lambda zz: planner.decode(zz, s32))(z)
        v = jax.vmap(lambda rel, ab: violations(d._replace(rel=rel, abs=ab), t32))(d.rel, d.abs)
        return v["step_obstacle_violation_steps"] + v["obstacle_violation_steps"], d.abs.base_pos[:, -1, :2]

    def show(tag, z, r):
        v, end = report(z)
        err = np.linalg.norm(np.asarray(end) - goal, axis=-1)
        print(tag, " ".join(f"[r{float(a):.0f} v{int(b)} d{c:.2f}]" for a, b, c in zip(r, v, err, strict=True)), flush=True)

    value = lambda zz: planner.log_density(s32, t32, zz)[0]
    show("stored", z, r)
    done = 0
    for n in (int(s) for s in args.steps.split(",")):
        t0 = time.time()
        z, r = jax.jit(lambda z, r, k=n - done: polish(value, z, r, k, args.lr))(z, r)
        jax.block_until_ready(z)
        done = n
        show(f"+{n} ({time.time() - t0:.0f} s)", z, r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
