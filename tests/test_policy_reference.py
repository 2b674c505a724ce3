"""The policy's reference format (stages/policy/reference.py), observations and reward terms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stages.dataset.layout import open_dataset
from stages.errors import UsageError
from stages.policy import reference as ref_mod
from stages.policy import rewards as R
from stages.policy.config import REWARD_WEIGHTS, default_config
from stages.policy.obs import RobotState, policy_obs, policy_obs_dim, privileged_extra, privileged_obs_dim
from stages.robot import constants as C
from stages.robot.kinematics import feet_in_base
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import quat_to_rpy, rpy_to_quat


def test_feet_ik_inverts_forward_kinematics():
    rng = np.random.default_rng(0)
    q = C.DEFAULT_JOINT_POS + rng.uniform(-0.3, 0.3, (50, 12))
    q_ik = ref_mod.feet_ik(feet_in_base(q))
    np.testing.assert_allclose(feet_in_base(q_ik), feet_in_base(q), atol=1e-7)
    np.testing.assert_allclose(q_ik, q, atol=1e-5)


def test_from_abs_matches_recorded_dataset_fields(synthetic_dataset):
    with open_dataset(synthetic_dataset) as ds:
        a = ds.load(ds.names()[0])
        traj = ds.abs_trajectory(ds.names()[0])
    rec = ref_mod.from_dataset(a)
    plan = ref_mod.from_abs(traj)
    assert int(plan.length) == a["base_pos"].shape[0] == plan.num_steps
    np.testing.assert_allclose(np.abs(np.sum(plan.base_quat * rec.base_quat, -1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(plan.feet_base, rec.feet_base, atol=1e-9)
    # central differences of the kinematic fixture vs its analytic velocities
    np.testing.assert_allclose(plan.base_linvel[1:-1, :2], rec.base_linvel[1:-1, :2], atol=2e-3)
    # (the fixture stores the yaw rate as body z rate; with its small roll/pitch they differ by < 0.5 %)
    np.testing.assert_allclose(plan.base_angvel[1:-1, 2], rec.base_angvel[1:-1, 2], rtol=6e-3)
    # joints by IK reproduce the reference feet
    np.testing.assert_allclose(feet_in_base(plan.joint_pos), plan.feet_base, atol=2e-3)


def test_feet_to_base_is_the_inverse_rotation():
    rpy = np.array([[0.1, -0.2, 1.0]])
    quat = rpy_to_quat(rpy)
    base = np.array([[1.0, 2.0, 0.3]])
    feet = base[:, None] + np.array([[[0.2, 0.1, -0.3]] * 4])
    fb = ref_mod.feet_to_base(base, quat, feet)
    np.testing.assert_allclose(quat_to_rpy(quat), rpy, atol=1e-12)
    from stages.robot.rotations import rpy_to_matrix

    np.testing.assert_allclose(np.einsum("ij,fj->fi", rpy_to_matrix(rpy[0]), fb[0]) + base[0], feet[0], atol=1e-12)


def test_bank_pads_and_indexing_clips():
    def one(T, x0):
        pos = np.column_stack([x0 + 0.01 * np.arange(T), np.zeros(T), np.full(T, 0.3)])
        feet = pos[:, None, :] + np.zeros((T, 4, 3))
        return ref_mod.from_arrays(pos, np.tile([1.0, 0, 0, 0], (T, 1)), feet, np.ones((T, 4)),
                                   joint_pos=np.zeros((T, 12)))

    bank = ref_mod.stack([one(5, 0.0), one(8, 1.0)])
    assert bank.base_pos.shape == (2, 8, 3) and list(bank.length) == [5, 8]
    np.testing.assert_allclose(bank.base_pos[0, 5:, 0], 0.04)  # padded with the last step
    jb = jax.tree.map(jnp.asarray, bank)
    assert float(ref_mod.step_at(jb, 0, 100).base_pos[0]) == pytest.approx(0.04)
    assert float(ref_mod.step_at(jb, 1, -3).base_pos[0]) == pytest.approx(1.0)
    win = ref_mod.window(jb, 0, 2, 3)  # steps 3, 4, 4 (clipped at length - 1)
    np.testing.assert_allclose(np.asarray(win.base_pos[:, 0]), [0.03, 0.04, 0.04], atol=1e-6)
    assert win.length.shape == (3,)


def test_reference_rejects_bad_input():
    with pytest.raises(UsageError, match="at least 2"):
        ref_mod.from_arrays(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.zeros((1, 4, 3)), np.zeros((1, 4)))
    with pytest.raises(UsageError, match="non-finite"):
        ref_mod.from_arrays(np.full((3, 3), np.nan), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 4, 3)),
                            np.zeros((3, 4)), joint_pos=np.zeros((3, 12)))
    with pytest.raises(UsageError, match="one trajectory"):
        ref_mod.from_abs(AbsTrajectory(np.zeros((2, 5, 3)), np.zeros((2, 5, 3)), np.zeros((2, 5, 4, 3)), np.zeros((2, 5, 4))))


# --- observations and rewards on hand-made states ------------------------------------------------


def _standing_robot(**kw) -> RobotState:
    from stages.robot.kinematics import feet_world_from_qpos

    qpos = jnp.asarray(C.STANDING_QPOS)
    fields = dict(base_pos=qpos[:3], base_quat=qpos[3:7], base_linvel=jnp.zeros(3), base_angvel=jnp.zeros(3),
                  joint_pos=qpos[7:], joint_vel=jnp.zeros(12), torque=jnp.zeros(12),
                  feet_pos=jnp.asarray(feet_world_from_qpos(C.STANDING_QPOS)), feet_vel=jnp.zeros((4, 3)),
                  contact=jnp.ones(4), base_linacc=jnp.zeros(3))
    fields.update(kw)
    return RobotState(**fields)


def _reference_of(robot: RobotState) -> ref_mod.Reference:
    fb = ref_mod.feet_to_base(np.asarray(robot.base_pos), np.asarray(robot.base_quat), np.asarray(robot.feet_pos))
    return ref_mod.Reference(base_pos=robot.base_pos, base_quat=robot.base_quat, base_linvel=robot.base_linvel,
                             base_angvel=robot.base_angvel, feet_pos=robot.feet_pos, feet_base=jnp.asarray(fb),
                             contact=robot.contact, joint_pos=robot.joint_pos, joint_vel=robot.joint_vel,
                             length=jnp.asarray(2))


def _inputs(robot, ref, **kw):
    args = dict(robot=robot, ref=ref, action=jnp.zeros(12), last_action=jnp.zeros(12), prev_torque=jnp.zeros(12),
                joint_acc=jnp.zeros(12), fail=jnp.zeros(()))
    args.update(kw)
    return R.RewardInputs(**args)


def test_rewards_at_perfect_tracking():
    robot = _standing_robot()
    p = default_config()["rewards"]
    x = _inputs(robot, _reference_of(robot))
    for name in ("track_base_pos_xy", "track_base_pos_z", "track_base_linvel", "track_base_rot",
                 "track_base_angvel", "track_feet_pos", "q_default"):
        assert float(R.TERMS[name](x, p)) == pytest.approx(1.0, abs=1e-6), name
    for name in ("track_feet_contact", "q_limit", "q_vel", "q_acc", "torque", "action_rate", "energy", "feet_slip",
                 "base_angvel", "base_rot", "terminate"):
        assert float(R.TERMS[name](x, p)) == pytest.approx(0.0, abs=1e-6), name
    total, terms = R.compute(x, p)
    assert set(terms) == set(REWARD_WEIGHTS)
    expected = sum(REWARD_WEIGHTS[k] for k in ("track_base_pos_xy", "track_base_pos_z", "track_base_linvel",
                                                "track_base_rot", "track_base_angvel", "track_feet_pos",
                                                "q_default", "survival"))
    assert float(total) == pytest.approx(expected, abs=1e-5)


def test_reward_terms_hand_computed():
    p = default_config()["rewards"]
    robot = _standing_robot()
    ref = _reference_of(robot)
    moved = _standing_robot(base_pos=robot.base_pos + jnp.array([0.1, 0.0, 0.02]),
                            contact=jnp.array([1.0, 0.0, 1.0, 1.0]),
                            feet_vel=jnp.zeros((4, 3)).at[0].set(jnp.array([0.3, 0.4, 0.0])),
                            base_angvel=jnp.array([0.0, 0.0, 0.5]),
                            joint_vel=jnp.zeros(12).at[2].set(12.0),
                            torque=jnp.full(12, 2.0))
    x = _inputs(moved, ref, action=jnp.full(12, 0.5), fail=jnp.ones(()))
    assert float(R.track_base_pos_xy(x, p)) == pytest.approx(np.exp(-20 * 0.01), rel=1e-5)
    assert float(R.track_base_pos_z(x, p)) == pytest.approx(np.exp(-200 * 0.02**2), rel=1e-4)
    assert float(R.track_base_angvel(x, p)) == pytest.approx(np.exp(-4 * 0.25), rel=1e-5)
    assert float(R.track_feet_contact(x, p)) == pytest.approx(-1.0)
    assert float(R.feet_slip(x, p)) == pytest.approx(-0.25, rel=1e-5)  # 0.5^2, foot FL in contact
    assert float(R.q_vel(x, p)) == pytest.approx(-(12.0 - 0.65 * 15.7), rel=1e-5)  # FL calf limit 15.7
    assert float(R.torque(x, p)) == pytest.approx(-(np.sqrt(12 * 4.0) + 24.0), rel=1e-5)
    assert float(R.action_rate(x, p)) == pytest.approx(-np.sqrt(12 * 0.25), rel=1e-5)
    assert float(R.base_angvel(x, p)) == pytest.approx(-0.25, rel=1e-5)
    assert float(R.terminate(x, p)) == -1.0 and float(R.survival(x, p)) == 0.0
    # q_limit: a calf beyond 0.95 * upper limit (upper is negative, so 0.95 * upper is above it)
    q = robot.joint_pos.at[2].set(-0.7)
    xq = _inputs(_standing_robot(joint_pos=q), ref)
    assert float(R.q_limit(xq, p)) == pytest.approx(-(-0.7 - 0.95 * C.JOINT_UPPER[2]), rel=1e-5)
    # base_rot: rolled by 0.3 rad -> -sin(0.3)^2
    from stages.robot.rotations import rpy_to_quat as rq

    xr = _inputs(_standing_robot(base_quat=jnp.asarray(rq(np.array([0.3, 0.0, 0.0])))), ref)
    assert float(R.base_rot(xr, p)) == pytest.approx(-np.sin(0.3) ** 2, rel=1e-5)
    assert float(R.track_base_rot(xr, p)) == pytest.approx(np.exp(-15 * 0.09), rel=1e-4)


def test_every_reward_term_finite_on_random_states():
    p = default_config()["rewards"]
    rng = np.random.default_rng(1)
    for _ in range(5):
        quat = rng.normal(size=4)
        robot = _standing_robot(base_pos=jnp.asarray(rng.normal(size=3)), base_quat=jnp.asarray(quat / np.linalg.norm(quat)),
                                joint_pos=jnp.asarray(rng.uniform(-3, 3, 12)), joint_vel=jnp.asarray(rng.normal(0, 30, 12)),
                                torque=jnp.asarray(rng.normal(0, 20, 12)), feet_vel=jnp.asarray(rng.normal(0, 3, (4, 3))))
        ref = _reference_of(_standing_robot())
        x = _inputs(robot, ref, action=jnp.asarray(rng.uniform(-1, 1, 12)), joint_acc=jnp.asarray(rng.normal(0, 500, 12)))
        total, terms = R.compute(x, p)
        assert np.isfinite(float(total)) and all(np.isfinite(float(v)) for v in terms.values())


def test_observation_layout():
    robot = _standing_robot()
    ref = _reference_of(robot)
    win = jax.tree.map(lambda a: jnp.broadcast_to(a, (3,) + jnp.shape(a)), ref)
    obs = policy_obs(robot, win, jnp.full(12, 0.25), jnp.zeros(12), jnp.zeros(30), 1.0)
    assert obs.shape == (policy_obs_dim(3),) == (120,)
    o = np.asarray(obs)
    np.testing.assert_allclose(o[:3], 0.0)  # angular velocity
    np.testing.assert_allclose(o[3:15], 0.0, atol=1e-7)  # joints at the default pose
    np.testing.assert_allclose(o[27:30], [0, 0, -1], atol=1e-7)  # gravity in the body frame
    np.testing.assert_allclose(o[-12:], 0.25)  # last action
    # a target 3 m ahead in x: the xy error is clipped to length 1
    far = ref.replace(base_pos=ref.base_pos + jnp.array([3.0, 0.0, 0.0]))
    winf = jax.tree.map(lambda a: jnp.broadcast_to(a, (3,) + jnp.shape(a)), far)
    of = np.asarray(policy_obs(robot, winf, jnp.zeros(12), jnp.zeros(12), jnp.zeros(30), 1.0))
    xy = of[30 + 9 + 3 + 3 + 9: 30 + 9 + 3 + 3 + 9 + 6].reshape(3, 2)
    np.testing.assert_allclose(xy, [[1.0, 0.0]] * 3, atol=1e-6)
    extra = privileged_extra(robot, jnp.zeros(12), jnp.zeros(3), 0.5, jnp.zeros(4))
    assert obs.shape[0] + extra.shape[0] == privileged_obs_dim(3) == 192
