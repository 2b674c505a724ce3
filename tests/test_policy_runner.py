"""The CPU MuJoCo runner (sim-to-sim tracking; the API execute builds on), with a fixed test policy."""

import numpy as np
import pytest

from stages.policy import reference
from stages.policy.config import default_config
from stages.policy.runner import Runner
from stages.robot import constants as C
from stages.robot.kinematics import feet_world_from_qpos


class FixedPolicy:
    """Always the same action (0: hold the default pose)."""

    def __init__(self, action=None, **env):
        self.config = default_config()
        self.config["env"].update(env)
        self.action = np.zeros(12) if action is None else np.asarray(action)
        self.calls = 0

    def act(self, obs):
        assert np.shape(obs) == (120,) and np.all(np.isfinite(obs))
        self.calls += 1
        return self.action


def standing_reference(T=60, x_speed=0.0):
    q = np.tile(C.STANDING_QPOS, (T, 1))
    q[:, 0] += x_speed * C.CONTROL_DT * np.arange(T)
    feet = feet_world_from_qpos(q)
    return reference.from_arrays(q[:, :3], q[:, 3:7], feet, np.ones((T, 4)), joint_pos=q[:, 7:], joint_vel=np.zeros((T, 12)))


@pytest.mark.parametrize("model", ["scene", "scene_mjx"])
def test_holding_the_default_pose_stands(model):
    pol = FixedPolicy()
    runner = Runner(pol, model=model)
    ref = standing_reference()
    first = runner.reset(ref)
    assert first.ref_t == 0 and not first.done
    for _ in range(40):
        info = runner.step()
    assert pol.calls == 40 and info.ref_t == 40 and not info.fell
    # kp 45 sags under the Go2's weight (measured: base 2.5 cm lower, 3-5 cm back, pitched 0.02-0.05 rad)
    assert 0.2 < info.base_pos[2] < 0.3 and np.abs(info.base_rpy[:2]).max() < 0.08
    assert info.errors["base_xy"] < 0.07 and info.errors["feet"] < 0.05 and info.errors["contact_match"] == 1.0
    assert info.contact.tolist() == [1.0] * 4


def test_reference_end_and_set_reference_keep_the_robot():
    runner = Runner(FixedPolicy(), model="scene")
    runner.reset(standing_reference(T=5))
    infos = [runner.step() for _ in range(4)]
    assert [i.ref_t for i in infos] == [1, 2, 3, 4] and infos[-1].ref_end and infos[-1].done
    qpos = runner.data.qpos.copy()
    moving = standing_reference(T=300, x_speed=0.2)
    runner.set_reference(moving, start_index=10)  # an MPC replan: new plan, robot untouched
    np.testing.assert_array_equal(runner.data.qpos, qpos)
    info = runner.step()
    assert info.ref_t == 11 and not info.done
    assert info.errors["base_xy"] == pytest.approx(abs(moving.base_pos[11, 0] - info.base_pos[0]), abs=1e-3)


def test_a_fall_is_reported():
    runner = Runner(FixedPolicy(), model="scene")
    ref = standing_reference()
    q = np.asarray(C.STANDING_QPOS, float).copy()
    q[2], q[3:7] = 0.4, [0.0, 1.0, 0.0, 0.0]  # upside down
    runner.reset(ref, qpos=q)
    infos = [runner.step() for _ in range(3)]
    assert infos[-1].fell and infos[-1].done


def test_pushes_are_half_sine_forces_on_the_base():
    pol = FixedPolicy(push={"enabled": True, "velocity": [1.0, 1.0], "duration": [0.1, 0.1], "wait": [0.1, 0.1]})
    runner = Runner(pol, model="scene", pushes=True, seed=1)
    runner.reset(standing_reference(T=100))
    forces = np.array([runner.step().push_force for _ in range(15)])
    norms = np.linalg.norm(forces, axis=1)
    base_mass = runner.model.body_mass[runner.model.body("base").id]
    fmax = 0.5 * base_mass * 1.0 / 0.1
    # wait 5 steps, push 5 steps (peak in the middle), wait 5, push again in a new direction
    np.testing.assert_allclose(norms[:5], 0.0)
    np.testing.assert_allclose(norms[5:10], fmax * np.sin(np.pi * (np.arange(5) + 0.5) / 5), rtol=1e-9)
    np.testing.assert_allclose(norms[10:15], 0.0)
    np.testing.assert_allclose(forces[:, 2], 0.0)
    none = Runner(FixedPolicy(), model="scene", pushes=False)
    none.reset(standing_reference(T=100))
    assert max(np.linalg.norm(none.step().push_force) for _ in range(12)) == 0.0


def test_numpy_observation_matches_the_jax_one_of_the_env():
    """The runner's numpy observation (no JAX dispatch per step) is the env's JAX maths on the same state."""
    import jax
    import jax.numpy as jnp

    from stages.policy.obs import policy_obs, robot_state
    from stages.policy.rewards import tracking_errors
    from stages.policy.runner import observe

    rng = np.random.default_rng(0)
    ref = standing_reference(T=40, x_speed=0.3)
    bank = jax.tree.map(jnp.asarray, reference.as_bank(ref))
    kw = dict(dt=0.02, contact_height=0.02, lookahead=3, xy_err_clip=0.2)

    @jax.jit
    def jax_obs(t, qpos, qvel, torque, prev_feet, prev_v, last):
        robot = robot_state(qpos, qvel, torque, prev_feet, prev_v, dt=kw["dt"], contact_height=kw["contact_height"])
        obs = policy_obs(robot, reference.window(bank, 0, t, kw["lookahead"]), last, jnp.zeros(12), jnp.zeros(30),
                         kw["xy_err_clip"])
        return obs, tracking_errors(robot, reference.step_at(bank, 0, t))

    for t in (0, 7, 38, 39):
        q = np.asarray(C.STANDING_QPOS, np.float32) + rng.normal(0, 0.05, 19).astype(np.float32)
        args = (q, rng.normal(0, 0.3, 18).astype(np.float32), rng.normal(0, 5, 12).astype(np.float32),
                feet_world_from_qpos(q).astype(np.float32), rng.normal(0, 0.1, 3).astype(np.float32),
                rng.uniform(-1, 1, 12).astype(np.float32))
        obs_np, _, err_np = observe(ref, t, *args, **kw)
        obs_jx, err_jx = jax_obs(t, *args)
        np.testing.assert_allclose(obs_np, np.asarray(obs_jx), atol=2e-5)
        for k in err_np:
            assert float(err_np[k]) == pytest.approx(float(err_jx[k]), abs=1e-5)


def test_numpy_policy_matches_the_jax_policy():
    from stages.policy.store import load_policy
    from stages.shipped import POLICY, shipped

    pol = load_policy(shipped(POLICY))
    obs = np.random.default_rng(1).normal(0, 1, (5, pol.obs_dim)).astype(np.float32)
    np.testing.assert_allclose(pol.act(obs), np.asarray(pol.jax_act(obs)), atol=1e-5)


@pytest.mark.parametrize("xy_err_gain", [1.0, 2.5])
def test_fast_single_state_observer_matches_the_generic_observation(xy_err_gain):
    """stages.policy.fast_obs.Observer (the runner's hot path) gives observe()'s values on random states,
    turned references and lookahead windows past the reference's end (also with a raised xy error gain)."""
    from stages.policy.fast_obs import Observer
    from stages.policy.runner import observe
    from stages.robot.rotations import rpy_to_quat

    rng = np.random.default_rng(3)
    T = 30
    q = np.tile(C.STANDING_QPOS, (T, 1))
    q[:, 0:2] += np.cumsum(rng.normal(0, 0.01, (T, 2)), 0)
    q[:, 3:7] = rpy_to_quat(np.stack([rng.normal(0, 0.05, T), rng.normal(0, 0.05, T), np.linspace(0, 2.5, T)], -1))
    q[:, 7:] += rng.normal(0, 0.2, (T, 12))
    ref = reference.from_arrays(q[:, :3], q[:, 3:7], feet_world_from_qpos(q), (rng.uniform(size=(T, 4)) > 0.5) * 1.0,
                                joint_pos=q[:, 7:], joint_vel=np.zeros((T, 12)))
    kw = dict(dt=0.02, contact_height=0.02, lookahead=3, xy_err_clip=0.2, xy_err_gain=xy_err_gain)
    fast = Observer(**kw)
    for t in (0, 5, 27, 29, 31):
        qp = np.asarray(q[min(t, T - 1)], np.float32) + rng.normal(0, 0.05, 19).astype(np.float32)
        qp[3:7] = rpy_to_quat(rng.uniform(-np.pi, np.pi, 3) * [0.2, 0.2, 1.0]) * 1.3  # unnormalised on purpose
        qp[2] = 0.02 + rng.uniform(0, 0.3)  # some feet below the contact height
        args = (qp, rng.normal(0, 0.3, 18).astype(np.float32), rng.normal(0, 5, 12).astype(np.float32),
                feet_world_from_qpos(qp).astype(np.float32), rng.normal(0, 0.1, 3).astype(np.float32),
                rng.uniform(-1, 1, 12).astype(np.float32))
        obs_g, robot_g, err_g = observe(ref, t, *args, **kw)
        obs_f, robot_f, err_f = fast(ref, t, *args)
        assert obs_f.dtype == np.float32 and obs_f.shape == obs_g.shape
        np.testing.assert_allclose(obs_f, obs_g, atol=2e-5)
        for name in ("feet_pos", "feet_vel", "contact", "base_linacc", "base_quat"):
            np.testing.assert_allclose(getattr(robot_f, name), getattr(robot_g, name), atol=2e-4, err_msg=name)
        assert set(err_f) == set(err_g)
        for k in err_g:
            assert err_f[k] == pytest.approx(float(err_g[k]), abs=2e-5), k
        np.testing.assert_allclose(fast.last_rotation, robot_g.rotation, atol=1e-6)


def test_xy_error_gain_scales_the_observed_base_error_before_the_clip():
    """The xy position error part of the observation (lookahead L: 2L values after 3L + L + L + 3L) is
    the yaw-frame error times the gain, clipped to xy_err_clip; nothing else changes."""
    from stages.policy.runner import observe

    T = 20
    q = np.tile(C.STANDING_QPOS, (T, 1))
    q[:, 0] += np.linspace(0, 0.2, T)
    ref = reference.from_arrays(q[:, :3], q[:, 3:7], feet_world_from_qpos(q), np.ones((T, 4)),
                                joint_pos=q[:, 7:], joint_vel=np.zeros((T, 12)))
    qp = np.asarray(q[5], np.float32).copy()
    qp[1] -= 0.03  # 3 cm to the right of the reference: error +y in the yaw frame
    args = (qp, np.zeros(18, np.float32), np.zeros(12, np.float32), feet_world_from_qpos(qp).astype(np.float32),
            np.zeros(3, np.float32), np.zeros(12, np.float32))
    kw = dict(dt=0.02, contact_height=0.02, lookahead=3, xy_err_clip=0.2)
    L, start = 3, 30 + 3 * 3 + 3 + 3 + 3 * 3
    xy = lambda obs: obs[start:start + 2 * L].reshape(L, 2)  # noqa: E731
    o1, o3, o9 = (observe(ref, 5, *args, **kw, xy_err_gain=g)[0] for g in (1.0, 3.0, 9.0))
    np.testing.assert_allclose(xy(o1)[:, 1], 0.03, atol=1e-5)
    np.testing.assert_allclose(xy(o3), 3.0 * xy(o1), atol=1e-5)
    assert np.all(np.linalg.norm(xy(o9), axis=-1) <= 0.2 + 1e-6)  # 9 x >= 0.27 m: clipped
    rest = np.ones(o1.shape, bool)
    rest[start:start + 2 * L] = False
    np.testing.assert_array_equal(o1[rest], o3[rest])
