"""The policy artifact (kind ``policy``): save a training result, load it for inference or to resume.

Layout (schema version 1)::

    /params/normalizer   mean, std, summed_variance (each {state, privileged_state}), count, std_eps
    /params/policy       flax parameters of the policy MLP (Fig. A.3)
    /params/value        flax parameters of the value MLP (kept so training can resume)
    /curves/<name>       [K] one value per evaluation; ``step`` = env steps (incl. resumed runs)
    root attrs           env_steps (int), invocations (int), obs_dims (JSON), kind, schema_version,
                         gmmloco_manifest (config = the full policy config, metrics = summary)

``load_policy(path).act(obs_state)`` is the jitted deterministic policy (tanh of the mean) on the
``state`` observation of :mod:`stages.policy.obs`; it needs only JAX and flax (no brax, no MJX).
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from stages import artifact
from stages.errors import ArtifactError
from stages.policy.networks import deterministic_action, deterministic_action_np
from stages.policy.obs import policy_obs_dim, privileged_obs_dim
from stages.policy.train import TrainOutput


def save_policy(path: str | Path, out: TrainOutput, *, inputs: dict[str, str | Path] | None = None,
                force: bool = False, command: str | None = None) -> Path:
    """Write ``out`` atomically as a policy artifact; ``inputs`` maps roles (``dataset``, ``resumed_from``)
    to the artifacts it was made from."""
    m = artifact.make_manifest("policy", config=out.config, seed=int(out.config.get("seed", 0)), inputs=inputs,
                               metrics=out.metrics, command=command)
    L = int(out.config["env"]["lookahead"])
    with artifact.create(path, m, force=force) as w:
        params = w.h5.create_group("params")
        for key in ("normalizer", "policy", "value"):
            artifact.save_tree(params, out.params[key], key)
        curves = w.h5.create_group("curves")
        for name, values in out.curves.items():
            curves.create_dataset(name, data=np.asarray(values, dtype=np.float64))
        w.h5.attrs["env_steps"] = int(out.env_steps)
        w.h5.attrs["invocations"] = int(out.invocations)
        w.h5.attrs["obs_dims"] = json.dumps({"state": policy_obs_dim(L), "privileged_state": privileged_obs_dim(L)})
    return Path(path)


def load_output(path: str | Path) -> TrainOutput:
    """A policy artifact as a :class:`TrainOutput` (to resume training or to inspect)."""
    with artifact.open_artifact(path, "policy") as a:
        try:
            params = {key: artifact.load_tree(a["params"], key) for key in ("normalizer", "policy", "value")}
            curves = {k: a["curves"][k][()] for k in a["curves"]}
            env_steps = int(a.h5.attrs["env_steps"])
            invocations = int(a.h5.attrs.get("invocations", 1))
        except (KeyError, ValueError) as exc:
            raise ArtifactError(f"{path} is an incomplete policy artifact ({exc}); retrain with gmmloco train-policy") from exc
        return TrainOutput(params=params, curves=curves, metrics=dict(a.manifest.metrics), config=a.manifest.config,
                           env_steps=env_steps, invocations=invocations)


class Policy:
    """A trained policy for inference. ``act(obs_state [..., D]) -> action [..., 12]`` in [-1, 1]; the joint
    targets are ``q_default + config["env"]["action_scale"] * action``."""

    def __init__(self, out: TrainOutput, path: str | Path | None = None):
        import jax
        import jax.numpy as jnp


        self.path = Path(path) if path else None
        self.config = out.config
        self.metrics = out.metrics
        self.curves = out.curves
        self.env_steps = out.env_steps
        norm = out.params["normalizer"]
        self.obs_dim = int(np.asarray(norm["mean"]["state"]).shape[-1])
        expected = policy_obs_dim(int(self.config["env"]["lookahead"]))
        if self.obs_dim != expected:
            raise ArtifactError(f"{path}: policy observation size {self.obs_dim}, this gmmloco builds {expected}; "
                                "retrain with gmmloco train-policy")
        net = self.config["network"]
        self._params = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), out.params["policy"])
        self._mean = jnp.asarray(norm["mean"]["state"], jnp.float32)
        self._std = jnp.asarray(norm["std"]["state"], jnp.float32)
        fn = partial(deterministic_action, policy_hidden=tuple(net["policy_hidden"]), layer_norm=bool(net["layer_norm"]))
        self._act = jax.jit(lambda obs: fn(self._params, self._mean, self._std, obs))
        self._np = (jax.tree.map(lambda x: np.asarray(x, np.float32), out.params["policy"]),
                    np.asarray(norm["mean"]["state"], np.float32), np.asarray(norm["std"]["state"], np.float32))
        self._layer_norm = bool(net["layer_norm"])

    def act(self, obs_state: Any) -> np.ndarray:
        """The deterministic action in numpy (the same maths as :attr:`jax_act`, float32)."""
        params, mean, std = self._np
        return deterministic_action_np(params, mean, std, obs_state, layer_norm=self._layer_norm)

    @property
    def jax_act(self) -> Any:
        """The jitted JAX function obs -> action (for use inside other jitted code)."""
        return self._act


def load_policy(path: str | Path) -> Policy:
    """Load a policy artifact (kind and schema checked) for inference."""
    return Policy(load_output(path), path)
