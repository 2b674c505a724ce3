"""Shared evaluation plumbing: held-out trajectories in a local frame and batched start states (numpy).

Evaluations work from the relative representation only: each held-out trajectory is integrated from
the origin with yaw 0 at its first step (``rel_to_abs_from_first``), which reproduces the recorded
motion exactly up to a rigid planar transform. Absolute errors (drift) and foot slip are invariant
to that transform.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from stages.robot.representation import AbsTrajectory, rel_to_abs_from_first
from stages.vae.api import StartState, start_state_from_abs


def local_abs(rel: np.ndarray, dt: float) -> AbsTrajectory:
    """rel [T, 22] -> AbsTrajectory [T] with step 0 at the origin, yaw 0 (float64)."""
    rel = np.asarray(rel, np.float64)
    return rel_to_abs_from_first(rel, np.zeros(2), np.float64(0.0), dt)


def slice_abs(a: AbsTrajectory, start: int, stop: int) -> AbsTrajectory:
    return AbsTrajectory(a.base_pos[start:stop], a.base_rpy[start:stop], a.feet_pos[start:stop], a.contact[start:stop])


def start_at(abs_traj: AbsTrajectory, current: int, dt: float) -> StartState:
    """StartState at step ``current`` (>= 2) from the steps up to it."""
    return start_state_from_abs(slice_abs(abs_traj, 0, current + 1), dt)


def stack_starts(starts: list[StartState]) -> StartState:
    return jax.tree.map(lambda *xs: np.stack(xs), *starts)


def index_start(starts: StartState, i: int) -> StartState:
    return jax.tree.map(lambda x: x[i], starts)


def to_numpy(tree: Any) -> Any:
    return jax.tree.map(lambda x: np.asarray(x), tree)
