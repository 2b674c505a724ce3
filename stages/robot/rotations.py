"""Rotation helpers that work on numpy arrays and on JAX arrays (inside jit too).

Conventions: quaternions are (w, x, y, z); Euler angles are roll-pitch-yaw with
R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (intrinsic z-y'-x''), the rotation from the body to the world frame.
All functions broadcast over leading dimensions.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def xp_of(*arrays: Any):
    """numpy for numpy/python inputs, jax.numpy if any input is a JAX array or tracer."""
    for a in arrays:
        if a is None or isinstance(a, np.ndarray | np.generic | float | int | list | tuple):
            continue
        # here, not at the top: the numpy users (dataset generation, Drake) stay JAX-free, and a JAX
        # input means JAX is imported already
        import jax.numpy as jnp

        return jnp
    return np


def _vector(entries: list, xp: Any) -> Any:
    """stack(entries, -1); for numpy by assignment into one array (fewer small-array calls: the CPU
    runner calls these for single states at every control step)."""
    if xp is not np:
        return xp.stack(entries, -1)
    vals = [np.asarray(e) for e in entries]
    shape = np.broadcast_shapes(*(v.shape for v in vals))
    out = np.empty(shape + (len(vals),), np.result_type(*vals))
    for i, v in enumerate(vals):
        out[..., i] = v
    return out


def _matrix(rows: list, xp: Any) -> Any:
    """stack([stack(row, -1) for row in rows], -2) (see :func:`_vector`)."""
    if xp is not np:
        return xp.stack([xp.stack(r, -1) for r in rows], -2)
    vals = [[np.asarray(e) for e in r] for r in rows]
    flat = [v for r in vals for v in r]
    shape = np.broadcast_shapes(*(v.shape for v in flat))
    out = np.empty(shape + (len(rows), len(rows[0])), np.result_type(*flat))
    for i, r in enumerate(vals):
        for j, v in enumerate(r):
            out[..., i, j] = v
    return out


def wrap_angle(a: Any) -> Any:
    """Wrap to [-pi, pi)."""
    xp = xp_of(a)
    return xp.mod(a + np.pi, 2 * np.pi) - np.pi


def rot_z(yaw: Any) -> Any:
    """[..., 3, 3] rotation about z."""
    xp = xp_of(yaw)
    c, s = xp.cos(yaw), xp.sin(yaw)
    z, o = xp.zeros_like(c), xp.ones_like(c)
    return _matrix([[c, -s, z], [s, c, z], [z, z, o]], xp)


def rot_z2(yaw: Any) -> Any:
    """[..., 2, 2] planar rotation."""
    xp = xp_of(yaw)
    c, s = xp.cos(yaw), xp.sin(yaw)
    return _matrix([[c, -s], [s, c]], xp)


def rot_x(a: Any) -> Any:
    xp = xp_of(a)
    c, s = xp.cos(a), xp.sin(a)
    z, o = xp.zeros_like(c), xp.ones_like(c)
    return _matrix([[o, z, z], [z, c, -s], [z, s, c]], xp)


def rot_y(a: Any) -> Any:
    xp = xp_of(a)
    c, s = xp.cos(a), xp.sin(a)
    z, o = xp.zeros_like(c), xp.ones_like(c)
    return _matrix([[c, z, s], [z, o, z], [-s, z, c]], xp)


def rpy_to_matrix(rpy: Any) -> Any:
    """[..., 3] roll, pitch, yaw -> [..., 3, 3]."""
    return rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])


def quat_to_matrix(q: Any) -> Any:
    """[..., 4] (w, x, y, z), normalised internally -> [..., 3, 3]."""
    xp = xp_of(q)
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _matrix(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        xp,
    )


def matrix_to_rpy(R: Any) -> Any:
    """[..., 3, 3] -> [..., 3] roll, pitch, yaw (pitch in [-pi/2, pi/2])."""
    xp = xp_of(R)
    roll = xp.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = xp.arcsin(xp.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = xp.arctan2(R[..., 1, 0], R[..., 0, 0])
    return _vector([roll, pitch, yaw], xp)


def quat_to_rpy(q: Any) -> Any:
    return matrix_to_rpy(quat_to_matrix(q))


def rpy_to_quat(rpy: Any) -> Any:
    """[..., 3] -> [..., 4] (w, x, y, z) with w >= 0."""
    xp = xp_of(rpy)
    cr, sr = xp.cos(rpy[..., 0] / 2), xp.sin(rpy[..., 0] / 2)
    cp, sp = xp.cos(rpy[..., 1] / 2), xp.sin(rpy[..., 1] / 2)
    cy, sy = xp.cos(rpy[..., 2] / 2), xp.sin(rpy[..., 2] / 2)
    q = _vector(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        xp,
    )
    return q * xp.where(q[..., :1] < 0, -1.0, 1.0)


def quat_mul(a: Any, b: Any) -> Any:
    xp = xp_of(a, b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return _vector(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        xp,
    )


def quat_conj(q: Any) -> Any:
    xp = xp_of(q)
    return q * xp.asarray([1.0, -1.0, -1.0, -1.0])


def quat_to_rotvec(q: Any) -> Any:
    """[..., 4] unit quaternion -> [..., 3] rotation vector (axis * angle, angle in [0, pi])."""
    xp = xp_of(q)
    q = q * xp.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = xp.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2 * xp.arctan2(s, q[..., :1])
    scale = xp.where(s > 1e-9, angle / xp.where(s > 1e-9, s, 1.0), 2.0)
    return v * scale


def rotation_error_vector(q: Any, q_target: Any) -> Any:
    """Rotation vector of q^-1 * q_target (in the frame of q), [..., 3] rad."""
    return quat_to_rotvec(quat_mul(quat_conj(q), q_target))
