"""Dataset access for VAE training: relative trajectories as padded arrays, normalisers (numpy side).

Trajectories are read once through :func:`stages.dataset.layout.open_dataset`, converted to the relative
form ``o`` [T, 22] (and the context form [T, 35]) and packed into one zero-padded float32 array
[num_traj, T_max, D] with their lengths, so training can gather slices on the device.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.dataset.layout import open_dataset
from stages.errors import UsageError
from stages.robot.representation import CTX_DIM, REL_DIM, rel_to_context


@dataclass(frozen=True)
class TrajectorySet:
    """Relative trajectories of one split.

    names: trajectory names; ctx: [num_traj, T_max, 35] context form (rel in 0:22), float32, zero padded;
    lengths: [num_traj] int; dt: s.
    """

    names: tuple[str, ...]
    ctx: np.ndarray
    lengths: np.ndarray
    dt: float

    @property
    def rel(self) -> np.ndarray:
        return self.ctx[..., :REL_DIM]

    def trajectory(self, i: int) -> np.ndarray:
        """Context form of trajectory i, [T_i, 35]."""
        return self.ctx[i, : self.lengths[i]]

    def steps(self) -> np.ndarray:
        """All valid steps stacked, [sum T_i, 35] (for normalisation statistics)."""
        return np.concatenate([self.trajectory(i) for i in range(len(self.names))], axis=0)


def pack_trajectories(rels: list[np.ndarray], names: list[str], dt: float) -> TrajectorySet:
    T_max = max(r.shape[0] for r in rels)
    ctx = np.zeros((len(rels), T_max, CTX_DIM), np.float32)
    for i, r in enumerate(rels):
        ctx[i, : r.shape[0]] = rel_to_context(r, dt)
    return TrajectorySet(tuple(names), ctx, np.array([r.shape[0] for r in rels], np.int64), dt)


def load_split(
    path: str | Path, split: str = "train", num_trajectories: int = 0, min_length: int = 1, why: str = ""
) -> TrajectorySet:
    """Load the first ``num_trajectories`` (0: all) trajectories of ``split`` that have >= min_length steps.

    ``why`` explains ``min_length`` in the error message. ``split`` is ``train``, ``valid`` or ``all``. A dataset without the split's mask falls back to all
    trajectories (``train``) or to none (``valid``).
    """
    with open_dataset(path) as ds:
        try:
            names = ds.names(split)
        except Exception:  # noqa: BLE001 - a dataset without masks
            names = ds.names("all") if split != "valid" else []
        rels, kept = [], []
        for n in names:
            r = ds.rel(n).astype(np.float32)
            if r.shape[0] < min_length:
                continue
            rels.append(r)
            kept.append(n)
            if num_trajectories and len(kept) >= num_trajectories:
                break
        dt = ds.dt
    if not rels:
        raise UsageError(
            f"{path}: no '{split}' trajectories with at least {min_length} steps{why}; use a dataset with longer "
            "trajectories" + (" or change those settings" if why else "")
        )
    return pack_trajectories(rels, kept, dt)


def zscore_stats(x: np.ndarray, min_std: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Per-column mean and std of x [N, D] (float32); std below ``min_std`` becomes 1."""
    mean = x.mean(0).astype(np.float32)
    std = x.std(0).astype(np.float32)
    std = np.where(std < min_std, 1.0, std).astype(np.float32)
    return mean, std


def minmax_stats(x: np.ndarray, min_range: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Per-column (lo, hi) of x [N, D]; a constant column gets hi = lo + 1."""
    lo = x.min(0).astype(np.float32)
    hi = x.max(0).astype(np.float32)
    hi = np.where(hi - lo < min_range, lo + 1.0, hi).astype(np.float32)
    return lo, hi

