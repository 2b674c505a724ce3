"""The MJX reference-tracking environment for the Go2 (thesis 3.3), a Brax ``Env``.

Each episode samples one reference from the bank (``reference.load_bank``), starts the robot at a
reference step with initial-state noise (Table A.7) and, every 50 Hz control step: applies the joint
targets ``q_default + action_scale * a`` (or, with probability ``action_delay_prob``, the previous
action's targets) through the PD servos for ``ctrl_dt / sim_dt`` MJX steps, applies the half-sine push
force to the base, advances the reference by one step (with random time jumps), computes the rewards of
Eqs. 28-30 and the observations of Table A.4. It ends on a fall (base below ``termination_height`` or
upside down, or a NaN) or at the end of the reference (a truncation, not a failure).

``state.info`` per environment: rng, ref_id, ref_t (reference step the robot is compared with),
last_action [12], prev_torque [12], prev_qvel [18], prev_feet [4,3], prev_linvel_body [3],
feet_air [4] s, push_t / push_wait / push_len (control steps), push_vmax (m/s), push_dir [2],
push_force [3] N, jump_left (steps to the next reference jump), fail (1.0 on a fall).
``state.metrics``: ``reward/<term>`` (weighted) and tracking errors ``err/<name>_per_step``.
Use :func:`stages.policy.wrappers.wrap_for_training` (full resets) to train it with Brax PPO.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from stages.policy.compat import import_mjx

mjx = import_mjx()  # before brax, which imports mjx  # noqa: E402
from brax.envs.base import Env, State  # noqa: E402

from stages.policy import rewards  # noqa: E402
from stages.policy.model import body_id, training_model  # noqa: E402
from stages.policy.obs import policy_obs, policy_obs_dim, privileged_extra, privileged_obs_dim, robot_state  # noqa: E402
from stages.policy.randomize import joint_offset  # noqa: E402
from stages.policy.reference import Reference, step_at, window  # noqa: E402
from stages.robot import constants  # noqa: E402
from stages.robot.kinematics import feet_world_from_qpos  # noqa: E402
from stages.robot.rotations import quat_mul, quat_to_matrix  # noqa: E402

ERROR_METRICS = ("base_xy", "base_z", "base_angle", "feet", "contact_match")


def put_model(mj_model: Any) -> Any:
    try:
        return mjx.put_model(mj_model, impl="jax")
    except TypeError:  # older mjx without impl
        return mjx.put_model(mj_model)


def make_data(mj_model: Any) -> Any:
    try:
        return mjx.make_data(mj_model, impl="jax")
    except TypeError:
        return mjx.make_data(mj_model)


def metric_names(config: dict[str, Any]) -> list[str]:
    w = config["rewards"]["weights"]
    return [f"reward/{k}" for k in rewards.TERMS if w.get(k, 0.0) != 0.0] + [f"err/{k}_per_step" for k in ERROR_METRICS]


def _yaw_quat(yaw: Any) -> Any:
    return jnp.stack([jnp.cos(yaw / 2), jnp.zeros_like(yaw), jnp.zeros_like(yaw), jnp.sin(yaw / 2)])


class TrackingEnv(Env):
    """Go2 reference tracking in MJX. ``bank``: a reference bank [N, T, ...]; ``config``: the full policy
    config (see :mod:`stages.policy.config`)."""

    def __init__(self, bank: Reference, config: dict[str, Any]):
        self.config = config
        self._env = config["env"]
        self._rew = config["rewards"]
        self._mj_model = training_model(self._env)
        self.sys = put_model(self._mj_model)
        self._data0 = make_data(self._mj_model)
        self._bank = jax.tree.map(jnp.asarray, bank)
        self._dt = float(self._env["ctrl_dt"])
        self._n_sub = int(round(self._env["ctrl_dt"] / self._env["sim_dt"]))
        self._base = body_id(self._mj_model, constants.BASE_BODY)
        self._L = int(self._env["lookahead"])
        self._metric_names = metric_names(config)

    # --- Brax Env interface -------------------------------------------------------------------

    @property
    def observation_size(self) -> dict[str, int]:
        return {"state": policy_obs_dim(self._L), "privileged_state": privileged_obs_dim(self._L)}

    @property
    def action_size(self) -> int:
        return constants.NUM_JOINTS

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def mj_model(self) -> Any:
        return self._mj_model

    @property
    def dt(self) -> float:
        return self._dt

    # --- episode sampling ---------------------------------------------------------------------

    def _steps(self, key: Any, lohi: list[float], minimum: int = 1) -> Any:
        s = jax.random.uniform(key, (), minval=lohi[0], maxval=lohi[1])
        return jnp.maximum(jnp.round(s / self._dt), minimum).astype(jnp.int32)

    def _push_dir(self, key: Any) -> Any:
        a = jax.random.uniform(key, (), minval=0.0, maxval=2 * jnp.pi)
        return jnp.stack([jnp.cos(a), jnp.sin(a)])

    def _jump_wait(self, key: Any) -> Any:
        if not self._env["ref_jump"]["enabled"]:
            return jnp.asarray(np.iinfo(np.int32).max // 2, dtype=jnp.int32)
        return self._steps(key, self._env["ref_jump"]["wait"])

    def reset(self, rng: Any) -> State:
        env = self._env
        rng, k_ref, k_start, k_xy, k_yaw, k_lv, k_av, k_pw, k_pl, k_pv, k_pd, k_j = jax.random.split(rng, 12)
        bank = self._bank
        ref_id = jax.random.randint(k_ref, (), 0, bank.length.shape[0])
        length = bank.length[ref_id]
        if env["random_start"]:
            t0 = jax.random.randint(k_start, (), 0, jnp.maximum(length - env["min_episode_steps"], 1))
        else:
            t0 = jnp.zeros((), jnp.int32)
        r = step_at(bank, ref_id, t0)
        pos, quat, linvel, angvel = r.base_pos, r.base_quat, r.base_linvel, r.base_angvel
        n = env["init_noise"]
        if n["enabled"]:
            pos = pos + jnp.concatenate([jax.random.uniform(k_xy, (2,), minval=-n["pos_xy"], maxval=n["pos_xy"]), jnp.zeros(1)])
            yaw = jnp.deg2rad(jax.random.uniform(k_yaw, (), minval=-n["yaw_deg"], maxval=n["yaw_deg"]))
            quat = quat_mul(_yaw_quat(yaw), quat)
            linvel = linvel + jax.random.uniform(k_lv, (3,), minval=-n["linvel"], maxval=n["linvel"])
            angvel = angvel + jax.random.uniform(k_av, (3,), minval=-n["angvel"], maxval=n["angvel"])
        qpos = jnp.concatenate([pos, quat, r.joint_pos])
        qvel = jnp.concatenate([linvel, angvel, r.joint_vel])
        data = self._data0.replace(qpos=qpos, qvel=qvel, ctrl=r.joint_pos[jnp.asarray(constants.ACTUATOR_TO_JOINT)])
        feet = feet_world_from_qpos(qpos)
        lin_body = _body_linvel(quat, linvel)
        robot = robot_state(qpos, qvel, jnp.zeros(12), feet, lin_body, dt=self._dt, contact_height=env["contact_height"])
        p = env["push"]
        info = {
            "rng": rng,
            "ref_id": ref_id,
            "ref_t": t0,
            "last_action": jnp.zeros(12),
            "prev_torque": jnp.zeros(12),
            "prev_qvel": qvel,
            "prev_feet": feet,
            "prev_linvel_body": lin_body,
            "feet_air": jnp.zeros(4),
            "push_t": jnp.zeros((), jnp.int32),
            "push_wait": self._steps(k_pw, p["wait"]),
            "push_len": self._steps(k_pl, p["duration"]),
            "push_vmax": jax.random.uniform(k_pv, (), minval=p["velocity"][0], maxval=p["velocity"][1])
            * float(p["enabled"]),
            "push_dir": self._push_dir(k_pd),
            "push_force": jnp.zeros(3),
            "jump_left": self._jump_wait(k_j),
            "fail": jnp.zeros(()),
        }
        offset = joint_offset(self.sys)
        obs = self._obs(robot, ref_id, t0, jnp.zeros(12), offset, jnp.zeros(30), info)
        metrics = {k: jnp.zeros(()) for k in self._metric_names}
        return State(pipeline_state=data, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()), metrics=metrics, info=info)

    # --- stepping -----------------------------------------------------------------------------

    def _obs(self, robot: Any, ref_id: Any, t: Any, last_action: Any, offset: Any, noise: Any, info: dict) -> dict:
        win = window(self._bank, ref_id, t, self._L)
        state = policy_obs(robot, win, last_action, offset, noise, self._env["xy_err_clip"])
        phase = jnp.minimum(info["push_t"] / jnp.maximum(info["push_wait"], 1), 1.0)
        extra = privileged_extra(robot, offset, info["push_force"], phase, info["feet_air"])
        return {"state": state, "privileged_state": jnp.concatenate([state, extra])}

    def _noise(self, key: Any) -> Any:
        n = self._env["obs_noise"]
        if not n["enabled"]:
            return jnp.zeros(30)
        scale = jnp.concatenate([jnp.full(3, n["angvel"]), jnp.full(12, n["joint_pos"]), jnp.full(12, n["joint_vel"]),
                                 jnp.full(3, n["gravity"])])
        return scale * jax.random.uniform(key, (30,), minval=-1.0, maxval=1.0)

    def _push_force(self, info: dict) -> Any:
        k = info["push_t"] - info["push_wait"]
        active = (k >= 0) & (k < info["push_len"])
        t_push = info["push_len"] * self._dt
        fmax = 0.5 * self.sys.body_mass[self._base] * info["push_vmax"] / t_push
        mag = fmax * jnp.sin(jnp.pi * (k + 0.5) / info["push_len"]) * active
        return jnp.concatenate([info["push_dir"] * mag, jnp.zeros(1)])

    def _physics(self, data: Any, ctrl: Any, force: Any) -> Any:
        data = data.replace(ctrl=ctrl, xfrc_applied=data.xfrc_applied.at[self._base, :3].set(force))

        def body(d: Any, _: Any) -> tuple[Any, None]:
            return mjx.step(self.sys, d), None

        data, _ = jax.lax.scan(body, data, None, length=self._n_sub)
        return data

    def step(self, state: State, action: Any) -> State:
        env, info = self._env, state.info
        rng, k_delay, k_noise, k_jump, k_jwait, k_dir = jax.random.split(info["rng"], 6)
        action = jnp.clip(action, -1.0, 1.0)
        delayed = jax.random.uniform(k_delay) < env["action_delay_prob"]
        applied = jnp.where(delayed, info["last_action"], action)
        target = jnp.asarray(constants.DEFAULT_JOINT_POS) + env["action_scale"] * applied
        force = self._push_force(info)
        data = self._physics(state.pipeline_state, target[jnp.asarray(constants.ACTUATOR_TO_JOINT)], force)

        torque = data.qfrc_actuator[6:]
        robot = robot_state(data.qpos, data.qvel, torque, info["prev_feet"], info["prev_linvel_body"], dt=self._dt,
                            contact_height=env["contact_height"])
        joint_acc = (data.qvel[6:] - info["prev_qvel"][6:]) / self._dt

        # reference time: one step ahead, with random jumps (Table A.7)
        ref_id = info["ref_id"]
        length = self._bank.length[ref_id]
        t = info["ref_t"] + 1
        jump_left = info["jump_left"] - 1
        do_jump = jump_left <= 0
        jmin, jmax = (int(round(v / self._dt)) for v in env["ref_jump"]["jump"])
        t = jnp.where(do_jump, t + jax.random.randint(k_jump, (), jmin, jmax + 1), t)
        jump_left = jnp.where(do_jump, self._jump_wait(k_jwait), jump_left)
        t = jnp.clip(t, 0, length - 1)
        ref_end = t >= length - 1
        ref = step_at(self._bank, ref_id, t)

        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        fail = (robot.base_pos[2] < env["termination_height"]) | (robot.rotation[2, 2] < 0.0) | ~finite
        failf = fail.astype(jnp.float32)
        x = rewards.RewardInputs(robot=robot, ref=ref, action=action, last_action=info["last_action"],
                           prev_torque=info["prev_torque"], joint_acc=joint_acc, fail=failf)
        total, terms = rewards.compute(x, self._rew)
        errors = rewards.tracking_errors(robot, ref)

        push_t = info["push_t"] + 1
        end_push = push_t >= info["push_wait"] + info["push_len"]
        new_info = {
            "rng": rng,
            "ref_t": t,
            "last_action": action,
            "prev_torque": torque,
            "prev_qvel": data.qvel,
            "prev_feet": robot.feet_pos,
            "prev_linvel_body": _body_linvel(robot.base_quat, robot.base_linvel),
            "feet_air": jnp.where(robot.contact > 0.5, 0.0, info["feet_air"] + self._dt),
            "push_t": jnp.where(end_push, 0, push_t),
            "push_dir": jnp.where(end_push, self._push_dir(k_dir), info["push_dir"]),
            "push_force": force,
            "jump_left": jump_left,
            "fail": failf,
        }
        info = {**info, **new_info}
        obs = self._obs(robot, ref_id, t, action, joint_offset(self.sys), self._noise(k_noise), info)
        obs = jax.tree.map(lambda o: jnp.where(jnp.isfinite(o), o, 0.0), obs)
        reward = jnp.where(finite, total, -self._rew["weights"].get("terminate", 1.0))
        metrics = {f"reward/{k}": jnp.where(finite, v, 0.0) for k, v in terms.items()}
        metrics.update({f"err/{k}_per_step": jnp.where(finite, v, 0.0) for k, v in errors.items()})
        done = (fail | ref_end).astype(jnp.float32)
        return state.replace(pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics, info=info)


def _body_linvel(quat: Any, linvel_world: Any) -> Any:
    return quat_to_matrix(quat).T @ linvel_world
