"""Feet forward kinematics of the Go2, for numpy and JAX (jit/vmap/grad) alike.

Chain per leg (menagerie go2.xml, all body frames unrotated): base -> hip offset, rotation about x by
q_hip -> thigh offset, rotation about y by q_thigh -> calf offset (0, 0, -0.213), rotation about y by
q_calf -> foot sphere centre (-0.002, 0, -0.213). ``tests/test_robot.py`` checks this against MuJoCo.
"""

from __future__ import annotations

from typing import Any

from stages.robot import constants
from stages.robot.rotations import quat_to_matrix, rot_x, rot_y, xp_of


def feet_in_base(q: Any) -> Any:
    """Foot sphere centres in the base frame. q: [..., 12] joint angles (qpos order) -> [..., 4, 3] m."""
    xp = xp_of(q)
    q = xp.asarray(q)
    legs = q.reshape(q.shape[:-1] + (4, 3))
    hip, thigh, calf = legs[..., 0], legs[..., 1], legs[..., 2]
    foot = xp.asarray(constants.FOOT_OFFSET)
    calf_off = xp.asarray(constants.CALF_OFFSET)
    in_thigh = calf_off + (rot_y(calf) @ foot[..., None])[..., 0]
    in_hip = xp.asarray(constants.THIGH_OFFSETS) + (rot_y(thigh) @ in_thigh[..., None])[..., 0]
    return xp.asarray(constants.HIP_OFFSETS) + (rot_x(hip) @ in_hip[..., None])[..., 0]


def feet_world(base_pos: Any, base_quat: Any, q: Any) -> Any:
    """Foot sphere centres in the world frame.

    base_pos: [..., 3] m; base_quat: [..., 4] (w, x, y, z) base-to-world; q: [..., 12] -> [..., 4, 3] m.
    """
    xp = xp_of(base_pos, base_quat, q)
    R = quat_to_matrix(xp.asarray(base_quat))
    fb = feet_in_base(q)
    return xp.asarray(base_pos)[..., None, :] + xp.einsum("...ij,...fj->...fi", R, fb)


def feet_world_from_qpos(qpos: Any) -> Any:
    """[..., 19] MuJoCo qpos (xyz, quat wxyz, 12 joints) -> [..., 4, 3] foot centres, world frame."""
    return feet_world(qpos[..., 0:3], qpos[..., 3:7], qpos[..., 7:19])

