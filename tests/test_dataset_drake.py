"""The Drake model of the Go2 (generated URDF) against MuJoCo's compiled go2.xml."""

import mujoco
import numpy as np
import pytest

from stages.robot import constants as C
from stages.robot.model import load_mj_model


@pytest.fixture(scope="module")
def drake_sim():
    from stages.dataset.sim_drake import DrakeSim

    return DrakeSim(0.001)


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        qpos = C.STANDING_QPOS.copy()
        qpos[:3] = rng.normal(size=3)
        quat = rng.normal(size=4)
        qpos[3:7] = quat / np.linalg.norm(quat) * np.sign(quat[0])
        qpos[7:] = rng.uniform(C.JOINT_LOWER, C.JOINT_UPPER)
        yield qpos, rng.normal(size=C.NV)


def test_feet_fk_and_mass_matrix_match_mujoco(drake_sim):
    m = load_mj_model("go2")
    d = mujoco.MjData(m)
    plant, ctx = drake_sim.plant, drake_sim.plant_context
    feet_err = mass_err = 0.0
    for qpos, qvel in _random_states(25):
        drake_sim.reset(qpos, qvel)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        for leg, calf in zip(C.FOOT_GEOMS, C.CALF_BODIES, strict=True):
            frame = plant.GetBodyByName(calf).body_frame()
            p = plant.CalcPointsPositions(ctx, frame, C.FOOT_OFFSET.reshape(3, 1), plant.world_frame())[:, 0]
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, leg)
            feet_err = max(feet_err, np.abs(p - d.geom_xpos[gid]).max())
        # Drake velocities (world angular, world linear, joints) = T @ MuJoCo qvel
        R = d.xmat[1].reshape(3, 3)
        T = np.zeros((18, 18))
        T[0:3, 3:6] = R
        T[3:6, 0:3] = np.eye(3)
        T[drake_sim.v_idx, 6 + np.arange(12)] = 1.0
        M_mj = np.zeros((18, 18))
        if hasattr(d, "qM"):
            mujoco.mj_fullM(m, M_mj, d.qM)
        else:
            mujoco.mj_fullM(m, d, M_mj)
        M_dr = T.T @ plant.CalcMassMatrix(ctx) @ T
        mass_err = max(mass_err, np.abs(M_dr - M_mj).max())
    assert feet_err < 1e-6
    assert mass_err < 1e-8  # includes the armature (Drake rotor inertia)


def test_state_round_trip(drake_sim):
    for qpos, qvel in _random_states(5, seed=1):
        drake_sim.reset(qpos, qvel)
        s = drake_sim.state()
        np.testing.assert_allclose(s.qpos, qpos, atol=1e-12)
        np.testing.assert_allclose(s.qvel, qvel, atol=1e-12)
        assert s.t == 0.0


def test_thigh_axes_are_y():
    """The trap of pydrake's MJCF parser: the generated URDF must spell the thigh axis as y."""
    from stages.dataset.drake_model import go2_urdf_text

    text = go2_urdf_text()
    for leg in C.FEET:
        block = text.split(f'<joint name="{leg}_thigh_joint"')[1].split("</joint>")[0]
        assert '<axis xyz="0 1 0"/>' in block


def test_pd_standing_rests_on_the_feet(drake_sim):
    """Joint PD around the default pose: the feet carry the weight at about the foot radius (the trap of
    the MJCF parser made the robot rest on its calves with the feet 6 cm up)."""
    from stages.dataset.rollout import initial_qpos
    from stages.robot.kinematics import feet_world_from_qpos

    q0 = initial_qpos(0.3, 0.0)
    drake_sim.reset(q0, np.zeros(C.NV))
    for _ in range(500):
        s = drake_sim.state()
        drake_sim.step(60.0 * (q0[7:] - s.qpos[7:]) - 3.0 * s.qvel[6:], 0.002)
    s = drake_sim.state()
    forces = drake_sim.foot_forces()
    assert abs(forces.sum() - C.TOTAL_MASS * 9.81) < 0.05 * C.TOTAL_MASS * 9.81
    feet_z = feet_world_from_qpos(s.qpos)[:, 2]
    np.testing.assert_allclose(feet_z, C.FOOT_RADIUS, atol=2e-3)
    assert not drake_sim.body_ground_contact()
