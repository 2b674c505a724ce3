"""Track references with a trained policy in CPU MuJoCo (sim-to-sim), at the policy's 50 Hz.

The observation is built by the same functions as in the MJX env (:mod:`stages.policy.obs`, array-namespace
generic), here called with numpy arrays, and the policy MLP runs in numpy too: a control step makes no
JAX dispatch. Typical use (and what ``execute`` needs for MPC)::

    runner = Runner(load_policy("artifacts/policy.h5"))        # menagerie scene.xml, torque motors
    runner.reset(reference)                                    # robot at reference step 0
    while not (info := runner.step()).done: ...                # one 50 Hz step per call
    runner.set_reference(new_reference, start_index=k)         # swap plans mid-run; robot state kept

Physics: ``model="scene"`` (default) is menagerie ``go2.xml`` with torque motors, its own contact and
solver settings and joint friction 0.2; the runner closes the PD loop (kp, kd of the policy config) at
every physics step of ``sim_dt``, clipping to the torque limits. ``model="scene_mjx"`` runs the training
model itself (position servos). Any ``mujoco.MjModel`` of the Go2 (for example with obstacles added with
MjSpec) can be passed as ``mj_model``; its actuators must be the Go2's (motors or servos).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco
import numpy as np

from stages.policy.fast_obs import Observer, rotation
from stages.policy.model import body_id, is_position_actuated, runner_model
from stages.policy.obs import policy_obs, robot_state
from stages.policy.reference import Reference
from stages.policy.rewards import tracking_errors
from stages.robot import constants
from stages.robot.kinematics import feet_world_from_qpos


@dataclasses.dataclass
class StepInfo:
    """One control step: ref_t (reference step the robot is compared with), time (s), robot base_pos [3],
    base_quat [4], base_rpy [3], feet_pos [4,3], contact [4], action [12], push_force [3] N, errors
    (base_xy m, base_z m, base_angle rad, feet m in the base frame, contact_match), fell, ref_end, done."""

    ref_t: int
    time: float
    base_pos: np.ndarray
    base_quat: np.ndarray
    base_rpy: np.ndarray
    feet_pos: np.ndarray
    contact: np.ndarray
    action: np.ndarray
    push_force: np.ndarray
    errors: dict[str, float]
    fell: bool
    ref_end: bool

    @property
    def done(self) -> bool:
        return self.fell or self.ref_end


def _rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw of one rotation matrix (stages.robot.rotations.matrix_to_rpy for a single matrix)."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)), np.arctan2(R[1, 0], R[0, 0])])


def _fields(ref: Reference) -> list:
    return [getattr(ref, f.name) for f in dataclasses.fields(ref)]


def window(ref: Reference, t: int, n: int) -> Reference:
    """Steps t+1 .. t+n of a single reference (each clipped to its last step): fields [n, ...] (numpy)."""
    idx = np.clip(t + 1 + np.arange(n), 0, int(ref.length) - 1)
    return Reference(*(np.asarray(x)[idx] if np.ndim(x) > 0 else x for x in _fields(ref)))


def step_at(ref: Reference, t: int) -> Reference:
    """Step t of a single reference (clipped): fields without the T axis (numpy)."""
    k = int(np.clip(t, 0, int(ref.length) - 1))
    return Reference(*(np.asarray(x)[k] if np.ndim(x) > 0 else x for x in _fields(ref)))


def observe(ref: Reference, t: int, qpos: np.ndarray, qvel: np.ndarray, torque: np.ndarray, prev_feet: np.ndarray,
            prev_linvel_body: np.ndarray, last_action: np.ndarray, *, dt: float, contact_height: float, lookahead: int,
            xy_err_clip: float, xy_err_gain: float = 1.0) -> tuple:
    """(policy obs [D], RobotState, errors) from the MuJoCo state, in numpy; the maths of the MJX env."""
    robot = robot_state(qpos, qvel, torque, prev_feet, prev_linvel_body, dt=dt, contact_height=contact_height)
    obs = policy_obs(robot, window(ref, t, lookahead), last_action, np.zeros(12), np.zeros(30), xy_err_clip,
                     xy_err_gain)
    return obs, robot, tracking_errors(robot, step_at(ref, t))


class Runner:
    """See the module docstring. ``pushes``: apply the training pushes (Table A.7) from a numpy
    Generator seeded with ``seed``. ``xy_err_gain`` scales the base xy position error the policy
    observes (1: as in training; see :func:`stages.policy.obs.reference_command`)."""

    def __init__(self, policy: Any, *, model: str = "scene", mj_model: Any = None, pushes: bool = False, seed: int = 0,
                 xy_err_gain: float = 1.0):
        self.policy = policy
        self.cfg = policy.config["env"]
        self.model = mj_model if mj_model is not None else runner_model(model, self.cfg)
        self.model.opt.timestep = float(self.cfg["sim_dt"])
        self.data = mujoco.MjData(self.model)
        self._position = is_position_actuated(self.model)
        self._n_sub = int(round(self.cfg["ctrl_dt"] / self.cfg["sim_dt"]))
        self._dt = float(self.cfg["ctrl_dt"])
        self._base = body_id(self.model, constants.BASE_BODY)
        self._kp, self._kd = float(self.cfg["kp"]), float(self.cfg["kd"])
        self._pushes = pushes
        self._rng = np.random.default_rng(seed)
        obs_kw = dict(dt=self._dt, contact_height=float(self.cfg["contact_height"]),
                      lookahead=int(self.cfg["lookahead"]), xy_err_clip=float(self.cfg["xy_err_clip"]),
                      xy_err_gain=float(xy_err_gain))
        # one state per call: the few-numpy-calls twin of observe() (tests/test_policy_runner.py compares them)
        self._observe = Observer(**obs_kw)
        self._mj = mujoco
        self.reference: Reference | None = None
        self.ref_t = 0
        self.steps = 0
        self._next = None  # (obs, robot) after the last step: the next step's observation (same state and reference)
        # called with the MjData before every physics step (execute: moves the scene's mocap obstacles)
        self.before_substep: Any = None

    # --- state -------------------------------------------------------------------------------------

    def reset(self, reference: Reference, start_index: int = 0, qpos: np.ndarray | None = None,
              qvel: np.ndarray | None = None) -> StepInfo:
        """Put the robot at reference step ``start_index`` (or at ``qpos``/``qvel``) and follow ``reference``."""
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        k = int(np.clip(start_index, 0, int(reference.length) - 1))
        if qpos is None:
            qpos = np.concatenate([reference.base_pos[k], reference.base_quat[k], reference.joint_pos[k]])
            qvel = np.concatenate([reference.base_linvel[k], reference.base_angvel[k], reference.joint_vel[k]])
        self.data.qpos[:] = qpos
        self.data.qvel[:] = np.zeros(constants.NV) if qvel is None else qvel
        mj.mj_forward(self.model, self.data)
        self.set_reference(reference, k)
        self.steps = 0
        self._last_action = np.zeros(12, dtype=np.float32)
        self._targets = np.asarray(self.data.qpos[7:19]).copy()
        self._prev_feet = feet_world_from_qpos(np.asarray(self.data.qpos))
        R = self._rot()
        self._prev_linvel_body = R.T @ self.data.qvel[0:3]
        self._push_reset()
        return self._info(*self._obs(), np.zeros(12), np.zeros(3))

    def set_reference(self, reference: Reference, start_index: int = 0) -> None:
        """Follow ``reference`` from its step ``start_index`` on; the robot state is kept (MPC replans)."""
        self.reference = Reference(*(x if np.ndim(x) == 0 else np.asarray(x, np.float32)
                                     for x in _fields(reference)))
        self.ref_t = int(np.clip(start_index, 0, int(reference.length) - 1))
        self._next = None

    def _rot(self) -> np.ndarray:
        w, x, y, z = (float(v) for v in self.data.qpos[3:7])
        n = np.sqrt(w * w + x * x + y * y + z * z)
        return rotation(w / n, x / n, y / n, z / n)

    def _obs(self) -> tuple:
        return self._observe(self.reference, self.ref_t, np.asarray(self.data.qpos, np.float32),
                             np.asarray(self.data.qvel, np.float32), np.asarray(self.data.qfrc_actuator[6:], np.float32),
                             np.asarray(self._prev_feet, np.float32), np.asarray(self._prev_linvel_body, np.float32),
                             self._last_action)

    # --- pushes (Table A.7), numpy twin of the env's ------------------------------------------------

    def _push_reset(self) -> None:
        p = self.cfg["push"]
        self._push_t = 0
        self._push_wait = max(int(round(self._rng.uniform(*p["wait"]) / self._dt)), 1)
        self._push_len = max(int(round(self._rng.uniform(*p["duration"]) / self._dt)), 1)
        self._push_vmax = self._rng.uniform(*p["velocity"]) if self._pushes else 0.0
        self._push_dir = self._new_dir()

    def _new_dir(self) -> np.ndarray:
        a = self._rng.uniform(0.0, 2 * np.pi)
        return np.array([np.cos(a), np.sin(a)])

    def _push_force(self) -> np.ndarray:
        k = self._push_t - self._push_wait
        if not (0 <= k < self._push_len) or self._push_vmax == 0.0:
            return np.zeros(3)
        fmax = 0.5 * self.model.body_mass[self._base] * self._push_vmax / (self._push_len * self._dt)
        mag = fmax * np.sin(np.pi * (k + 0.5) / self._push_len)
        return np.array([*(self._push_dir * mag), 0.0])

    # --- stepping -----------------------------------------------------------------------------------

    def step(self) -> StepInfo:
        """Observe, act, simulate one control step, advance the reference by one step."""
        if self.reference is None:
            raise RuntimeError("call reset(reference) before step()")
        obs, robot = self._next if self._next is not None else self._obs()[:2]
        action = self.policy.act(obs)
        targets = np.clip(constants.DEFAULT_JOINT_POS + self.cfg["action_scale"] * action, constants.JOINT_LOWER, constants.JOINT_UPPER)
        force = self._push_force()
        self.data.xfrc_applied[self._base, :3] = force
        self._prev_feet = np.asarray(robot.feet_pos)
        self._prev_linvel_body = self._rot().T @ self.data.qvel[0:3]
        act = constants.ACTUATOR_TO_JOINT
        hook = self.before_substep
        for _ in range(self._n_sub):
            if hook is not None:
                hook(self.data)
            if self._position:
                self.data.ctrl[:] = targets[act]
            else:
                q, qd = self.data.qpos[7:19], self.data.qvel[6:18]
                tau = np.clip(self._kp * (targets - q) - self._kd * qd, -constants.TORQUE_LIMITS, constants.TORQUE_LIMITS)
                self.data.ctrl[:] = tau[act]
            self._mj.mj_step(self.model, self.data)
        self._last_action = np.asarray(action, dtype=np.float32)
        self.steps += 1
        self.ref_t = min(self.ref_t + 1, int(self.reference.length) - 1)
        self._push_t += 1
        if self._push_t >= self._push_wait + self._push_len:
            self._push_t, self._push_dir = 0, self._new_dir()
        obs, robot, errors = self._obs()
        self._next = (obs, robot)
        return self._info(None, robot, errors, action, force)

    def _info(self, _obs: Any, robot: Any, errors: dict, action: np.ndarray, force: np.ndarray) -> StepInfo:
        qpos = np.asarray(self.data.qpos)
        R = self._rot()
        finite = bool(np.all(np.isfinite(qpos)))
        fell = (not finite) or qpos[2] < self.cfg["termination_height"] or R[2, 2] < 0.0
        return StepInfo(
            ref_t=self.ref_t, time=self.steps * self._dt, base_pos=qpos[0:3].copy(), base_quat=qpos[3:7].copy(),
            base_rpy=_rpy(R), feet_pos=np.asarray(robot.feet_pos), contact=np.asarray(robot.contact),
            action=np.asarray(action), push_force=np.asarray(force), errors={k: float(v) for k, v in errors.items()},
            fell=bool(fell), ref_end=self.ref_t >= int(self.reference.length) - 1,
        )
