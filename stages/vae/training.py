"""What the two VAE training loops share (as Flax's ``TrainState`` and its checkpoint helpers).

:class:`TrainState` holds what a loop carries from one step to the next and writes to its checkpoint:
parameters, Adam state, normaliser, the step count (epochs for the autoregressive VAE, iterations for the
spline VAE) and the loss curves. :func:`fit` is the loop around a kind's step function: progress after
each step, a checkpoint every ``checkpoint_every_s`` seconds, when the time budget runs out and at the
end, and a clean stop on the budget. :func:`steady_seconds` gives the throughput basis.

A checkpoint is a plain dict (numpy arrays, lists, numbers) that :func:`stages.vae.store.write_checkpoint`
stores: ``params``, ``opt_state`` (the optimiser state's leaves, rebuilt against a fresh
``optimizer.init(params)``), ``<step_key>`` (``epoch`` or ``iteration``), ``curves`` and ``norm`` (the
normaliser's fields).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax


@dataclasses.dataclass(frozen=True)
class TrainState:
    """params: model parameters; opt_state: optimiser state; norm: the model's normaliser (a flax struct
    dataclass of arrays); step: epochs or iterations done; curves: {key: one value per logged step}."""

    params: Any
    opt_state: Any
    norm: Any
    step: int
    curves: dict[str, list[float]]

    @classmethod
    def create(cls, params: Any, optimizer: optax.GradientTransformation, norm: Any,
               curve_keys: Sequence[str]) -> TrainState:
        """A fresh state at step 0 with empty curves."""
        return cls(params, optimizer.init(params), norm, 0, {k: [] for k in curve_keys})

    @classmethod
    def restore(cls, saved: dict, optimizer: optax.GradientTransformation, norm_type: type,
                curve_keys: Sequence[str], step_key: str) -> TrainState:
        """The state a :meth:`checkpoint` dict holds (``norm_type``: the normaliser class)."""
        params = jax.tree.map(jnp.asarray, saved["params"])
        treedef = jax.tree.structure(optimizer.init(params))
        opt_state = jax.tree.unflatten(treedef, [jnp.asarray(x) for x in saved["opt_state"]])
        norm = norm_type(**{f.name: jnp.asarray(saved["norm"][f.name]) for f in dataclasses.fields(norm_type)})
        curves = {k: list(map(float, saved["curves"][k])) for k in curve_keys}
        return cls(params, opt_state, norm, int(saved[step_key]), curves)

    def advance(self, params: Any, opt_state: Any, step: int, values: dict[str, float]) -> TrainState:
        """The state after one loop step: new parameters, optimiser state and step, ``values`` appended to
        the curves (one per curve key)."""
        curves = {k: [*v, values[k]] for k, v in self.curves.items()}
        return dataclasses.replace(self, params=params, opt_state=opt_state, step=step, curves=curves)

    def checkpoint(self, step_key: str) -> dict[str, Any]:
        """This state as a checkpoint dict (host numpy arrays; see the module docstring)."""
        return {
            "params": jax.device_get(self.params),
            "opt_state": [np.asarray(x) for x in jax.tree.leaves(self.opt_state)],
            step_key: self.step,
            "curves": {k: np.asarray(v, np.float64) for k, v in self.curves.items()},
            "norm": norm_arrays(self.norm),
        }


def norm_arrays(norm: Any) -> dict[str, np.ndarray]:
    """A normaliser's fields as numpy arrays (AR: mean, std [35]; spline: lo, hi [22])."""
    return {f.name: np.asarray(getattr(norm, f.name)) for f in dataclasses.fields(norm)}


@dataclasses.dataclass
class TrainResult:
    """What a VAE ``train`` returns: host parameters, normaliser, curves, ``step`` (epochs or iterations
    done), ``done`` (False when it stopped early on its time budget) and throughput statistics."""

    params: Any
    norm: Any
    curves: dict[str, list[float]]
    step: int
    done: bool
    stats: dict[str, Any] = dataclasses.field(default_factory=dict)


def fit(
    state: TrainState,
    total: int,
    step_fn: Callable[[TrainState], tuple[TrainState, dict[str, float]]],
    *,
    step_key: str,
    checkpoint_every_s: float,
    progress: Callable[[int, int, dict], None] | None = None,
    checkpoint: Callable[[dict], None] | None = None,
    time_budget_s: float | None = None,
) -> tuple[TrainState, list[float]]:
    """Run ``step_fn`` (state -> (state with a larger step, terms for ``progress``)) until ``state.step``
    reaches ``total`` or the time budget (s) runs out. Returns the last state and the wall time of each step.

    progress(min(step, total), total, terms) after each step; checkpoint(state.checkpoint(step_key)) every
    ``checkpoint_every_s`` seconds, when the time budget runs out and at the end.
    """
    t0 = last_ckpt = time.monotonic()
    times: list[float] = []
    while state.step < total:
        t_step = time.monotonic()
        state, terms = step_fn(state)
        times.append(time.monotonic() - t_step)
        if progress is not None:
            progress(min(state.step, total), total, terms)
        now = time.monotonic()
        out_of_time = time_budget_s is not None and now - t0 >= time_budget_s and state.step < total
        if checkpoint is not None and (now - last_ckpt >= checkpoint_every_s or out_of_time or state.step >= total):
            checkpoint(state.checkpoint(step_key))
            last_ckpt = now
        if out_of_time:
            break
    return state, times


def steady_seconds(times: list[float]) -> float | None:
    """Mean wall time of a step, leaving out this call's first (it includes compilation); None if none ran."""
    steady = times[1:] if len(times) > 1 else times
    return float(np.mean(steady)) if steady else None
