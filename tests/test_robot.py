import os

import mujoco
import numpy as np
import pytest

from stages.errors import ModelNotFoundError
from stages.robot import constants, kinematics, model, rotations


@pytest.fixture(scope="module")
def mj():
    m = model.load_mj_model("scene")
    return m, mujoco.MjData(m)


def test_constants_match_model(mj):
    m, _ = mj
    names = [m.joint(i).name for i in range(1, m.njnt)]
    assert tuple(names) == constants.JOINT_NAMES
    np.testing.assert_allclose([m.jnt_range[i] for i in range(1, m.njnt)], np.stack([constants.JOINT_LOWER, constants.JOINT_UPPER], 1))
    act_joints = [m.joint(m.actuator_trnid[a, 0]).name for a in range(m.nu)]
    assert [constants.JOINT_NAMES.index(n) for n in act_joints] == list(constants.ACTUATOR_TO_JOINT)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], constants.TORQUE_LIMITS[constants.ACTUATOR_TO_JOINT])
    assert m.body_mass.sum() == pytest.approx(constants.TOTAL_MASS, abs=1e-3)
    for f in constants.FOOT_GEOMS:
        assert m.geom(f).size[0] == pytest.approx(constants.FOOT_RADIUS)
    np.testing.assert_array_equal(constants.JOINT_TO_ACTUATOR[constants.ACTUATOR_TO_JOINT], np.arange(12))


def test_mjx_model_loads():
    m = model.load_mj_model("scene_mjx")
    assert m.nq == constants.NQ and m.nu == 12


def test_fk_matches_mujoco(mj):
    m, d = mj
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(constants.JOINT_LOWER, constants.JOINT_UPPER)
        pos = rng.normal(size=3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        d.qpos[:] = np.concatenate([pos, quat, q])
        mujoco.mj_kinematics(m, d)
        ref = np.stack([d.geom_xpos[m.geom(f).id] for f in constants.FOOT_GEOMS])
        np.testing.assert_allclose(kinematics.feet_world(pos, quat, q), ref, atol=1e-9)
        np.testing.assert_allclose(kinematics.feet_world_from_qpos(d.qpos.copy()), ref, atol=1e-9)


def test_fk_jax_matches_numpy():
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(1)
    q = rng.uniform(constants.JOINT_LOWER, constants.JOINT_UPPER, size=(5, 12))
    pos = rng.normal(size=(5, 3))
    quat = rotations.rpy_to_quat(rng.uniform(-0.5, 0.5, size=(5, 3)))
    ref = kinematics.feet_world(pos, quat, q)
    out = jax.jit(kinematics.feet_world)(jnp.asarray(pos), jnp.asarray(quat), jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(out), ref, atol=1e-5)
    g = jax.grad(lambda qq: kinematics.feet_in_base(qq)[0, 2])(jnp.asarray(q[0]))
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.abs(g[1])) > 0.1


def test_rotation_helpers():
    rng = np.random.default_rng(2)
    rpy = rng.uniform([-1, -1.4, -3], [1, 1.4, 3], size=(50, 3))
    q = rotations.rpy_to_quat(rpy)
    np.testing.assert_allclose(rotations.quat_to_matrix(q), rotations.rpy_to_matrix(rpy), atol=1e-12)
    np.testing.assert_allclose(rotations.quat_to_rpy(q), rpy, atol=1e-9)
    # mujoco agrees on the quaternion -> matrix convention
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, q[0])
    np.testing.assert_allclose(mat.reshape(3, 3), rotations.quat_to_matrix(q[0]), atol=1e-12)
    rv = rotations.rotation_error_vector(q[0], q[0])
    np.testing.assert_allclose(rv, 0, atol=1e-9)
    q2 = rotations.quat_mul(q[0], rotations.rpy_to_quat(np.array([0.0, 0.0, 0.3])))
    np.testing.assert_allclose(rotations.rotation_error_vector(q[0], q2), [0, 0, 0.3], atol=1e-9)
    assert rotations.wrap_angle(np.pi + 0.1) == pytest.approx(-np.pi + 0.1)


def test_missing_model_names_menagerie_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(ModelNotFoundError, match="MENAGERIE_ROOT"):
        model.xml_path("scene")
    assert os.environ["MENAGERIE_ROOT"] == str(tmp_path)
