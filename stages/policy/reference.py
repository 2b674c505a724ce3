"""The policy's reference format: what the tracking policy is asked to follow, step by step at 50 Hz.

A :class:`Reference` (a frozen pytree) holds, per step t (world frame unless noted):

  base_pos    [T, 3]     m, base body origin
  base_quat   [T, 4]     (w, x, y, z), base to world
  base_linvel [T, 3]     m/s, world frame
  base_angvel [T, 3]     rad/s, body frame
  feet_pos    [T, 4, 3]  m, foot sphere centres, FL FR RL RR
  feet_base   [T, 4, 3]  m, the same feet in the reference's own base frame: R^T (p_foot - p_base)
  contact     [T, 4]     0/1 target contact
  joint_pos   [T, 12]    rad, qpos order (used to initialise episodes; from IK when not recorded)
  joint_vel   [T, 12]    rad/s
  length      []         int, valid steps (a bank pads every reference to the longest, repeating
                         its last step)

Builders: :func:`from_abs` (a planner output, an ``AbsTrajectory``), :func:`from_dataset` (one dataset
trajectory, using its recorded quaternions, velocities and joints), :func:`load_bank` (a dataset split
stacked into a bank [N, T_max, ...]). Inside jit: :func:`step_at` / :func:`window` index a bank.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from stages.dataset.layout import open_dataset
from stages.errors import ArtifactError, UsageError
from stages.robot import constants
from stages.robot.kinematics import feet_in_base
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import quat_conj, quat_mul, quat_to_matrix, quat_to_rotvec, rpy_to_quat


@struct.dataclass
class Reference:
    base_pos: Any
    base_quat: Any
    base_linvel: Any
    base_angvel: Any
    feet_pos: Any
    feet_base: Any
    contact: Any
    joint_pos: Any
    joint_vel: Any
    length: Any

    @property
    def num_steps(self) -> int:
        """Padded number of steps (the T axis)."""
        return int(self.base_pos.shape[-2])


def feet_to_base(base_pos: np.ndarray, base_quat: np.ndarray, feet_pos: np.ndarray) -> np.ndarray:
    """World feet [..., 4, 3] -> base frame [..., 4, 3]: R^T (p_foot - p_base)."""
    R = quat_to_matrix(base_quat)
    return np.einsum("...ji,...fj->...fi", R, feet_pos - base_pos[..., None, :])


def angvel_body_from_quat(quat: np.ndarray, dt: float) -> np.ndarray:
    """Body-frame angular velocity [T, 3] from a quaternion sequence [T, 4] (central differences)."""
    T = quat.shape[0]
    if T < 2:
        return np.zeros((T, 3))
    w = np.zeros((T, 3))
    w[1:-1] = quat_to_rotvec(quat_mul(quat_conj(quat[:-2]), quat[2:])) / (2 * dt)
    w[0] = quat_to_rotvec(quat_mul(quat_conj(quat[0]), quat[1])) / dt
    w[-1] = quat_to_rotvec(quat_mul(quat_conj(quat[-2]), quat[-1])) / dt
    return w


def feet_ik(feet_base: np.ndarray, q0: np.ndarray | None = None, iterations: int = 30) -> np.ndarray:
    """Joint angles [..., 12] that put the feet at ``feet_base`` [..., 4, 3] (base frame), by damped
    Gauss-Newton on :func:`feet_in_base` from the default pose (knees bent backwards), clipped to limits."""
    target = np.asarray(feet_base, dtype=np.float64)
    lead = target.shape[:-2]
    q = np.broadcast_to(constants.DEFAULT_JOINT_POS if q0 is None else q0, lead + (12,)).copy()
    eps = 1e-6
    for _ in range(iterations):
        err = (target - feet_in_base(q)).reshape(lead + (4, 3))
        if np.max(np.abs(err), initial=0.0) < 1e-9:
            break
        J = np.zeros(lead + (4, 3, 3))  # per leg: d foot / d (hip, thigh, calf)
        base = feet_in_base(q)
        for k in range(3):
            dq = np.zeros(12)
            dq[k::3] = eps
            J[..., k] = (feet_in_base(q + dq) - base) / eps
        JT = np.swapaxes(J, -1, -2)
        H = JT @ J + 1e-6 * np.eye(3)
        step = np.linalg.solve(H, (JT @ err[..., None]))[..., 0]
        q = q + step.reshape(lead + (12,))
        q = np.clip(q, constants.JOINT_LOWER, constants.JOINT_UPPER)
    return q


def from_arrays(
    base_pos: np.ndarray,
    base_quat: np.ndarray,
    feet_pos: np.ndarray,
    contact: np.ndarray,
    *,
    dt: float = constants.CONTROL_DT,
    base_linvel: np.ndarray | None = None,
    base_angvel: np.ndarray | None = None,
    joint_pos: np.ndarray | None = None,
    joint_vel: np.ndarray | None = None,
) -> Reference:
    """A single reference from world-frame arrays; missing velocities come from central differences,
    missing joint angles from :func:`feet_ik`."""
    base_pos = np.asarray(base_pos, dtype=np.float64)
    T = base_pos.shape[0]
    if T < 2:
        raise UsageError(f"a reference needs at least 2 steps, got {T}")
    base_quat = np.asarray(base_quat, dtype=np.float64)
    base_quat = base_quat / np.linalg.norm(base_quat, axis=-1, keepdims=True)
    feet_pos = np.asarray(feet_pos, dtype=np.float64)
    feet_b = feet_to_base(base_pos, base_quat, feet_pos)
    if base_linvel is None:
        base_linvel = np.gradient(base_pos, dt, axis=0)
    if base_angvel is None:
        base_angvel = angvel_body_from_quat(base_quat, dt)
    if joint_pos is None:
        joint_pos = feet_ik(feet_b)
    if joint_vel is None:
        joint_vel = np.gradient(np.asarray(joint_pos, dtype=np.float64), dt, axis=0)
    ref = Reference(
        base_pos=base_pos,
        base_quat=base_quat,
        base_linvel=np.asarray(base_linvel, dtype=np.float64),
        base_angvel=np.asarray(base_angvel, dtype=np.float64),
        feet_pos=feet_pos,
        feet_base=feet_b,
        contact=np.asarray(contact).astype(np.float64),
        joint_pos=np.asarray(joint_pos, dtype=np.float64),
        joint_vel=np.asarray(joint_vel, dtype=np.float64),
        length=np.asarray(T, dtype=np.int32),
    )
    _check_finite(ref)
    return ref


def from_abs(traj: AbsTrajectory, dt: float = constants.CONTROL_DT, joint_pos: np.ndarray | None = None) -> Reference:
    """A reference from an absolute trajectory (e.g. a plan: base_pos [T,3], base_rpy [T,3],
    feet_pos [T,4,3], contact [T,4]); velocities by differences, joints by IK unless given."""
    if np.ndim(traj.base_pos) != 2:
        raise UsageError(f"from_abs takes one trajectory [T, 3], got base_pos of shape {np.shape(traj.base_pos)}")
    quat = rpy_to_quat(np.asarray(traj.base_rpy, dtype=np.float64))
    contact = np.asarray(traj.contact, dtype=np.float64)
    contact = (contact > 0.5).astype(np.float64)
    return from_arrays(traj.base_pos, quat, traj.feet_pos, contact, dt=dt, joint_pos=joint_pos)


def from_dataset(arrays: dict[str, np.ndarray], dt: float = constants.CONTROL_DT) -> Reference:
    """A reference from one dataset trajectory (the fields of ``stages.dataset.layout.FIELDS``)."""
    return from_arrays(
        arrays["base_pos"], arrays["base_quat"], arrays["feet_pos"], arrays["contact"], dt=dt,
        base_linvel=arrays["base_linvel"], base_angvel=arrays["base_angvel"],
        joint_pos=arrays["joint_pos"], joint_vel=arrays["joint_vel"],
    )


def _check_finite(ref: Reference) -> None:
    for name in ("base_pos", "base_quat", "base_linvel", "base_angvel", "feet_pos", "joint_pos", "joint_vel"):
        if not np.all(np.isfinite(getattr(ref, name))):
            raise UsageError(f"reference field {name} has non-finite values")


def stack(refs: Sequence[Reference], dtype: Any = np.float32) -> Reference:
    """Stack single references into a bank [N, T_max, ...], padding each with its last step."""
    if not refs:
        raise UsageError("cannot build a reference bank from zero trajectories")
    T = max(int(r.length) for r in refs)

    def pad(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        if x.shape[0] == T:
            return x
        return np.concatenate([x, np.repeat(x[-1:], T - x.shape[0], axis=0)], axis=0)

    fields = {}
    for name in Reference.__dataclass_fields__:
        if name == "length":
            continue
        fields[name] = np.stack([pad(getattr(r, name)) for r in refs]).astype(dtype)
    return Reference(**fields, length=np.asarray([int(r.length) for r in refs], dtype=np.int32))


def as_bank(ref: Reference) -> Reference:
    """A single reference as a bank of one (leading axis 1)."""
    return jax.tree.map(lambda x: np.asarray(x)[None], ref)


def load_references(path: str | Path, split: str = "train", max_trajectories: int = 0) -> tuple[list[Reference], list[str]]:
    """The references of a dataset split, one per trajectory, and their names."""
    with open_dataset(path) as ds:
        names = ds.names(split)
        if max_trajectories:
            names = names[:max_trajectories]
        if not names:
            raise ArtifactError(f"{path} has no trajectories in split {split!r}")
        return [from_dataset(ds.load(n), ds.dt) for n in names], names


def load_bank(path: str | Path, split: str = "train", max_trajectories: int = 0) -> tuple[Reference, list[str]]:
    """The references of a dataset split as a bank, and their names."""
    refs, names = load_references(path, split, max_trajectories)
    return stack(refs), names


# ------------------------------------------------------------------------------------------------
# Indexing inside jit (jax.numpy): a bank [N, T, ...], a reference id i and a step t.
# ------------------------------------------------------------------------------------------------


def _clip_t(bank: Reference, i: Any, t: Any) -> Any:
    return jnp.clip(t, 0, bank.length[i] - 1)


def step_at(bank: Reference, i: Any, t: Any) -> Reference:
    """One step of reference ``i`` at step ``t`` (clipped into [0, length-1]); fields without T axis."""
    tc = _clip_t(bank, i, t)
    return jax.tree.map(lambda x: x[i, tc] if x.ndim > 1 else x[i], bank)


def window(bank: Reference, i: Any, t: Any, n: int) -> Reference:
    """Steps t+1 .. t+n of reference ``i`` (each clipped to the last step): fields [n, ...]."""
    tc = jnp.clip(t + 1 + jnp.arange(n), 0, bank.length[i] - 1)
    return jax.tree.map(lambda x: x[i, tc] if x.ndim > 1 else jnp.broadcast_to(x[i], (n,)), bank)
