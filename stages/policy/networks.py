"""Policy and value networks of Fig. A.3 as a Brax PPO ``network_factory``, and plain inference.

Both are MLPs with swish activations and a layer norm after the first dense layer:
policy  obs["state"]            -> Dense 32 -> LayerNorm -> swish -> (Dense 32 -> swish) x 3 -> Dense 2*12
value   obs["privileged_state"] -> Dense 256 -> LayerNorm -> swish -> (Dense 256 -> swish) x 4 -> Dense 1
The policy output is (loc, pre-softplus scale) of a tanh-normal distribution (Brax); the deterministic
action is tanh(loc). Observations are normalised by Brax's running mean/std first.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
from flax import linen

POLICY_KEY = "state"
VALUE_KEY = "privileged_state"


class MLP(linen.Module):
    """Dense layers with swish; ``layer_norm`` puts a LayerNorm after the first dense layer."""

    layer_sizes: Sequence[int]
    layer_norm: bool = True

    @linen.compact
    def __call__(self, x: Any) -> Any:
        for i, size in enumerate(self.layer_sizes):
            x = linen.Dense(size, name=f"hidden_{i}", kernel_init=jax.nn.initializers.lecun_uniform())(x)
            if i < len(self.layer_sizes) - 1:
                if i == 0 and self.layer_norm:
                    x = linen.LayerNorm(name="layer_norm")(x)
                x = linen.swish(x)
        return x


def make_network_factory(policy_hidden: Sequence[int], value_hidden: Sequence[int], layer_norm: bool = True):
    """A Brax ``network_factory(obs_size, action_size, preprocess_observations_fn)`` for these MLPs."""
    # brax only here: inference (deterministic_action) must not import brax, which imports MJX
    from brax.training import distribution, networks
    from brax.training.agents.ppo.networks import PPONetworks

    def factory(observation_size: Mapping[str, Any], action_size: int,
                preprocess_observations_fn: Any = lambda x, y: x) -> PPONetworks:
        dist = distribution.NormalTanhDistribution(event_size=action_size)
        policy_module = MLP(layer_sizes=list(policy_hidden) + [dist.param_size], layer_norm=layer_norm)
        value_module = MLP(layer_sizes=list(value_hidden) + [1], layer_norm=layer_norm)

        def size(key: str) -> int:
            s = observation_size[key]
            return int(s if isinstance(s, int) else s[-1])

        def policy_apply(processor_params: Any, params: Any, obs: Mapping[str, Any]) -> Any:
            x = preprocess_observations_fn(obs[POLICY_KEY], networks.normalizer_select(processor_params, POLICY_KEY))
            return policy_module.apply(params, x)

        def value_apply(processor_params: Any, params: Any, obs: Mapping[str, Any]) -> Any:
            x = preprocess_observations_fn(obs[VALUE_KEY], networks.normalizer_select(processor_params, VALUE_KEY))
            return jnp.squeeze(value_module.apply(params, x), axis=-1)

        policy = networks.FeedForwardNetwork(
            init=lambda key: policy_module.init(key, jnp.zeros((1, size(POLICY_KEY)))), apply=policy_apply)
        value = networks.FeedForwardNetwork(
            init=lambda key: value_module.init(key, jnp.zeros((1, size(VALUE_KEY)))), apply=value_apply)
        return PPONetworks(policy_network=policy, value_network=value, parametric_action_distribution=dist)

    return factory


def deterministic_action(policy_params: Any, mean: Any, std: Any, obs_state: Any, *, policy_hidden: Sequence[int],
                         layer_norm: bool = True, action_size: int = 12) -> Any:
    """tanh(loc) of the policy for normalised ``obs_state`` [..., D] (no Brax needed): the same action as
    Brax's ``make_policy(params, deterministic=True)``."""
    module = MLP(layer_sizes=list(policy_hidden) + [2 * action_size], layer_norm=layer_norm)
    out = module.apply(policy_params, (obs_state - mean) / std)
    return jnp.tanh(out[..., :action_size])


def deterministic_action_np(policy_params: Any, mean: Any, std: Any, obs_state: Any, *, layer_norm: bool = True,
                            action_size: int = 12) -> Any:
    """numpy twin of :func:`deterministic_action` (float32, for the CPU runner: no JAX dispatch per step).

    ``policy_params``: the flax tree {"params": {"hidden_i": {"kernel", "bias"}, "layer_norm": {...}}}."""
    import numpy as np

    p = policy_params["params"]
    n = sum(1 for k in p if k.startswith("hidden_"))
    x = (np.asarray(obs_state, np.float32) - mean) / std
    for i in range(n):
        layer = p[f"hidden_{i}"]
        x = x @ layer["kernel"] + layer["bias"]
        if i < n - 1:
            if i == 0 and layer_norm:  # flax LayerNorm: epsilon 1e-6, biased variance
                mu = x.mean(-1, keepdims=True)
                var = ((x - mu) ** 2).mean(-1, keepdims=True)
                x = (x - mu) / np.sqrt(var + 1e-6) * p["layer_norm"]["scale"] + p["layer_norm"]["bias"]
            x = x / (1.0 + np.exp(-x))  # swish
    return np.tanh(x[..., :action_size])
