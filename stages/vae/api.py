"""The interface between trained VAEs and their users (the planner, execute, benchmarks).

A trained VAE artifact loads (``load_latent_model(path)``, implemented by the VAE stage) into an object
satisfying :class:`LatentModel`. The planner optimises a flat vector ``z`` of ``param_dim(T)`` values
and calls ``decode(z, start)`` inside one jitted GMMVI loop, so ``decode`` must be a pure JAX function
of (z, start) -- jittable, vmappable and differentiable in z -- with the model parameters closed over.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from stages.robot.constants import CONTROL_DT
from stages.robot.representation import AbsTrajectory, abs_to_rel, rel_to_context

#: Context steps the autoregressive VAE is conditioned on (thesis: l_ctx = 2).
CONTEXT_STEPS = 2


class StartState(NamedTuple):
    """Where a plan starts (a JAX pytree; all arrays, no batch dims).

    context:  [CONTEXT_STEPS, 35] the last steps in context form (oldest first); the last row is the
              current step.
    rel:      [22] the current step in the relative representation.
    base_pos: [3], base_rpy: [3], feet_pos: [4, 3], contact: [4]: the current absolute state (world).
    """

    context: Any
    rel: Any
    base_pos: Any
    base_rpy: Any
    feet_pos: Any
    contact: Any


class Decoded(NamedTuple):
    """A decoded plan. ``rel`` [T, 22] and ``abs`` (AbsTrajectory of T steps) are the planned steps
    *after* the current one (step k is k+1 control steps ahead), integrated from the current pose.

    latents: [..., D_z] the Cartesian latent values the plan passes through (for the z-in-range reward).
    aux: model-specific extras (e.g. ``dphase`` for the spline VAE, and ``start_rel``/``start_abs`` for the
    spline start-state rewards: the model's reconstruction of the current step).
    """

    rel: Any
    abs: AbsTrajectory
    latents: Any
    aux: dict


class LatentModel(Protocol):
    kind: str  # a name of the registry stages.vae.kinds: "autoregressive" or "spline"
    dt: float

    def param_dim(self, horizon_steps: int) -> int:
        """Length of the planner's optimisation vector for a horizon of ``horizon_steps`` 50 Hz steps."""

    def horizon_steps(self, horizon_steps: int) -> int:
        """The number of steps ``decode`` actually returns for a requested horizon (>= requested)."""

    def decode(self, z: Any, start: StartState, horizon_steps: int) -> Decoded:
        """Pure JAX: z [param_dim] -> Decoded over horizon_steps(horizon_steps) steps."""

    def encode(self, rel_history: Any) -> Any:
        """Encode a relative trajectory into the planner's parameterisation (for warm starts / tests)."""


def start_state_from_abs(history: AbsTrajectory, dt: float = CONTROL_DT) -> StartState:
    """Build a StartState from the last >= CONTEXT_STEPS + 1 absolute steps (numpy, world frame).

    One extra step before the context is used so the context's finite-difference velocities are real.
    """
    T = history.base_pos.shape[0]
    if T < CONTEXT_STEPS + 1:
        raise ValueError(f"need at least {CONTEXT_STEPS + 1} history steps for a start state, got {T}")
    rel = abs_to_rel(history, dt)
    ctx = rel_to_context(rel, dt)[-CONTEXT_STEPS:]
    return StartState(
        context=np.asarray(ctx, np.float32),
        rel=np.asarray(rel[-1], np.float32),
        base_pos=np.asarray(history.base_pos[-1], np.float32),
        base_rpy=np.asarray(history.base_rpy[-1], np.float32),
        feet_pos=np.asarray(history.feet_pos[-1], np.float32),
        contact=np.asarray(history.contact[-1], np.float32),
    )
