"""Training wrappers for :class:`~stages.policy.env.TrackingEnv` (pass :func:`wrap_for_training` to Brax
PPO as ``wrap_env_fn``).

Brax's default ``AutoResetWrapper`` restores each environment's *first* state on ``done`` and keeps its
``info``, so every episode would replay the same reference from the same step. Here a finished
environment gets a real ``env.reset`` with a fresh key (a new reference, start step, pushes and noise).
The wrapper also keeps Brax's episode bookkeeping (``steps``, ``truncation``, ``episode_done``,
``episode_metrics``) and marks the end of a reference or of ``episode_length`` as a truncation (no
failure), so PPO does not treat it as a terminal state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from stages.policy.compat import import_mjx

import_mjx()  # before brax, which imports mjx
from brax.envs.base import Env, State, Wrapper  # noqa: E402
from brax.envs.wrappers.training import DomainRandomizationVmapWrapper, VmapWrapper  # noqa: E402

#: info keys owned by this wrapper (not reset by the env)
_OWN = ("steps", "truncation", "episode_done", "episode_metrics")


def _where(done: Any, x: Any, y: Any) -> Any:
    d = jnp.reshape(done, done.shape + (1,) * (x.ndim - done.ndim))
    return jnp.where(d > 0.5, x, y)


class EpisodeResetWrapper(Wrapper):
    """Episode length, truncation flags, episode metrics and full resets for a batched env."""

    def __init__(self, env: Env, episode_length: int):
        super().__init__(env)
        self.episode_length = int(episode_length)

    def reset(self, rng: Any) -> State:
        state = self.env.reset(rng)
        zeros = jnp.zeros(rng.shape[:-1])
        state.info["steps"] = zeros
        state.info["truncation"] = zeros
        state.info["episode_done"] = zeros
        state.info["episode_metrics"] = {"sum_reward": zeros, "length": zeros, **{k: zeros for k in state.metrics}}
        return state

    def step(self, state: State, action: Any) -> State:
        steps = jnp.where(state.done > 0.5, 0.0, state.info["steps"])
        nstate = self.env.step(state, action)
        steps = steps + 1.0
        done = jnp.maximum(nstate.done, (steps >= self.episode_length).astype(nstate.done.dtype))
        truncation = done * (1.0 - nstate.info["fail"])

        prev_done = state.info["episode_done"]
        em = {k: v * (1.0 - prev_done) for k, v in state.info["episode_metrics"].items()}
        em["sum_reward"] = em["sum_reward"] + nstate.reward
        em["length"] = em["length"] + 1.0
        for k, v in nstate.metrics.items():
            em[k] = em[k] + v

        keys = jax.vmap(lambda k: jax.random.fold_in(k, 0x5EED))(nstate.info["rng"])
        fresh = self.env.reset(keys)
        pipeline_state = jax.tree.map(lambda x, y: _where(done, x, y), fresh.pipeline_state, nstate.pipeline_state)
        obs = jax.tree.map(lambda x, y: _where(done, x, y), fresh.obs, nstate.obs)
        env_info = {k: jax.tree.map(lambda x, y: _where(done, x, y), fresh.info[k], nstate.info[k])
                    for k in fresh.info if k not in _OWN}
        info = {**nstate.info, **env_info, "steps": steps, "truncation": truncation, "episode_done": done,
                "episode_metrics": em}
        return nstate.replace(pipeline_state=pipeline_state, obs=obs, done=done, info=info)


def wrap_for_training(
    env: Env,
    episode_length: int = 750,
    action_repeat: int = 1,
    randomization_fn: Callable[[Any], tuple[Any, Any]] | None = None,
) -> Wrapper:
    """Vmap (with per-env physics randomisation if given) + :class:`EpisodeResetWrapper`."""
    if action_repeat != 1:
        raise ValueError("the tracking env runs one reference step per action; action_repeat must be 1")
    env = VmapWrapper(env) if randomization_fn is None else DomainRandomizationVmapWrapper(env, randomization_fn)
    return EpisodeResetWrapper(env, episode_length)
