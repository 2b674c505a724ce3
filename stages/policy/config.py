"""Default configuration of the tracking policy (thesis 3.3, 4.2, Tables A.4-A.9) and its checks.

Sections: ``env`` (timing, PD gains, episode, pushes, reference jumps, initial-state noise,
observation noise, action delay: Tables A.6, A.7), ``randomization`` (physics, Table A.5),
``rewards`` (weights, Table A.8, and the exponential sharpness of Eq. 28), ``network`` (Fig. A.3),
``ppo`` (Table A.9 plus Brax settings the thesis leaves open), ``dataset``.

Choices the thesis leaves open (documented here so they are visible in every manifest):
  - physics step ``sim_dt`` 0.004 s (5 substeps per 50 Hz control step, as MuJoCo Playground's Go1);
  - actions are joint targets ``q_default + action_scale * a`` with ``a`` in [-1, 1] (tanh-normal);
  - robot geoms collide with the floor only (no self-collision; 4x faster in MJX, measured);
  - joint friction loss 0.2 N m as in menagerie ``go2.xml`` (``go2_mjx.xml`` drops it), so that the
    A.5 friction-loss scaling has something to scale and CPU sim-to-sim on ``go2.xml`` matches;
  - "joint stiffness" of A.5 is applied to the passive joint damping (the model's stiffness is 0);
  - episodes start at a random step of the reference (``random_start``), at least
    ``min_episode_steps`` before its end, to cover the references with few GPU minutes;
  - the PPO reward is scaled by ``reward_scaling`` 0.02 (= dt, as Playground) so values stay O(10).
"""

from __future__ import annotations

import copy
import math
from typing import Any

from stages import config as stages_config
from stages.config import require
from stages.limits import SEED_RULE

#: Reward terms of Eqs. 28-30 and their weights (Table A.8).
REWARD_WEIGHTS: dict[str, float] = {
    "track_base_pos_xy": 5.0,
    "track_base_pos_z": 0.5,
    "track_base_linvel": 0.5,
    "track_base_rot": 2.0,
    "track_base_angvel": 0.5,
    "track_feet_pos": 1.0,
    "track_feet_contact": 1.0,
    "q_limit": 1.0,
    "q_default": 0.5,
    "q_vel": 0.5,
    "q_acc": 0.02,
    "torque": 0.0002,
    "action_rate": 0.05,
    "energy": 0.001,
    "feet_slip": 0.6,
    "base_angvel": 0.05,
    "base_rot": 5.0,
    "terminate": 1.0,
    "survival": 5.0,
}

_DEFAULTS: dict[str, Any] = {
    "seed": 0,
    "dataset": {
        "split": "train",  # mask of the dataset whose trajectories are training references
        "max_trajectories": 0,  # 0: all of the split
        # train-policy --references (planned trajectories, stages.policy.planned): their pieces are repeated
        # to make this share of the bank's references; pieces are cut at jumps and to at most chunk_steps
        "planned_share": 0.5,
        "chunk_steps": 300,
    },
    "env": {
        "ctrl_dt": 0.02,
        "sim_dt": 0.004,
        "matmul_precision": "highest",  # JAX matmul precision while tracing env and PPO (GPU TF32 hurts MJX)
        "kp": 45.0,
        "kd": 0.5,
        "action_scale": 0.5,
        "joint_frictionloss": 0.2,
        "collisions": "floor",  # "floor": robot geoms collide with the floor only; "all": as the model
        "episode_length": 750,
        "random_start": True,
        "min_episode_steps": 100,
        "lookahead": 3,  # reference steps in the observation (t+1 .. t+3)
        "xy_err_clip": 1.0,  # m, length clip of the xy position error observation
        "termination_height": 0.05,  # m, base below this ends the episode
        "contact_height": 0.01,  # m, a foot is in contact when its centre is below radius + this
        "action_delay_prob": 0.05,
        "obs_noise": {"enabled": True, "angvel": 0.2, "joint_pos": 0.05, "joint_vel": 2.0, "gravity": 0.05},
        "push": {"enabled": True, "velocity": [0.0, 1.5], "duration": [0.05, 0.2], "wait": [1.0, 3.0]},
        "ref_jump": {"enabled": True, "wait": [0.4, 1.2], "jump": [-0.2, 0.2]},
        "init_noise": {"enabled": True, "pos_xy": 0.02, "yaw_deg": 8.0, "linvel": 0.1, "angvel": 0.2},
    },
    "randomization": {
        "enabled": True,
        "friction": [0.3, 1.0],
        "frictionloss_scale": [0.8, 1.2],
        "armature_scale": [1.0, 1.05],
        "com_offset": 0.05,
        "base_mass_offset": 1.0,
        "mass_scale": [0.9, 1.1],
        "joint_offset": 0.05,
        "damping_scale": [0.8, 1.2],
        "kp_scale": [0.9, 1.1],
        "kd_scale": [0.8, 1.7],
        "gravity": [-10.81, -8.81],
    },
    "rewards": {
        "weights": dict(REWARD_WEIGHTS),
        "sharpness": {"base_pos_xy": 20.0, "base_pos_z": 200.0, "base_linvel": 4.0, "base_rot": 15.0,
                      "base_angvel": 4.0, "feet_pos": 80.0},
        "q_limit_margin": 0.95,
        "q_vel_margin": 0.65,
        "calf_default_weight": 0.1,
    },
    "network": {
        "policy_hidden": [32, 32, 32, 32],
        "value_hidden": [256, 256, 256, 256, 256],
        "layer_norm": True,  # layer norm after the first dense layer (Fig. A.3)
    },
    "ppo": {
        "num_timesteps": 100_000_000,
        "num_envs": 4096,
        "batch_size": 256,
        "num_minibatches": 32,
        "unroll_length": 20,
        "num_updates_per_batch": 4,
        "discounting": 0.97,
        "gae_lambda": 0.95,
        "clipping_epsilon": 0.3,
        "learning_rate": 3e-4,
        "entropy_cost": 1e-2,
        "max_grad_norm": 1.0,
        "normalize_observations": True,
        "reward_scaling": 0.02,
        "eval_every": 5_000_000,  # env steps between evaluations and checkpoints
        "num_eval_envs": 128,
        "deterministic_eval": True,
    },
}


def default_config() -> dict[str, Any]:
    """A fresh copy of the defaults (thesis settings)."""
    return copy.deepcopy(_DEFAULTS)


def _range(cfg: dict, key: str, name: str) -> None:
    lo, hi = cfg[key]
    require(lo <= hi, f"{name}.{key} must be [low, high] with low <= high, got {cfg[key]}")


def validate(cfg: dict[str, Any]) -> dict[str, Any]:
    """Check a resolved config; raise UsageError naming the bad key. Returns ``cfg``."""
    env, ppo, rnd = cfg["env"], cfg["ppo"], cfg["randomization"]
    require(env["ctrl_dt"] > 0 and env["sim_dt"] > 0, "env.ctrl_dt and env.sim_dt must be positive")
    n = env["ctrl_dt"] / env["sim_dt"]
    require(abs(n - round(n)) < 1e-6 and round(n) >= 1, f"env.ctrl_dt must be a multiple of env.sim_dt, got {n:g}")
    require(env["kp"] > 0 and env["kd"] >= 0, "env.kp must be > 0 and env.kd >= 0")
    require(env["action_scale"] > 0, "env.action_scale must be > 0")
    require(env["matmul_precision"] in ("default", "high", "highest"),
            f"env.matmul_precision must be default, high or highest, got {env['matmul_precision']!r}")
    require(env["collisions"] in ("floor", "all"), f"env.collisions must be floor or all, got {env['collisions']!r}")
    ds = cfg["dataset"]
    require(0.0 < ds["planned_share"] < 1.0, f"dataset.planned_share must be in (0, 1), got {ds['planned_share']}")
    require(isinstance(ds["chunk_steps"], int) and ds["chunk_steps"] >= env["min_episode_steps"],
            f"dataset.chunk_steps must be an integer >= env.min_episode_steps ({env['min_episode_steps']}), "
            f"got {ds['chunk_steps']!r}")
    require(env["episode_length"] >= 2, "env.episode_length must be >= 2 steps")
    require(env["min_episode_steps"] >= 1, "env.min_episode_steps must be >= 1")
    require(env["lookahead"] >= 1, "env.lookahead must be >= 1")
    require(0.0 <= env["action_delay_prob"] <= 1.0, "env.action_delay_prob must be in [0, 1]")
    for sec in ("push", "ref_jump"):
        for key in ("wait", "duration", "velocity", "jump"):
            if key in env[sec]:
                _range(env[sec], key, f"env.{sec}")
    require(env["push"]["duration"][0] > 0 and env["push"]["wait"][0] > 0, "env.push duration and wait must be > 0")
    require(env["ref_jump"]["wait"][0] > 0, "env.ref_jump.wait must be > 0")
    for key, value in rnd.items():
        if isinstance(value, list):
            _range(rnd, key, "randomization")
    unknown = set(cfg["rewards"]["weights"]) - set(REWARD_WEIGHTS)
    require(not unknown, f"unknown reward terms {sorted(unknown)}; known: {', '.join(REWARD_WEIGHTS)}")
    for key in ("policy_hidden", "value_hidden"):
        sizes = cfg["network"][key]
        require(len(sizes) >= 1 and all(isinstance(s, int) and s > 0 for s in sizes),
                f"network.{key} must be a non-empty list of positive integers, got {sizes}")
    for key in ("num_envs", "batch_size", "num_minibatches", "unroll_length", "num_updates_per_batch", "num_eval_envs"):
        require(isinstance(ppo[key], int) and ppo[key] >= 1, f"ppo.{key} must be a positive integer, got {ppo[key]!r}")
    require(ppo["num_timesteps"] >= 1, "ppo.num_timesteps (--timesteps) must be >= 1")
    require((ppo["batch_size"] * ppo["num_minibatches"]) % ppo["num_envs"] == 0,
            f"ppo.batch_size * ppo.num_minibatches ({ppo['batch_size'] * ppo['num_minibatches']}) must be a "
            f"multiple of ppo.num_envs ({ppo['num_envs']})")
    require(ppo["eval_every"] >= 1, "ppo.eval_every must be >= 1 env step")
    require(0 < ppo["discounting"] <= 1 and 0 <= ppo["gae_lambda"] <= 1, "ppo.discounting and ppo.gae_lambda must be in (0, 1]")
    require(ppo["learning_rate"] > 0, "ppo.learning_rate must be > 0")
    return cfg


def steps_per_train_step(ppo: dict[str, Any]) -> int:
    """Env steps Brax collects per PPO update: batch_size * unroll_length * num_minibatches."""
    return ppo["batch_size"] * ppo["unroll_length"] * ppo["num_minibatches"]


def num_evals(ppo: dict[str, Any]) -> int:
    """Brax ``num_evals`` so that evaluations/checkpoints come about every ``eval_every`` env steps."""
    return max(2, math.ceil(ppo["num_timesteps"] / ppo["eval_every"]) + 1)


#: Ranges of numeric config keys that stages.policy.config.validate leaves open (stages.config.check_ranges).
CONFIG_RANGES: dict[str, str] = {
    "seed": SEED_RULE, "dataset.max_trajectories": "int >= 0",
    "env.joint_frictionloss": ">= 0", "env.xy_err_clip": "> 0", "env.termination_height": ">= 0",
    "env.contact_height": ">= 0", "env.kd": ">= 0",
    **{f"env.obs_noise.{k}": ">= 0" for k in ("angvel", "joint_pos", "joint_vel", "gravity")},
    **{f"env.init_noise.{k}": ">= 0" for k in ("pos_xy", "yaw_deg", "linvel", "angvel")},
    "env.push.velocity": ">= 0", "randomization.com_offset": ">= 0", "randomization.base_mass_offset": ">= 0",
    "randomization.joint_offset": ">= 0", "randomization.friction": ">= 0",
    **{f"randomization.{k}": "> 0" for k in ("frictionloss_scale", "armature_scale", "mass_scale", "damping_scale",
                                             "kp_scale", "kd_scale")},
    **{f"rewards.sharpness.{k}": "> 0" for k in ("base_pos_xy", "base_pos_z", "base_linvel", "base_rot",
                                                 "base_angvel", "feet_pos")},
    "rewards.q_limit_margin": "(0, 1]", "rewards.q_vel_margin": "(0, 1]", "rewards.calf_default_weight": ">= 0",
    "ppo.clipping_epsilon": "> 0", "ppo.entropy_cost": ">= 0", "ppo.max_grad_norm": "> 0",
    "ppo.reward_scaling": "> 0", "ppo.num_timesteps": "int >= 1",
}


def check_ranges(cfg: dict) -> None:
    """UsageError naming the key if a numeric key of a train-policy config is out of range."""
    stages_config.check_ranges(cfg, CONFIG_RANGES)
