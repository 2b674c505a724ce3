"""The MJX tracking env, its wrappers and randomisation (CPU; one compiled env per module)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stages.policy import config as PC
from stages.policy import reference
from stages.policy.env import TrackingEnv, metric_names
from stages.policy.randomize import joint_offset, make_randomization_fn
from stages.policy.wrappers import wrap_for_training
from stages.robot import constants as C

B = 4
EPISODE = 30


@pytest.fixture(scope="module")
def bank(synthetic_dataset):
    return reference.load_bank(synthetic_dataset, "train")[0]


@pytest.fixture(scope="module")
def wrapped(bank):
    """Default (thesis) config: randomisation, noise, pushes, jumps, delay all on; 4 envs."""
    cfg = PC.default_config()
    env = TrackingEnv(bank, cfg)
    rfn = make_randomization_fn(env.mj_model, cfg["randomization"])
    w = wrap_for_training(env, EPISODE, 1, functools.partial(rfn, rng=jax.random.split(jax.random.PRNGKey(3), B)))
    return cfg, env, jax.jit(w.reset), jax.jit(w.step)


@pytest.fixture(scope="module")
def rollout(wrapped):
    cfg, env, reset, step = wrapped
    state = reset(jax.random.split(jax.random.PRNGKey(0), B))
    states = [state]
    key = jax.random.PRNGKey(1)
    for _ in range(2 * EPISODE + 5):
        key, k = jax.random.split(key)
        state = step(state, jax.random.uniform(k, (B, 12), minval=-1.0, maxval=1.0))
        states.append(state)
    return states


def test_reset_and_step_have_no_nan_and_log_every_reward_term(wrapped, rollout):
    cfg, env, _, _ = wrapped
    names = set(metric_names(cfg))
    assert {f"reward/{k}" for k in PC.REWARD_WEIGHTS} <= names
    for s in rollout:
        assert s.obs["state"].shape == (B, 120) and s.obs["privileged_state"].shape == (B, 192)
        assert np.all(np.isfinite(np.asarray(s.obs["state"]))) and np.all(np.isfinite(np.asarray(s.obs["privileged_state"])))
        assert np.all(np.isfinite(np.asarray(s.reward)))
        assert set(s.metrics) == names
        for k, v in s.metrics.items():
            assert np.all(np.isfinite(np.asarray(v))), k
        assert np.all(np.isfinite(np.asarray(s.pipeline_state.qpos)))
    # the reward is the weighted sum of the logged terms (no NaN guard fired)
    s = rollout[-1]
    total = sum(np.asarray(v) for k, v in s.metrics.items() if k.startswith("reward/"))
    np.testing.assert_allclose(np.asarray(s.reward), total, rtol=1e-4, atol=1e-4)


def test_episodes_end_and_reset_fully(rollout):
    done = np.stack([np.asarray(s.done) for s in rollout[1:]])
    assert done.sum() >= B  # every env finished at least one episode within 2 * EPISODE steps
    steps = np.stack([np.asarray(s.info["steps"]) for s in rollout[1:]])
    assert steps.max() <= EPISODE
    for i in range(1, len(rollout) - 1):
        prev, cur, nxt = rollout[i - 1], rollout[i], rollout[i + 1]
        for e in range(B):
            if cur.done[e] > 0.5:
                fell = float(cur.metrics["reward/terminate"][e]) < 0.0
                assert float(cur.info["truncation"][e]) == (0.0 if fell else 1.0)
                assert float(nxt.info["steps"][e]) == 1.0  # counting restarts after a reset
                assert float(nxt.info["episode_metrics"]["length"][e]) == 1.0
            elif prev.done[e] < 0.5:
                assert int(cur.info["ref_t"][e]) - int(prev.info["ref_t"][e]) in range(-10, 12)  # +1 or a jump


def test_reference_end_truncates_and_a_fall_terminates(wrapped, rollout, bank):
    _, _, _, step = wrapped
    s = rollout[3]
    ref_t = s.info["ref_t"].at[0].set(int(bank.length[int(s.info["ref_id"][0])]) - 2)
    jump = s.info["jump_left"].at[0].set(1000)
    qpos = s.pipeline_state.qpos.at[1, 2].set(0.5).at[1, 3:7].set(jnp.array([0.0, 1.0, 0.0, 0.0]))  # env 1 upside down
    data = s.pipeline_state.replace(qpos=qpos)
    s = s.replace(info={**s.info, "ref_t": ref_t, "jump_left": jump}, pipeline_state=data, done=jnp.zeros(B))
    n = step(s, jnp.zeros((B, 12)))
    assert float(n.done[0]) == 1.0 and float(n.info["truncation"][0]) == 1.0
    assert float(n.done[1]) == 1.0 and float(n.info["truncation"][1]) == 0.0
    assert float(n.metrics["reward/terminate"][1]) == -1.0 and float(n.metrics["reward/survival"][1]) == 0.0
    assert float(n.metrics["reward/survival"][0]) == 5.0
    # the next state is a fresh episode: robot upright on a reference, near its height
    w, x, y, z = np.asarray(n.pipeline_state.qpos[1, 3:7])
    assert 0.2 < float(n.pipeline_state.qpos[1, 2]) < 0.45 and 1 - 2 * (x * x + y * y) > 0.9


def test_randomization_varies_physics_per_env(wrapped):
    cfg, env, _, _ = wrapped
    rfn = make_randomization_fn(env.mj_model, cfg["randomization"])
    sys_v, in_axes = rfn(env.sys, jax.random.split(jax.random.PRNGKey(5), 8))
    assert in_axes.body_mass == 0 and in_axes.opt.gravity == 0 and in_axes.geom_size is None
    assert sys_v.body_mass.shape == (8, env.mj_model.nbody)
    kp = np.asarray(sys_v.actuator_gainprm[:, :, 0])
    assert np.all((kp >= 45 * 0.9 - 1e-4) & (kp <= 45 * 1.1 + 1e-4)) and kp.std() > 0
    np.testing.assert_allclose(np.asarray(sys_v.actuator_biasprm[:, :, 1]), -kp, rtol=1e-6)
    kd = -np.asarray(sys_v.actuator_biasprm[:, :, 2])
    assert np.all((kd >= 0.5 * 0.8 - 1e-6) & (kd <= 0.5 * 1.7 + 1e-6))
    g = np.asarray(sys_v.opt.gravity[:, 2])
    assert np.all((g >= -10.81) & (g <= -8.81)) and g.std() > 0
    off = np.asarray(jax.vmap(joint_offset, in_axes=(in_axes,))(sys_v))
    assert off.shape == (8, 12) and np.all(np.abs(off) <= 0.05 + 1e-6) and off.std() > 0
    base = env.mj_model.body("base").id
    dm = np.asarray(sys_v.body_mass[:, base]) - env.mj_model.body_mass[base]
    assert np.all(np.abs(dm) <= env.mj_model.body_mass[base] * 0.1 + 1.0 + 1e-4)
    friction = np.asarray(sys_v.geom_friction[:, env.mj_model.geom("FL").id, 0])
    assert np.all((friction >= 0.3) & (friction <= 1.0))
    assert float(joint_offset(env.sys).max()) == 0.0  # the unrandomised model has no offset


def test_push_is_a_half_sine(wrapped):
    _, env, _, _ = wrapped
    info = {"push_t": jnp.zeros((), jnp.int32), "push_wait": jnp.asarray(2), "push_len": jnp.asarray(5),
            "push_vmax": jnp.asarray(1.0), "push_dir": jnp.array([0.0, 1.0])}
    forces = np.stack([np.asarray(env._push_force({**info, "push_t": jnp.asarray(t)})) for t in range(9)])
    m = env.mj_model.body_mass[env.mj_model.body("base").id]
    fmax = 0.5 * m * 1.0 / (5 * 0.02)
    np.testing.assert_allclose(forces[:2], 0.0)
    np.testing.assert_allclose(forces[7:], 0.0)
    np.testing.assert_allclose(forces[2:7, 1], fmax * np.sin(np.pi * (np.arange(5) + 0.5) / 5), rtol=1e-5)
    np.testing.assert_allclose(forces[:, [0, 2]], 0.0, atol=1e-9)


def test_mjx_env_and_cpu_runner_agree(bank):
    """Same model, same start, same actions: MJX and C MuJoCo states and observations agree."""
    from stages.policy.runner import Runner

    cfg = PC.default_config()
    for k in ("obs_noise", "push", "ref_jump", "init_noise"):
        cfg["env"][k]["enabled"] = False
    cfg["env"]["action_delay_prob"] = 0.0
    env = TrackingEnv(bank, cfg)
    state = jax.jit(env.reset)(jax.random.PRNGKey(7))
    step = jax.jit(env.step)
    action = jnp.asarray(np.random.default_rng(0).uniform(-0.3, 0.3, 12), jnp.float32)

    class FixedPolicy:
        config = cfg

        def act(self, obs):
            return np.asarray(action)

    i, t0 = int(state.info["ref_id"]), int(state.info["ref_t"])
    ref = jax.tree.map(lambda x: np.asarray(x)[i] if np.ndim(x) > 1 else np.asarray(x)[i], bank)
    runner = Runner(FixedPolicy(), model="scene_mjx")
    runner.reset(ref, t0)
    np.testing.assert_allclose(np.asarray(runner._obs()[0]), np.asarray(state.obs["state"]), atol=1e-4)
    for _ in range(10):
        state = step(state, action)
        info = runner.step()
    assert info.ref_t == int(state.info["ref_t"])
    # measured: ~3e-5 m, 2e-4 rad after 10 steps (contact numerics of MJX vs C MuJoCo)
    np.testing.assert_allclose(runner.data.qpos[:3], np.asarray(state.pipeline_state.qpos[:3]), atol=1e-3)
    np.testing.assert_allclose(runner.data.qpos[7:], np.asarray(state.pipeline_state.qpos[7:]), atol=3e-3)
    np.testing.assert_allclose(np.asarray(runner._obs()[0])[:30], np.asarray(state.obs["state"])[:30], atol=0.1)
    np.testing.assert_allclose(np.asarray(runner._obs()[0])[30:], np.asarray(state.obs["state"])[30:], atol=2e-3)
    # a wrong actuator order would already show after one step; the home pose is mapped consistently
    assert sorted(C.ACTUATOR_TO_JOINT) == list(range(12))
