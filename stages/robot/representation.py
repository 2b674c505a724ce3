"""Trajectory representations (thesis 3.2.1, Eq. 21), for numpy and JAX (jit, vmap, grad).

Absolute form (:class:`AbsTrajectory`), at 50 Hz: base position [T, 3] (world, m), base roll/pitch/yaw
[T, 3] (rad), feet positions [T, 4, 3] (world, foot sphere centres, FL FR RL RR), contact [T, 4] (0/1 or
probabilities).

Relative form ``o`` [T, 22], in this order (index constants below):
  0:2   base xy velocity in the yaw frame (m/s): R_z(yaw_t)^T (p_xy,t - p_xy,t-1) / dt
  2     base z (m)
  3:5   base roll, pitch (rad)
  5     yaw rate (rad/s): wrap(yaw_t - yaw_t-1) / dt
  6:18  feet relative to base xy and yaw (Eq. 21): R_z(yaw_t)^T (p_foot - (p_xy, 0)), per foot x y z
  18:22 contact
Velocities are backward differences; the first step of a trajectory copies the second.

Context form ``o_bar`` [T, 35] (thesis 3.2.2) appends base z velocity (index 22) and the relative feet
velocities (23:35), also backward differences.

The inverse (:func:`rel_to_abs`) integrates base xy and yaw from the pose of the step *before* the first
relative step (the last context step when decoding), so every velocity is used: yaw_t = yaw_{t-1} +
dt * yaw_rate_t, p_xy,t = p_xy,t-1 + dt * R_z(yaw_t) v_t. Reconstructed yaw is continuous (not wrapped).
All functions take leading batch dimensions: [..., T, 22].
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from stages.robot.constants import CONTROL_DT
from stages.robot.rotations import rot_z2, wrap_angle, xp_of

REL_DIM = 22
CTX_DIM = 35
VEL_XY = slice(0, 2)
Z = 2
ROLL_PITCH = slice(3, 5)
YAW_RATE = 5
FEET = slice(6, 18)
CONTACT = slice(18, 22)
NON_CONTACT = slice(0, 18)
Z_VEL = 22
FEET_VEL = slice(23, 35)

REL_NAMES: tuple[str, ...] = (
    ("vx", "vy", "z", "roll", "pitch", "yaw_rate")
    + tuple(f"{f}_{a}" for f in ("FL", "FR", "RL", "RR") for a in "xyz")
    + tuple(f"{f}_contact" for f in ("FL", "FR", "RL", "RR"))
)
CTX_NAMES: tuple[str, ...] = REL_NAMES + ("vz",) + tuple(f"{f}_v{a}" for f in ("FL", "FR", "RL", "RR") for a in "xyz")


class AbsTrajectory(NamedTuple):
    """Absolute trajectory (a JAX pytree). Shapes with leading batch dims allowed."""

    base_pos: Any  # [..., T, 3] world, m
    base_rpy: Any  # [..., T, 3] rad
    feet_pos: Any  # [..., T, 4, 3] world, m
    contact: Any  # [..., T, 4]

    @property
    def num_steps(self) -> int:
        return self.base_pos.shape[-2]


#: The time axis of each AbsTrajectory field.
_TIME_AXIS = {"base_pos": -2, "base_rpy": -2, "feet_pos": -3, "contact": -2}


def _backward_diff(x: Any, axis: int, dt: float) -> Any:
    """Backward difference along ``axis`` with the first value copied from the second (zeros if T == 1)."""
    xp = xp_of(x)
    x = xp.moveaxis(x, axis, 0)
    if x.shape[0] < 2:
        d = xp.zeros_like(x)
    else:
        d = (x[1:] - x[:-1]) / dt
        d = xp.concatenate([d[:1], d], axis=0)
    return xp.moveaxis(d, 0, axis)


def _rotate_xy(R2: Any, v: Any) -> Any:
    xp = xp_of(R2, v)
    return xp.einsum("...ij,...j->...i", R2, v)


def _rotate_xy_T(R2: Any, v: Any) -> Any:
    xp = xp_of(R2, v)
    return xp.einsum("...ji,...j->...i", R2, v)


def feet_world_to_rel(feet_pos: Any, base_xy: Any, yaw: Any) -> Any:
    """Eq. 21. feet_pos [..., 4, 3], base_xy [..., 2], yaw [...] -> [..., 4, 3]."""
    xp = xp_of(feet_pos, base_xy, yaw)
    d_xy = feet_pos[..., :2] - base_xy[..., None, :]
    rel_xy = _rotate_xy_T(rot_z2(yaw)[..., None, :, :], d_xy)
    return xp.concatenate([rel_xy, feet_pos[..., 2:3]], axis=-1)


def feet_rel_to_world(feet_rel: Any, base_xy: Any, yaw: Any) -> Any:
    """Inverse of Eq. 21. feet_rel [..., 4, 3] -> world [..., 4, 3]."""
    xp = xp_of(feet_rel, base_xy, yaw)
    w_xy = _rotate_xy(rot_z2(yaw)[..., None, :, :], feet_rel[..., :2]) + base_xy[..., None, :]
    return xp.concatenate([w_xy, feet_rel[..., 2:3]], axis=-1)


def abs_to_rel(traj: AbsTrajectory, dt: float = CONTROL_DT) -> Any:
    """Absolute -> relative representation ``o`` [..., T, 22]."""
    xp = xp_of(traj.base_pos, traj.base_rpy, traj.feet_pos, traj.contact)
    pos, rpy = xp.asarray(traj.base_pos), xp.asarray(traj.base_rpy)
    yaw = rpy[..., 2]
    T = pos.shape[-2]
    if T >= 2:
        dyaw = wrap_angle(yaw[..., 1:] - yaw[..., :-1]) / dt
        yaw_rate = xp.concatenate([dyaw[..., :1], dyaw], axis=-1)
        v_world = (pos[..., 1:, :2] - pos[..., :-1, :2]) / dt
        v_rel = _rotate_xy_T(rot_z2(yaw[..., 1:]), v_world)
        v_rel = xp.concatenate([v_rel[..., :1, :], v_rel], axis=-2)
    else:
        yaw_rate = xp.zeros_like(yaw)
        v_rel = xp.zeros_like(pos[..., :2])
    feet_rel = feet_world_to_rel(xp.asarray(traj.feet_pos), pos[..., :2], yaw)
    feet_flat = feet_rel.reshape(feet_rel.shape[:-2] + (12,))
    contact = xp.asarray(traj.contact).astype(pos.dtype)
    return xp.concatenate(
        [v_rel, pos[..., 2:3], rpy[..., 0:2], yaw_rate[..., None], feet_flat, contact], axis=-1
    )


def rel_to_abs(rel: Any, prev_xy: Any, prev_yaw: Any, dt: float = CONTROL_DT) -> AbsTrajectory:
    """Relative [..., T, 22] -> absolute, integrating from the pose of the step before ``rel[..., 0, :]``.

    prev_xy: [..., 2] m; prev_yaw: [...] rad. Returns T steps (the previous pose is not included).
    """
    xp = xp_of(rel, prev_xy, prev_yaw)
    rel = xp.asarray(rel)
    prev_xy = xp.asarray(prev_xy, dtype=rel.dtype)
    prev_yaw = xp.asarray(prev_yaw, dtype=rel.dtype)
    yaw = prev_yaw[..., None] + dt * xp.cumsum(rel[..., YAW_RATE], axis=-1)
    step_xy = _rotate_xy(rot_z2(yaw), rel[..., VEL_XY]) * dt
    xy = prev_xy[..., None, :] + xp.cumsum(step_xy, axis=-2)
    base_pos = xp.concatenate([xy, rel[..., Z : Z + 1]], axis=-1)
    base_rpy = xp.concatenate([rel[..., ROLL_PITCH], yaw[..., None]], axis=-1)
    feet_rel = rel[..., FEET].reshape(rel.shape[:-1] + (4, 3))
    feet = feet_rel_to_world(feet_rel, xy, yaw)
    return AbsTrajectory(base_pos, base_rpy, feet, rel[..., CONTACT])


def rel_to_abs_from_first(rel: Any, first_xy: Any, first_yaw: Any, dt: float = CONTROL_DT) -> AbsTrajectory:
    """Like :func:`rel_to_abs`, but step 0 sits at (first_xy, first_yaw) and rel[0]'s velocities are unused.

    This is the exact inverse of :func:`abs_to_rel` for a whole recorded trajectory.
    """
    xp = xp_of(rel, first_xy, first_yaw)
    rel = xp.asarray(rel)
    first_xy = xp.asarray(first_xy, dtype=rel.dtype)
    first_yaw = xp.asarray(first_yaw, dtype=rel.dtype)
    head = rel[..., :1, :]
    # step 0 itself: no motion from the given pose (zero xy velocity and yaw rate)
    moving = np.zeros(REL_DIM, dtype=bool)
    moving[[0, 1, YAW_RATE]] = True
    head_abs = rel_to_abs(xp.where(xp.asarray(moving), 0.0, head), first_xy, first_yaw, dt)
    if rel.shape[-2] == 1:
        return head_abs
    tail_abs = rel_to_abs(rel[..., 1:, :], first_xy, first_yaw, dt)
    return AbsTrajectory(
        *(xp.concatenate([h, t], axis=_TIME_AXIS[f]) for f, h, t in zip(AbsTrajectory._fields, head_abs, tail_abs, strict=True))
    )


def rel_to_context(rel: Any, dt: float = CONTROL_DT) -> Any:
    """Relative [..., T, 22] -> context form [..., T, 35] (adds base z velocity and relative feet velocities)."""
    xp = xp_of(rel)
    rel = xp.asarray(rel)
    z_vel = _backward_diff(rel[..., Z : Z + 1], -2, dt)
    feet_vel = _backward_diff(rel[..., FEET], -2, dt)
    return xp.concatenate([rel, z_vel, feet_vel], axis=-1)


def abs_from_arrays(base_pos: Any, base_rpy: Any, feet_pos: Any, contact: Any) -> AbsTrajectory:
    """Build an :class:`AbsTrajectory` from dataset arrays (numpy), contact as float."""
    return AbsTrajectory(
        np.asarray(base_pos, dtype=np.float64),
        np.asarray(base_rpy, dtype=np.float64),
        np.asarray(feet_pos, dtype=np.float64),
        np.asarray(contact).astype(np.float64),
    )
