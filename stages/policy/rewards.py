"""Reward terms of the tracking policy (thesis Eqs. 28-30), each a small named function.

Every term maps :class:`RewardInputs` and the ``rewards`` config section to a scalar; the env sums
``weight * term`` with the weights of Table A.8 (``config["rewards"]["weights"]``) and logs each weighted
term as the metric ``reward/<name>``. Imitation terms (Eq. 28) compare the robot with the current
reference step; regularisation terms (Eqs. 29-30) shape the motion.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from flax import struct

from stages.policy.obs import RobotState
from stages.policy.reference import Reference
from stages.robot import constants
from stages.robot.rotations import quat_conj, quat_mul, xp_of


@struct.dataclass
class RewardInputs:
    """robot: state after the step; ref: the reference step it should match; action / last_action [12]
    (policy outputs in [-1, 1]); prev_torque [12] N m; joint_acc [12] rad/s^2; fail: 1.0 if the episode
    ends by falling (not by running out of reference)."""

    robot: RobotState
    ref: Reference
    action: Any
    last_action: Any
    prev_torque: Any
    joint_acc: Any
    fail: Any


def quat_angle(q1: Any, q2: Any) -> Any:
    """Angle (rad, [0, pi]) of the rotation between two unit quaternions."""
    xp = xp_of(q1, q2)
    d = quat_mul(quat_conj(q1), q2)
    return 2.0 * xp.arctan2(xp.linalg.norm(d[..., 1:], axis=-1), xp.abs(d[..., 0]))


def feet_in_own_base(robot: RobotState) -> Any:
    """Robot feet in its own base frame [4, 3]."""
    return (robot.feet_pos - robot.base_pos) @ robot.rotation


# --- Eq. 28: imitation ------------------------------------------------------------------------


def track_base_pos_xy(x: RewardInputs, p: dict) -> Any:
    e = x.robot.base_pos[:2] - x.ref.base_pos[:2]
    return jnp.exp(-p["sharpness"]["base_pos_xy"] * jnp.sum(e**2))


def track_base_pos_z(x: RewardInputs, p: dict) -> Any:
    return jnp.exp(-p["sharpness"]["base_pos_z"] * (x.robot.base_pos[2] - x.ref.base_pos[2]) ** 2)


def track_base_linvel(x: RewardInputs, p: dict) -> Any:
    return jnp.exp(-p["sharpness"]["base_linvel"] * jnp.sum((x.robot.base_linvel - x.ref.base_linvel) ** 2))


def track_base_rot(x: RewardInputs, p: dict) -> Any:
    return jnp.exp(-p["sharpness"]["base_rot"] * quat_angle(x.robot.base_quat, x.ref.base_quat) ** 2)


def track_base_angvel(x: RewardInputs, p: dict) -> Any:
    return jnp.exp(-p["sharpness"]["base_angvel"] * (x.robot.base_angvel[2] - x.ref.base_angvel[2]) ** 2)


def track_feet_pos(x: RewardInputs, p: dict) -> Any:
    return jnp.exp(-p["sharpness"]["feet_pos"] * jnp.sum((feet_in_own_base(x.robot) - x.ref.feet_base) ** 2))


def track_feet_contact(x: RewardInputs, p: dict) -> Any:
    return -jnp.sum(jnp.abs(x.robot.contact - x.ref.contact))


# --- Eq. 29: joints -----------------------------------------------------------------------------


def q_limit(x: RewardInputs, p: dict) -> Any:
    q, m = x.robot.joint_pos, p["q_limit_margin"]
    return jnp.sum(jnp.minimum(q - m * jnp.asarray(constants.JOINT_LOWER), 0.0) - jnp.maximum(q - m * jnp.asarray(constants.JOINT_UPPER), 0.0))


def q_default(x: RewardInputs, p: dict) -> Any:
    w = jnp.asarray([1.0, 1.0, p["calf_default_weight"]] * 4)
    return jnp.exp(-jnp.sum(w * (x.robot.joint_pos - jnp.asarray(constants.DEFAULT_JOINT_POS)) ** 2))


def q_vel(x: RewardInputs, p: dict) -> Any:
    lim = p["q_vel_margin"] * jnp.asarray(constants.VELOCITY_LIMITS)
    return -jnp.sum(jnp.maximum(jnp.abs(x.robot.joint_vel) - lim, 0.0))


def q_acc(x: RewardInputs, p: dict) -> Any:
    return -jnp.linalg.norm(x.joint_acc) / constants.NUM_JOINTS


# --- Eq. 30: effort, smoothness, base ---------------------------------------------------------


def torque(x: RewardInputs, p: dict) -> Any:
    return -jnp.linalg.norm(x.robot.torque) - jnp.sum(jnp.abs(x.robot.torque))


def action_rate(x: RewardInputs, p: dict) -> Any:
    return -jnp.linalg.norm(x.action - x.last_action)


def energy(x: RewardInputs, p: dict) -> Any:
    return -jnp.sum(jnp.abs(x.robot.joint_vel) * jnp.abs(x.prev_torque))


def feet_slip(x: RewardInputs, p: dict) -> Any:
    return -jnp.sum(jnp.sum(x.robot.feet_vel**2, axis=-1) * x.robot.contact)


def base_angvel(x: RewardInputs, p: dict) -> Any:
    return -jnp.sum(x.robot.base_angvel**2)


def base_rot(x: RewardInputs, p: dict) -> Any:
    up = x.robot.rotation[:, 2]
    return -jnp.sum(up[:2] ** 2)


def terminate(x: RewardInputs, p: dict) -> Any:
    return -x.fail


def survival(x: RewardInputs, p: dict) -> Any:
    return 1.0 - x.fail


TERMS = {
    f.__name__: f
    for f in (
        track_base_pos_xy, track_base_pos_z, track_base_linvel, track_base_rot, track_base_angvel,
        track_feet_pos, track_feet_contact, q_limit, q_default, q_vel, q_acc, torque, action_rate,
        energy, feet_slip, base_angvel, base_rot, terminate, survival,
    )
}


def compute(x: RewardInputs, params: dict) -> tuple[Any, dict[str, Any]]:
    """Total reward and the weighted terms {name: value}; terms with weight 0 are skipped."""
    weights = params["weights"]
    terms = {name: weights[name] * fn(x, params) for name, fn in TERMS.items() if weights.get(name, 0.0) != 0.0}
    total = sum(terms.values()) if terms else jnp.zeros(())
    return total, terms


def tracking_errors(robot: RobotState, ref: Reference) -> dict[str, Any]:
    """Unweighted tracking errors of one step: base xy (m), base z (m), base angle (rad), mean foot
    position error in the base frame (m), fraction of feet whose contact matches. JAX or numpy inputs."""
    xp = xp_of(robot.base_pos, ref.base_pos)
    return {
        "base_xy": xp.linalg.norm(robot.base_pos[:2] - ref.base_pos[:2]),
        "base_z": xp.abs(robot.base_pos[2] - ref.base_pos[2]),
        "base_angle": quat_angle(robot.base_quat, ref.base_quat),
        "feet": xp.mean(xp.linalg.norm(feet_in_own_base(robot) - ref.feet_base, axis=-1)),
        "contact_match": xp.mean((robot.contact == ref.contact).astype(xp.float32)),
    }
