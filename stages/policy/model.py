"""The Go2 models the policy is trained and run on, built from menagerie with ``mujoco.MjSpec``.

``training_model(env_cfg)``: menagerie ``scene_mjx`` (position servos) for MJX, with the PD gains of
Table A.7 (kp 45, kd 0.5) written into the actuators, physics step ``sim_dt``, actuator ctrl ranges set
to their joint's range (menagerie ``go2_mjx.xml`` gives FL/RR thigh the other side's range), force
ranges set to the Go2 torque limits, joint friction loss ``joint_frictionloss`` and, with
``collisions="floor"``, robot geoms that touch only the floor (no self-collision).

``runner_model(entry, env_cfg)``: a model for CPU MuJoCo sim-to-sim: ``scene`` (menagerie ``go2.xml``:
torque motors, elliptic cones, default solver, all collisions, joint friction loss 0.2; the runner
closes the PD loop itself at every physics step) or ``scene_mjx`` (the training model).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from stages.robot import constants
from stages.robot.model import load_mj_spec

FLOOR = "floor"
#: contype/conaffinity bits: the floor collides with everything, robot geoms only with the floor.
_ROBOT_BIT, _FLOOR_BITS = 2, 3


def _set_floor_only(spec: Any) -> None:
    for g in spec.geoms:
        if g.name == FLOOR:
            g.contype, g.conaffinity = 1, _FLOOR_BITS
        elif g.contype or g.conaffinity:
            g.contype, g.conaffinity = _ROBOT_BIT, 0


def _set_hinge_frictionloss(spec: Any, value: float) -> None:
    for j in spec.joints:
        if j.type == mujoco.mjtJoint.mjJNT_HINGE:
            j.frictionloss = value


def training_model(env_cfg: dict[str, Any], entry: str = "scene_mjx") -> mujoco.MjModel:
    """The MJX training model (position actuators, gains kp/kd, see module docstring)."""
    spec = load_mj_spec(entry)
    if env_cfg["collisions"] == "floor":
        _set_floor_only(spec)
    _set_hinge_frictionloss(spec, float(env_cfg["joint_frictionloss"]))
    m = spec.compile()
    m.opt.timestep = float(env_cfg["sim_dt"])
    kp, kd = float(env_cfg["kp"]), float(env_cfg["kd"])
    for a in range(m.nu):
        j = int(constants.ACTUATOR_TO_JOINT[a])
        m.actuator_gainprm[a, :] = 0.0
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, :] = 0.0
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -kd
        m.actuator_ctrlrange[a] = (constants.JOINT_LOWER[j], constants.JOINT_UPPER[j])
        m.actuator_forcerange[a] = (-constants.TORQUE_LIMITS[j], constants.TORQUE_LIMITS[j])
        m.actuator_forcelimited[a] = 1
        m.actuator_ctrllimited[a] = 1
    check_actuator_order(m)
    return m


def runner_model(entry: str, env_cfg: dict[str, Any]) -> mujoco.MjModel:
    """A CPU MuJoCo model for the runner: ``scene`` (torque motors) or ``scene_mjx`` (training model)."""
    if entry == "scene_mjx":
        return training_model(env_cfg, "scene_mjx")
    if entry != "scene":
        raise ValueError(f"runner model must be 'scene' or 'scene_mjx', got {entry!r}")
    spec = load_mj_spec("scene")
    m = spec.compile()
    m.opt.timestep = float(env_cfg["sim_dt"])
    check_actuator_order(m)
    return m


def check_actuator_order(m: mujoco.MjModel) -> None:
    """Assert that actuator a drives joint ``ACTUATOR_TO_JOINT[a]`` (qpos order) of ``m``."""
    for a in range(m.nu):
        jname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[a, 0]))
        want = constants.JOINT_NAMES[int(constants.ACTUATOR_TO_JOINT[a])]
        if jname != want:
            raise RuntimeError(f"actuator {a} drives {jname}, expected {want}; the Go2 model changed")


def is_position_actuated(m: mujoco.MjModel) -> bool:
    """True for servo actuators (affine bias, MJX model), False for torque motors (``go2.xml``)."""
    return bool(np.all(m.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE))


def body_id(m: mujoco.MjModel, name: str) -> int:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    if i < 0:
        raise RuntimeError(f"the model has no body {name!r}")
    return int(i)


def geom_ids(m: mujoco.MjModel, names: tuple[str, ...]) -> np.ndarray:
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    if min(ids) < 0:
        raise RuntimeError(f"the model lacks some of the geoms {names}")
    return np.asarray(ids, dtype=np.int32)
