"""Robot state and observations (Table A.4), one implementation for the MJX env and the CPU runner.

Everything here is pure and array-namespace generic (``xp_of``): the env calls it with JAX arrays
inside its jitted step, the CPU MuJoCo runner with numpy arrays (no JAX dispatch per control step).

Policy observation ``state`` (Table A.4a), 120 values for lookahead 3, in this order:
  base angular velocity, body frame (3, noisy) | joint angles - default pose (12, noisy) |
  joint velocities (12, noisy) | gravity in the body frame (3, noisy) |
  for the reference steps t+1..t+L, grouped by quantity [L, d] flattened: target body angular
  velocity (3L), target base height (L), height error target - current (L), rotation error vector
  from the current to the target base orientation, current body frame (3L), xy position error
  target - current in the current yaw frame, clipped to length ``xy_err_clip`` (2L), target contact
  (4L), target feet in the (target) base frame (12L) | last action (12).
Critic observation ``privileged_state`` (Table A.4b) = ``state`` followed by 72 values: clean angular
velocity (3), joint angles - default (12), joint velocities (12), gravity (3); base linear velocity
(3) and linear acceleration (3), body frame; joint torques (12); world feet velocities (12); feet
contact (4); push force on the base (3); push phase min(steps since last push / wait, 1) (1); feet air
time (4, s).
"""

from __future__ import annotations

from typing import Any

from flax import struct

from stages.policy.reference import Reference
from stages.robot import constants
from stages.robot.kinematics import feet_world
from stages.robot.rotations import quat_to_matrix, rotation_error_vector, xp_of

PROPRIO_DIM = 30
PRIVILEGED_EXTRA_DIM = 72
REF_STEP_DIM = 3 + 1 + 1 + 3 + 2 + 4 + 12


def policy_obs_dim(lookahead: int) -> int:
    return PROPRIO_DIM + REF_STEP_DIM * lookahead + constants.NUM_JOINTS


def privileged_obs_dim(lookahead: int) -> int:
    return policy_obs_dim(lookahead) + PRIVILEGED_EXTRA_DIM


@struct.dataclass
class RobotState:
    """What the env and the runner know about the robot after a control step (world frame unless noted).

    base_pos [3] m; base_quat [4] (w,x,y,z); base_linvel [3] m/s world; base_angvel [3] rad/s body;
    joint_pos [12] rad (true angles, qpos order); joint_vel [12] rad/s; torque [12] N m (joint order);
    feet_pos [4,3] m world; feet_vel [4,3] m/s world; contact [4] 0/1; base_linacc [3] m/s^2 body.
    """

    base_pos: Any
    base_quat: Any
    base_linvel: Any
    base_angvel: Any
    joint_pos: Any
    joint_vel: Any
    torque: Any
    feet_pos: Any
    feet_vel: Any
    contact: Any
    base_linacc: Any

    @property
    def rotation(self) -> Any:
        return quat_to_matrix(self.base_quat)


def robot_state(
    qpos: Any, qvel: Any, torque: Any, prev_feet: Any, prev_linvel_body: Any, *, dt: float, contact_height: float
) -> RobotState:
    """Build :class:`RobotState` from MuJoCo qpos [19] / qvel [18] (free joint: world linear, body angular
    velocity), joint torques [12], the previous control step's feet [4,3] and body linear velocity [3]."""
    xp = xp_of(qpos, qvel, torque, prev_feet, prev_linvel_body)
    pos, quat = qpos[0:3], qpos[3:7]
    quat = quat / xp.linalg.norm(quat)
    q = qpos[7:19]
    R = quat_to_matrix(quat)
    feet = feet_world(pos, quat, q)
    linvel_body = R.T @ qvel[0:3]
    return RobotState(
        base_pos=pos,
        base_quat=quat,
        base_linvel=qvel[0:3],
        base_angvel=qvel[3:6],
        joint_pos=q,
        joint_vel=qvel[6:18],
        torque=torque,
        feet_pos=feet,
        feet_vel=(feet - prev_feet) / dt,
        contact=(feet[:, 2] < constants.FOOT_RADIUS + contact_height).astype(qpos.dtype),
        base_linacc=(linvel_body - prev_linvel_body) / dt,
    )


def gravity_body(quat: Any) -> Any:
    """The unit gravity direction (0, 0, -1) in the body frame [3]."""
    return -quat_to_matrix(quat)[2]


def proprio(robot: RobotState, joint_offset: Any) -> Any:
    """Clean proprioception [30]; ``joint_offset`` [12] is the encoder zero offset (0 without randomisation)."""
    xp = xp_of(robot.base_angvel, joint_offset)
    return xp.concatenate([
        robot.base_angvel,
        robot.joint_pos + joint_offset - xp.asarray(constants.DEFAULT_JOINT_POS),
        robot.joint_vel,
        gravity_body(robot.base_quat),
    ])


def yaw_frame_xy(R: Any, v_xy: Any) -> Any:
    """Rotate a world xy vector [..., 2] into the yaw frame of the rotation matrix R [3, 3]."""
    xp = xp_of(R, v_xy)
    yaw = xp.arctan2(R[1, 0], R[0, 0])
    c, s = xp.cos(yaw), xp.sin(yaw)
    return xp.stack([c * v_xy[..., 0] + s * v_xy[..., 1], -s * v_xy[..., 0] + c * v_xy[..., 1]], -1)


def reference_command(robot: RobotState, win: Reference, xy_err_clip: float, xy_err_gain: float = 1.0) -> Any:
    """The reference command part of the policy observation for a window [L, ...] of reference steps.
    ``xy_err_gain`` scales the xy position error before the clip (1 in training; the execute key
    ``tracking.xy_err_gain`` raises it to make the policy correct base drift harder)."""
    xp = xp_of(robot.base_pos, win.base_pos)
    L = win.base_pos.shape[0]
    R = robot.rotation
    z_err = win.base_pos[:, 2] - robot.base_pos[2]
    rot_err = rotation_error_vector(xp.broadcast_to(robot.base_quat, (L, 4)), win.base_quat)
    xy = xy_err_gain * yaw_frame_xy(R, win.base_pos[:, :2] - robot.base_pos[:2])
    norm = xp.linalg.norm(xy, axis=-1, keepdims=True)
    xy = xy * xp.minimum(1.0, xy_err_clip / xp.maximum(norm, 1e-9))
    return xp.concatenate([
        win.base_angvel.reshape(-1),
        win.base_pos[:, 2],
        z_err,
        rot_err.reshape(-1),
        xy.reshape(-1),
        win.contact.reshape(-1),
        win.feet_base.reshape(-1),
    ])


def policy_obs(robot: RobotState, win: Reference, last_action: Any, joint_offset: Any, noise: Any,
               xy_err_clip: float, xy_err_gain: float = 1.0) -> Any:
    """The policy observation ``state`` [120]; ``noise`` [30] is added to the proprioception."""
    xp = xp_of(robot.base_pos, last_action, noise)
    return xp.concatenate([proprio(robot, joint_offset) + noise, reference_command(robot, win, xy_err_clip, xy_err_gain),
                            last_action])


def privileged_extra(robot: RobotState, joint_offset: Any, push_force: Any, push_phase: Any, air_time: Any) -> Any:
    """The critic-only part [72] of ``privileged_state``."""
    xp = xp_of(robot.base_pos, push_force)
    R = robot.rotation
    return xp.concatenate([
        proprio(robot, joint_offset),
        R.T @ robot.base_linvel,
        robot.base_linacc,
        robot.torque,
        robot.feet_vel.reshape(-1),
        robot.contact,
        push_force,
        xp.reshape(push_phase, (1,)),
        air_time,
    ])
