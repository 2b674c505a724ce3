"""Throughput of policy training: raw MJX physics vs env steps vs PPO training, same scene, same run.

    python bench/policy_throughput.py [--dataset artifacts/dataset.h5] [--num-envs 4096] [--ppo-timesteps N]

Prints one JSON object: ``physics_steps_per_s`` (batched ``mjx.step`` calls x envs per second on the
training model), ``physics_control_steps_per_s`` (the same divided by the substeps per 50 Hz control
step: the upper bound for env steps/s), ``env_steps_per_s`` (the wrapped, randomised env stepped with
random actions: physics + observations + rewards + resets), ``ppo_env_steps_per_s`` (Brax PPO's
``training/sps`` of its last epoch: rollouts + updates, no compile, no evaluation) and the ratios.
Without ``--dataset`` (or when it is missing) a synthetic test dataset is used.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _timed(fn, *args, repeats: int = 3):
    import jax

    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return out, compile_s, best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="artifacts/dataset.h5")
    ap.add_argument("--num-envs", type=int, default=4096)
    ap.add_argument("--physics-steps", type=int, default=100, help="control steps per timed physics/env rollout")
    ap.add_argument("--ppo-timesteps", type=int, default=0, help="env steps of the PPO measurement (0: 3 PPO updates)")
    ap.add_argument("--no-ppo", action="store_true")
    args = ap.parse_args()

    from stages.policy import compat

    compat.install()
    mjx = compat.import_mjx()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from stages.policy import config as PC
    from stages.policy import reference, train
    from stages.policy.env import TrackingEnv
    from stages.policy.randomize import make_randomization_fn
    from stages.policy.wrappers import wrap_for_training
    from stages.robot import constants as C

    dataset = Path(args.dataset)
    if not dataset.exists():
        from tests.synthetic import write_synthetic_dataset

        dataset = write_synthetic_dataset(Path(tempfile.mkdtemp()) / "synthetic.h5")
    cfg = PC.default_config()
    B, K = args.num_envs, args.physics_steps
    bank, names = reference.load_bank(dataset, "train")
    env = TrackingEnv(bank, cfg)
    n_sub = int(round(cfg["env"]["ctrl_dt"] / cfg["env"]["sim_dt"]))
    result = {"device": str(jax.devices()[0]), "device_count": jax.device_count(), "num_envs": B,
              "dataset": str(dataset), "references": len(names), "substeps": n_sub}

    # 1. raw physics: K control steps of n_sub mjx.step each, batched over B envs, standing pose
    d0 = mjx.put_data(env.mj_model, __import__("mujoco").MjData(env.mj_model))
    d0 = d0.replace(qpos=jnp.asarray(C.STANDING_QPOS, jnp.float32),
                    ctrl=jnp.asarray(C.DEFAULT_JOINT_POS[C.ACTUATOR_TO_JOINT], jnp.float32))
    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), d0)

    @jax.jit
    def physics(d):
        def one(d):
            return jax.lax.scan(lambda c, _: (mjx.step(env.sys, c), None), d, None, length=K * n_sub)[0]
        return jax.vmap(one)(d)

    _, c1, t1 = _timed(physics, batch)
    result["physics_compile_s"] = round(c1, 1)
    result["physics_steps_per_s"] = B * K * n_sub / t1
    result["physics_control_steps_per_s"] = B * K / t1

    # 2. the wrapped env (randomisation, resets, obs, rewards) under random actions
    rfn = make_randomization_fn(env.mj_model, cfg["randomization"])
    wenv = wrap_for_training(TrackingEnv(bank, cfg), cfg["env"]["episode_length"], 1,
                             functools.partial(rfn, rng=jax.random.split(jax.random.PRNGKey(0), B)))
    state = jax.jit(wenv.reset)(jax.random.split(jax.random.PRNGKey(1), B))

    @jax.jit
    def rollout(s, key):
        def body(c, k):
            a = jax.random.uniform(k, (B, 12), minval=-1.0, maxval=1.0)
            return wenv.step(c, a), None
        return jax.lax.scan(body, s, jax.random.split(key, K))[0]

    _, c2, t2 = _timed(rollout, state, jax.random.PRNGKey(2))
    result["env_compile_s"] = round(c2, 1)
    result["env_steps_per_s"] = B * K / t2

    # 3. Brax PPO with the thesis settings at this many envs
    if not args.no_ppo:
        ppo = cfg["ppo"]
        ppo["num_envs"] = B
        per_update = PC.steps_per_train_step(ppo)
        steps = args.ppo_timesteps or 3 * per_update
        ppo["num_timesteps"] = steps
        ppo["eval_every"] = max(steps // 2, 1)  # 2 epochs: the first compiles, the second is timed
        ppo["num_eval_envs"] = min(ppo["num_eval_envs"], B)
        t = time.perf_counter()
        out = train.run(cfg, bank)
        sps = [v for v in out.curves.get("training.sps", []) if np.isfinite(v)]
        result["ppo_env_steps"] = int(out.env_steps)
        result["ppo_wall_s"] = round(time.perf_counter() - t, 1)
        result["ppo_env_steps_per_s"] = float(sps[-1]) if sps else None
        result["ppo_first_epoch_env_steps_per_s"] = float(sps[0]) if sps else None
        if sps:
            result["ppo_over_physics"] = result["ppo_env_steps_per_s"] / result["physics_control_steps_per_s"]
    result["env_over_physics"] = result["env_steps_per_s"] / result["physics_control_steps_per_s"]
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MENAGERIE_ROOT", str(Path(__file__).resolve().parents[2] / "shared" / "menagerie"))
    sys.exit(main())
