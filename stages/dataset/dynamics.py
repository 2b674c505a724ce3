"""Rigid-body quantities the controller needs, computed with MuJoCo's model of the Go2 (``go2.xml``).

The controller is simulator-agnostic: whichever simulator runs (Drake or MuJoCo), its state is
converted to MuJoCo's convention and this module evaluates the mass matrix, bias forces and foot
Jacobians on a private ``MjData`` (contacts and constraints disabled, so only kinematics and dynamics).

State convention (also :class:`stages.dataset.sim.SimState`): ``qpos [19]`` = base position (world, m),
base quaternion (w, x, y, z), 12 joint angles in :data:`~stages.robot.constants.JOINT_NAMES` order;
``qvel [18]`` = base linear velocity (world, m/s), base angular velocity (body frame, rad/s), 12 joint
velocities (rad/s). Generalised forces follow ``qvel``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from stages.robot import constants
from stages.robot.model import load_mj_model


@dataclass
class RobotTerms:
    """Dynamics terms at one state (all world frame unless said otherwise).

    M [18, 18] mass matrix (incl. armature); h [18] bias minus passive forces (so M qdd + h = S^T tau + J^T f);
    J [4, 3, 18] foot-centre translational Jacobians; Jdqd [4, 3] Jdot @ qvel; feet [4, 3] foot centres, m;
    feet_vel [4, 3] m/s; R [3, 3] base rotation (body to world); com [3] whole-body centre of mass, m.
    """

    M: np.ndarray
    h: np.ndarray
    J: np.ndarray
    Jdqd: np.ndarray
    feet: np.ndarray
    feet_vel: np.ndarray
    R: np.ndarray
    com: np.ndarray


def _full_mass_matrix_function(mj, m, d):
    """``(m, d, dst) -> None`` writing the dense mass matrix, for either ``mj_fullM`` signature:
    newer MuJoCo ``mj_fullM(m, d, dst)``, older ``mj_fullM(m, dst, d.qM)``."""
    dst = np.zeros((m.nv, m.nv))
    mj.mj_forward(m, d)
    try:
        mj.mj_fullM(m, d, dst)
        return lambda m_, d_, out: mj.mj_fullM(m_, d_, out)
    except TypeError:
        return lambda m_, d_, out: mj.mj_fullM(m_, out, d_.qM)


class RobotDynamics:
    """MuJoCo-backed rigid-body terms for the Go2 (one instance per worker; not thread-safe)."""

    def __init__(self) -> None:
        self._mj = mujoco
        self.model = load_mj_model("go2")
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        self.data = mujoco.MjData(self.model)
        self.foot_geoms = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in constants.FOOT_GEOMS]
        self.calf_bodies = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in constants.CALF_BODIES]
        self.base_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, constants.BASE_BODY)
        self.mass = float(self.model.body_subtreemass[self.base_body])
        self._M = np.zeros((self.model.nv, self.model.nv))
        self._jac = np.zeros((3, self.model.nv))
        self._jacdot = np.zeros((3, self.model.nv))
        self.com_offset, self.inertia = self._nominal_srbd()
        self._full_m = _full_mass_matrix_function(mujoco, self.model, self.data)

    def _nominal_srbd(self) -> tuple[np.ndarray, np.ndarray]:
        """COM offset in the base frame [3] (m) and composite inertia about the COM in the base frame
        [3, 3] (kg m^2), at the default standing pose."""
        mj, m, d = self._mj, self.model, self.data
        d.qpos[:] = constants.STANDING_QPOS
        d.qpos[2] = 0.0
        d.qvel[:] = 0.0
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        com = d.subtree_com[self.base_body].copy()
        inertia = np.zeros((3, 3))
        for b in range(1, m.nbody):
            R = d.ximat[b].reshape(3, 3)
            Ib = R @ np.diag(m.body_inertia[b]) @ R.T
            r = d.xipos[b] - com
            inertia += Ib + m.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
        return com - d.qpos[:3], inertia

    def terms(self, qpos: np.ndarray, qvel: np.ndarray) -> RobotTerms:
        mj, m, d = self._mj, self.model, self.data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mj.mj_fwdPosition(m, d)
        mj.mj_fwdVelocity(m, d)
        self._full_m(m, d, self._M)
        J = np.zeros((4, 3, m.nv))
        Jdqd = np.zeros((4, 3))
        feet = d.geom_xpos[self.foot_geoms].copy()
        for i, (g, b) in enumerate(zip(self.foot_geoms, self.calf_bodies, strict=True)):
            mj.mj_jac(m, d, self._jac, None, d.geom_xpos[g], b)
            mj.mj_jacDot(m, d, self._jacdot, None, d.geom_xpos[g], b)
            J[i] = self._jac
            Jdqd[i] = self._jacdot @ qvel
        return RobotTerms(
            M=self._M.copy(),
            h=d.qfrc_bias - d.qfrc_passive,
            J=J,
            Jdqd=Jdqd,
            feet=feet,
            feet_vel=J @ qvel,
            R=d.xmat[self.base_body].reshape(3, 3).copy(),
            com=d.subtree_com[self.base_body].copy(),
        )

    def sole_velocities(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """World velocity [4, 3] (m/s) of the lowest point of each foot sphere, as a point of its calf.

        For a foot in contact this is the sliding velocity at the ground; the sphere centre additionally
        moves by rolling (radius x angular velocity), which foot-centre positions include."""
        mj, m, d = self._mj, self.model, self.data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        out = np.zeros((4, 3))
        for i, (g, b) in enumerate(zip(self.foot_geoms, self.calf_bodies, strict=True)):
            point = d.geom_xpos[g] - np.array([0.0, 0.0, constants.FOOT_RADIUS])
            mj.mj_jac(m, d, self._jac, None, point, b)
            out[i] = self._jac @ qvel
        return out
