"""PPO training of the tracking policy with Brax (thesis 3.3 "Training", Table A.9, Fig. A.3).

``run(config, bank, ...)`` trains on a reference bank and returns a :class:`TrainOutput` (numpy
parameter trees, training curves, summary metrics); it prints and writes nothing. Side effects come in
as callbacks: ``progress(step, point)`` after every evaluation (``point`` = one row of the curves) and
``checkpoint(output)`` after every evaluation with the parameters reached so far. ``resume`` (a
:class:`TrainOutput` loaded from a policy artifact) continues from its parameters and step count;
Brax restores the observation normaliser, policy and value function, while the Adam moments restart.
``time_limit`` (s) stops cleanly after the first evaluation past the limit (parameters of that
evaluation are returned), so one invocation fits a fixed device budget.

A resumed run uses the same seed as the first: Brax closes its jitted functions over the per-env
randomised physics drawn from the seed, so an unchanged seed gives unchanged programs, which JAX's
persistent compilation cache (``JAX_COMPILATION_CACHE_DIR``) then serves without recompiling. The
policy differs, so the rollouts differ even though the key sequence repeats.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from stages.errors import UsageError
from stages.policy import compat
from stages.policy import config as policy_config
from stages.policy.networks import make_network_factory
from stages.policy.randomize import make_randomization_fn
from stages.policy.reference import Reference

#: Curves always recorded (plus every ``eval/episode_err/*`` and ``eval/episode_reward/*`` metric).
CURVE_KEYS = ("eval/episode_reward", "eval/avg_episode_length", "training/sps", "training/walltime",
              "training/policy_loss", "training/v_loss", "training/entropy_loss")
#: Short names of the tracking-error curves.
ERROR_CURVES = {
    "base_xy_err_m": "eval/episode_err/base_xy_per_step",
    "base_z_err_m": "eval/episode_err/base_z_per_step",
    "base_angle_err_rad": "eval/episode_err/base_angle_per_step",
    "feet_err_m": "eval/episode_err/feet_per_step",
    "contact_match": "eval/episode_err/contact_match_per_step",
}


@dataclasses.dataclass
class TrainOutput:
    """params: {"normalizer": {mean, std, summed_variance: {obs key: [D]}, count: [], std_eps: []},
    "policy": flax params, "value": flax params} as numpy trees; curves: {name: [K] array} over the
    evaluations (``step`` = env steps including resumed ones); metrics: summary numbers; invocations:
    how many train-policy runs produced these parameters."""

    params: dict[str, Any]
    curves: dict[str, np.ndarray]
    metrics: dict[str, Any]
    config: dict[str, Any]
    env_steps: int
    invocations: int = 1


class _TimeUp(Exception):
    pass


def _to_numpy(tree: Any) -> Any:
    return jax.tree.map(lambda x: np.asarray(x), _plain(tree))


def _plain(tree: Any) -> Any:
    """flax FrozenDicts -> dicts (recursively)."""
    if hasattr(tree, "items"):
        return {k: _plain(v) for k, v in tree.items()}
    return tree


def normalizer_to_tree(norm: Any) -> dict[str, Any]:
    count = norm.count
    count = int(count.to_numpy()) if hasattr(count, "to_numpy") else int(np.asarray(count))
    return {
        "mean": _to_numpy(norm.mean),
        "std": _to_numpy(norm.std),
        "summed_variance": _to_numpy(norm.summed_variance),
        "count": np.asarray(count, dtype=np.int64),
        "std_eps": np.asarray(float(np.asarray(norm.std_eps)), dtype=np.float32),
    }


def normalizer_from_tree(tree: dict[str, Any]) -> Any:
    # brax only here and in run(): stages.policy.store imports this module, and loading a policy for
    # inference must not import brax (which imports MJX)
    from brax.training import types
    from brax.training.acme import running_statistics

    count = int(np.asarray(tree["count"]))
    as_f32 = lambda t: jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), dict(t))  # noqa: E731
    return running_statistics.RunningStatisticsState(
        mean=as_f32(tree["mean"]), std=as_f32(tree["std"]), summed_variance=as_f32(tree["summed_variance"]),
        count=types.UInt64(hi=count >> 32, lo=count & 0xFFFFFFFF), std_eps=float(np.asarray(tree["std_eps"])),
    )


def params_to_tree(params: tuple[Any, Any, Any]) -> dict[str, Any]:
    norm, policy, value = params
    return {"normalizer": normalizer_to_tree(norm), "policy": _to_numpy(policy), "value": _to_numpy(value)}


def params_from_tree(tree: dict[str, Any]) -> tuple[Any, Any, Any]:
    to_j = lambda t: jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), _plain(t))  # noqa: E731
    return normalizer_from_tree(tree["normalizer"]), to_j(tree["policy"]), to_j(tree["value"])


def _curve_name(metric: str) -> str:
    return metric.replace("/", ".")


def _point(step: int, metrics: dict[str, Any]) -> dict[str, float]:
    point = {"step": float(step)}
    for k, v in metrics.items():
        if k in CURVE_KEYS or k.startswith(("eval/episode_err/", "eval/episode_reward/")):
            if not k.endswith("_std"):
                point[_curve_name(k)] = float(np.asarray(v))
    for short, k in ERROR_CURVES.items():
        if k in metrics:
            point[short] = float(np.asarray(metrics[k]))
    return point


def fall_rate(terminate_reward: float, weight_terminate: float) -> float:
    """Fraction of evaluation episodes that fell: the terminate term is -weight once per fallen episode."""
    return max(0.0, -terminate_reward / weight_terminate)


def summary(curves: dict[str, np.ndarray], weight_terminate: float = 1.0) -> dict[str, Any]:
    """The last evaluation's main numbers (``eval_fall_rate``: fraction of evaluation episodes that fell)."""
    out: dict[str, Any] = {}
    if not curves or len(curves.get("step", [])) == 0:
        return out
    last = {k: float(v[-1]) for k, v in curves.items() if len(v)}
    out["eval_return"] = last.get(_curve_name("eval/episode_reward"))
    out["eval_episode_length"] = last.get(_curve_name("eval/avg_episode_length"))
    for short in ERROR_CURVES:
        if short in last:
            out[f"eval_{short}"] = last[short]
    term = last.get(_curve_name("eval/episode_reward/terminate"))
    if term is not None:
        out["eval_fall_rate"] = fall_rate(term, weight_terminate)
    return out


def run(
    config: dict[str, Any],
    bank: Reference,
    *,
    progress: Callable[[int, dict[str, float]], None] | None = None,
    checkpoint: Callable[[TrainOutput], None] | None = None,
    resume: TrainOutput | None = None,
    time_limit: float | None = None,
) -> TrainOutput:
    """Train with Brax PPO; see the module docstring. ``config`` is a resolved policy config."""
    policy_config.validate(config)
    compat.install()
    compat.import_mjx()
    # brax and MJX only when training (see normalizer_from_tree); mjx first, for its stdout prints
    from brax.training.agents.ppo import train as ppo

    from stages.policy.env import TrackingEnv
    from stages.policy.wrappers import wrap_for_training

    ppo_cfg, net = config["ppo"], config["network"]
    devices = jax.local_device_count()
    if ppo_cfg["num_envs"] % devices:
        raise UsageError(f"ppo.num_envs ({ppo_cfg['num_envs']}) must be a multiple of the {devices} local devices")
    env = TrackingEnv(bank, config)
    eval_env = TrackingEnv(bank, config)
    rfn = make_randomization_fn(env.mj_model, config["randomization"]) if config["randomization"]["enabled"] else None
    factory = make_network_factory(net["policy_hidden"], net["value_hidden"], net["layer_norm"])

    offset = resume.env_steps if resume else 0
    invocations = (resume.invocations + 1) if resume else 1
    curves: dict[str, list[float]] = {k: list(v) for k, v in (resume.curves if resume else {}).items()}
    t_start = time.monotonic()
    latest: dict[str, Any] = {"params": None, "step": 0, "sps": []}
    w_term = float(config["rewards"]["weights"].get("terminate", 0.0)) or 1.0

    def output(stopped_early: bool = False) -> TrainOutput:
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in curves.items()}
        steps = offset + latest["step"]
        sps = latest["sps"][1:] or latest["sps"]  # this run's epochs; the first one includes compiling
        run_s = time.monotonic() - t_start
        metrics = {
            "env_steps_total": int(steps),
            "env_steps_this_run": int(latest["step"]),
            "run_seconds": round(run_s, 1),
            "train_env_steps_per_s": float(np.median(sps)) if sps else None,
            "wall_env_steps_per_s": latest["step"] / run_s if run_s > 0 else None,
            "invocations": invocations,
            "stopped_by_time_limit": bool(stopped_early),
            "devices": devices,
            **summary(arrays, w_term),
        }
        return TrainOutput(params=params_to_tree(latest["params"]), curves=arrays, metrics=metrics,
                           config=config, env_steps=int(steps), invocations=invocations)

    def policy_params_fn(step: int, make_policy: Any, params: Any) -> None:
        latest["params"], latest["step"] = params, int(step)

    def progress_fn(step: int, metrics: dict[str, Any]) -> None:
        if step == 0 and resume is not None:
            return  # the initial evaluation of a resumed run repeats the last point
        point = _point(offset + step, metrics)
        if "training.sps" in point:
            latest["sps"].append(point["training.sps"])
        if "eval.episode_reward.terminate" in point:
            point["fall_rate"] = fall_rate(point["eval.episode_reward.terminate"], w_term)
        n = len(curves.get("step", []))
        for k in point:
            curves.setdefault(k, [math.nan] * n)
        for k in curves:
            curves[k].append(point.get(k, math.nan))
        if progress is not None:
            progress(offset + step, point)
        if step > 0 and checkpoint is not None and latest["params"] is not None:
            checkpoint(output())
        if time_limit is not None and step > 0 and time.monotonic() - t_start > time_limit \
                and step < ppo_cfg["num_timesteps"]:
            raise _TimeUp

    restore = None
    if resume is not None:
        restore = params_from_tree(resume.params)
    stopped = False
    try:
        with jax.default_matmul_precision(config["env"]["matmul_precision"]):
            _, params, _ = _train(ppo, env, eval_env, rfn, factory, wrap_for_training, config, progress_fn,
                                  policy_params_fn, restore)
        latest["params"] = params
    except _TimeUp:
        stopped = True
    return output(stopped_early=stopped)


def _train(ppo: Any, env: Any, eval_env: Any, rfn: Any, factory: Any, wrap: Any, config: dict[str, Any],
           progress_fn: Any, policy_params_fn: Any, restore: Any) -> Any:
    ppo_cfg = config["ppo"]
    return ppo.train(
        environment=env,
        eval_env=eval_env,
        wrap_env_fn=wrap,
        randomization_fn=rfn,
        network_factory=factory,
        num_timesteps=int(ppo_cfg["num_timesteps"]),
        num_evals=policy_config.num_evals(ppo_cfg),
        episode_length=int(config["env"]["episode_length"]),
        num_envs=int(ppo_cfg["num_envs"]),
        batch_size=int(ppo_cfg["batch_size"]),
        num_minibatches=int(ppo_cfg["num_minibatches"]),
        unroll_length=int(ppo_cfg["unroll_length"]),
        num_updates_per_batch=int(ppo_cfg["num_updates_per_batch"]),
        discounting=float(ppo_cfg["discounting"]),
        gae_lambda=float(ppo_cfg["gae_lambda"]),
        clipping_epsilon=float(ppo_cfg["clipping_epsilon"]),
        learning_rate=float(ppo_cfg["learning_rate"]),
        entropy_cost=float(ppo_cfg["entropy_cost"]),
        max_grad_norm=float(ppo_cfg["max_grad_norm"]),
        normalize_observations=bool(ppo_cfg["normalize_observations"]),
        reward_scaling=float(ppo_cfg["reward_scaling"]),
        num_eval_envs=int(ppo_cfg["num_eval_envs"]),
        deterministic_eval=bool(ppo_cfg["deterministic_eval"]),
        seed=int(config["seed"]),
        progress_fn=progress_fn,
        policy_params_fn=policy_params_fn,
        restore_params=restore,
    )
