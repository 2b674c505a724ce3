"""The CPU runner's observation of one robot state, in few numpy calls (the MPC loop's hot path).

:func:`stages.policy.runner.observe` builds the policy observation with the array-generic functions of
:mod:`stages.policy.obs` (the MJX env's maths). Called for a single state at every 50 Hz control step,
those generic functions spend most of their time on small-array bookkeeping (about 3 ms a step on a
laptop core, 4x the physics). :class:`Observer` computes the same values for one state with scalar
quaternion algebra and one vectorised forward kinematics of the four legs, and precomputes per reference
what depends only on the reference (the lookahead windows). ``tests/test_fast_obs.py`` checks it against
:func:`stages.policy.runner.observe` on random states and references.
"""

from __future__ import annotations

import math

import numpy as np

from stages.policy.obs import RobotState
from stages.policy.reference import Reference
from stages.robot import constants

_FOOT = constants.FOOT_OFFSET
_CALF = constants.CALF_OFFSET
_THIGH_Y = constants.THIGH_OFFSETS[:, 1]
_HIP = constants.HIP_OFFSETS
_DEFAULT_Q = constants.DEFAULT_JOINT_POS


def rotation(w: float, x: float, y: float, z: float) -> np.ndarray:
    """Rotation matrix [3, 3] of a unit quaternion given as floats (w, x, y, z)."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def feet_in_base(q: np.ndarray) -> np.ndarray:
    """Foot sphere centres in the base frame [4, 3] for one joint vector q [12] (qpos order); the chain
    of :func:`stages.robot.kinematics.feet_in_base` written out for the menagerie offsets (the thigh and
    calf offsets lie on the y and z axes only)."""
    legs = q.reshape(4, 3)
    ch, sh = np.cos(legs[:, 0]), np.sin(legs[:, 0])
    ct, st = np.cos(legs[:, 1]), np.sin(legs[:, 1])
    cc, sc = np.cos(legs[:, 2]), np.sin(legs[:, 2])
    fx, fz = _FOOT[0], _FOOT[2]
    # calf frame -> thigh frame: calf offset + Ry(calf) foot
    ax = cc * fx + sc * fz + _CALF[0]
    az = -sc * fx + cc * fz + _CALF[2]
    # thigh frame -> hip frame: thigh offset + Ry(thigh) a (a has no y part; the foot's y is 0)
    bx = ct * ax + st * az
    by = _THIGH_Y + _FOOT[1] + _CALF[1]
    bz = -st * ax + ct * az
    out = np.empty((4, 3))
    out[:, 0] = _HIP[:, 0] + bx
    out[:, 1] = _HIP[:, 1] + ch * by - sh * bz
    out[:, 2] = _HIP[:, 2] + sh * by + ch * bz
    return out


def _rotvec_of_relative(w: float, x: float, y: float, z: float, qt: np.ndarray) -> np.ndarray:
    """Rotation vectors [L, 3] of conj(q) * qt[l] for a unit quaternion q = (w, x, y, z), qt [L, 4]."""
    bw, bx, by, bz = qt[:, 0], qt[:, 1], qt[:, 2], qt[:, 3]
    # conj(q) = (w, -x, -y, -z)
    rw = w * bw + x * bx + y * by + z * bz
    rx = w * bx - x * bw - y * bz + z * by
    ry = w * by + x * bz - y * bw - z * bx
    rz = w * bz - x * by + y * bx - z * bw
    sign = np.where(rw < 0, -1.0, 1.0)
    rw, v = rw * sign, np.stack([rx, ry, rz], -1) * sign[:, None]
    s = np.sqrt(np.sum(v * v, -1))
    angle = 2 * np.arctan2(s, rw)
    scale = np.where(s > 1e-9, angle / np.where(s > 1e-9, s, 1.0), 2.0)
    return v * scale[:, None]


class Observer:
    """``observe(ref, t, qpos, qvel, torque, prev_feet, prev_linvel_body, last_action)`` ->
    (policy obs [D] float32, :class:`RobotState`, tracking errors), the values of
    :func:`stages.policy.runner.observe` for one state. The rotation of the state is kept as
    ``last_rotation`` (the runner reuses it)."""

    def __init__(self, *, dt: float, contact_height: float, lookahead: int, xy_err_clip: float,
                 xy_err_gain: float = 1.0):
        self.dt = float(dt)
        self.contact_z = float(constants.FOOT_RADIUS + contact_height)
        self.lookahead = int(lookahead)
        self.xy_err_clip = float(xy_err_clip)
        self.xy_err_gain = float(xy_err_gain)
        self._ref_id: int | None = None
        self.last_rotation = np.eye(3)

    def _prepare(self, ref: Reference) -> None:
        """Per reference: each step's lookahead window of the reference-only observation parts."""
        n = int(ref.length)
        T = np.asarray(ref.base_pos).shape[0]
        idx = np.clip(np.arange(n)[:, None] + 1 + np.arange(self.lookahead)[None, :], 0, n - 1)  # [n, L]
        f = lambda a: np.asarray(a, np.float64)[:T]  # noqa: E731
        self._win_pos = f(ref.base_pos)[idx]  # [n, L, 3]
        self._win_quat = f(ref.base_quat)[idx]  # [n, L, 4]
        self._win_static = (f(ref.base_angvel)[idx].reshape(n, -1), f(ref.base_pos)[idx][:, :, 2],
                            f(ref.contact)[idx].reshape(n, -1), f(ref.feet_base)[idx].reshape(n, -1))
        self._ref_pos, self._ref_quat = f(ref.base_pos), f(ref.base_quat)
        self._ref_feet_base, self._ref_contact = f(ref.feet_base), f(ref.contact)
        self._n = n
        self._ref_id = id(ref)
        self._ref = ref  # keeps id(ref) unique while prepared

    def __call__(self, ref: Reference, t: int, qpos: np.ndarray, qvel: np.ndarray, torque: np.ndarray,
                 prev_feet: np.ndarray, prev_linvel_body: np.ndarray, last_action: np.ndarray) -> tuple:
        if self._ref_id != id(ref):
            self._prepare(ref)
        qpos = np.asarray(qpos, np.float64)
        qvel = np.asarray(qvel, np.float64)
        w, x, y, z = (float(v) for v in qpos[3:7])
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        quat = np.array([w, x, y, z])
        R = rotation(w, x, y, z)
        self.last_rotation = R
        pos, q = qpos[0:3], qpos[7:19]
        fb = feet_in_base(q)
        feet = pos + fb @ R.T
        linvel_body = R.T @ qvel[0:3]
        robot = RobotState(
            base_pos=pos, base_quat=quat, base_linvel=qvel[0:3], base_angvel=qvel[3:6], joint_pos=q,
            joint_vel=qvel[6:18], torque=np.asarray(torque), feet_pos=feet, feet_vel=(feet - prev_feet) / self.dt,
            contact=(feet[:, 2] < self.contact_z).astype(np.float32),
            base_linacc=(linvel_body - prev_linvel_body) / self.dt)

        # the observation (stages.policy.obs.policy_obs with zero joint offset and noise)
        k = int(min(max(t, 0), self._n - 1))
        angvel_w, z_w, contact_w, feet_w = (a[k] for a in self._win_static)
        win_pos = self._win_pos[k]
        rot_err = _rotvec_of_relative(w, x, y, z, self._win_quat[k])
        yaw = math.atan2(R[1, 0], R[0, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = win_pos[:, 0] - pos[0], win_pos[:, 1] - pos[1]
        g = self.xy_err_gain
        ex, ey = g * (c * dx + s * dy), g * (-s * dx + c * dy)
        scale = np.minimum(1.0, self.xy_err_clip / np.maximum(np.sqrt(ex * ex + ey * ey), 1e-9))
        xy = np.stack([ex * scale, ey * scale], -1)
        obs = np.concatenate([qvel[3:6], q - _DEFAULT_Q, qvel[6:18], -R[2], angvel_w, z_w, z_w - pos[2],
                              rot_err.reshape(-1), xy.reshape(-1), contact_w, feet_w,
                              np.asarray(last_action, np.float64)]).astype(np.float32)

        # tracking errors (stages.policy.rewards.tracking_errors) against reference step k
        rq = self._ref_quat[k]
        dw = w * rq[0] + x * rq[1] + y * rq[2] + z * rq[3]
        dv = np.array([w * rq[1] - x * rq[0] - y * rq[3] + z * rq[2], w * rq[2] + x * rq[3] - y * rq[0] - z * rq[1],
                       w * rq[3] - x * rq[2] + y * rq[1] - z * rq[0]])
        rp = self._ref_pos[k]
        errors = {
            "base_xy": math.hypot(pos[0] - rp[0], pos[1] - rp[1]),
            "base_z": abs(pos[2] - rp[2]),
            "base_angle": 2.0 * math.atan2(float(np.sqrt(dv @ dv)), abs(dw)),
            "feet": float(np.mean(np.sqrt(np.sum((fb - self._ref_feet_base[k]) ** 2, -1)))),
            "contact_match": float(np.mean(robot.contact == self._ref_contact[k])),
        }
        return obs, robot, errors
