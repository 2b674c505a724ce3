"""Whole-body controller QP (thesis 3.1, stage 4): tracks the MPC forces, the swing-foot trajectories and
a base task, and returns joint torques within the Go2 limits.

Formulation (a reduced TSID: joint accelerations are eliminated so the QP is over the 12 foot forces).
With qdd = (a_b [6], qdd_j [12]) in MuJoCo's qvel convention and foot Jacobians J_i = (J_i^b, J_ii):

1. Foot tasks are met exactly: swing feet follow the desired acceleration ``a_i`` (swing trajectory + PD),
   stance feet ``a_i = -k_stance v_i`` (no slip); leg i's joints then have
   ``qdd_i = J_ii^-1 (a_i - Jdot_i qd - J_i^b a_b)``, i.e. ``qdd_j = G a_b + g``.
2. The floating-base rows of the equations of motion make the base acceleration affine in the forces:
   ``(M_bb + M_bj G) a_b = J^bT f - h_b - M_bj g``  ->  ``a_b = A_f f + a_0``;
   and so are the joint torques: ``tau = M_jb a_b + M_jj qdd_j + h_j - J^jT f = T_f f + tau_0``.

QP over f [12] (world, N)::

    min  w_force ||f - f_mpc||^2 + w_base ||B (A_f f + a_0) - a_des||^2 + w_reg ||f||^2
    s.t. -tau_max <= T_f f + tau_0 <= tau_max                     (Go2 torque limits)
         |f_x|, |f_y| <= mu f_z,  0 <= f_z <= f_max  (stance),  f = 0  (swing)

where B maps a_b to (world linear, world angular) base acceleration. Solved with OSQP (set up once with a
dense pattern, then updated and warm-started). If the torque limits make it infeasible, it is solved again
without them and the torques are clipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from stages.dataset.dynamics import RobotTerms
from stages.robot import constants

NF = 12


@dataclass(frozen=True)
class WbcParams:
    w_force: float = 1.0
    w_base: float = 0.05
    w_reg: float = 1e-6
    k_stance: float = 10.0  # 1/s, damping of stance-foot velocity
    mu: float = 0.6
    f_max: float = 250.0  # N
    eps: float = 1e-4  # OSQP absolute and relative tolerance
    max_iter: int = 200


@dataclass
class WbcResult:
    tau: np.ndarray  # [12] N m, qpos joint order
    qdd: np.ndarray  # [18]
    forces: np.ndarray  # [4, 3] N
    status: str


class WholeBodyController:
    def __init__(self, params: WbcParams, torque_limits: np.ndarray = constants.TORQUE_LIMITS):
        self.p = params
        self.tau_max = np.asarray(torque_limits, float)
        mu = params.mu
        self.n_rows = 12 + 16 + 12
        cols_, rows_ = np.nonzero(np.tril(np.ones((NF, NF))))  # upper triangle in column-major order
        self._triu_rows, self._triu_cols = rows_, cols_
        self._A_const = np.zeros((self.n_rows, NF))
        pyr = np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], float)
        for f in range(4):
            self._A_const[12 + 4 * f : 16 + 4 * f, 3 * f : 3 * f + 3] = pyr
        self._A_const[28:40] = np.eye(NF)
        self._solver = osqp.OSQP()
        self._solver.setup(
            sp.csc_matrix(np.triu(np.ones((NF, NF)))), np.zeros(NF), sp.csc_matrix(np.ones((self.n_rows, NF))),
            -np.ones(self.n_rows), np.ones(self.n_rows), verbose=False, warm_starting=True, polishing=False,
            eps_abs=params.eps, eps_rel=params.eps, max_iter=params.max_iter, adaptive_rho=True, check_termination=5,
        )
        self._first = True

    def solve(
        self,
        terms: RobotTerms,
        qvel: np.ndarray,
        contact: np.ndarray,
        f_mpc: np.ndarray,
        swing_acc: np.ndarray,
        base_acc: np.ndarray,
    ) -> WbcResult:
        """contact [4] bool (planned stance); f_mpc [4, 3] N; swing_acc [4, 3] desired swing-foot accelerations
        (world, m/s^2, PD terms included; ignored for stance feet); base_acc [6] desired base linear (world)
        and angular (world) acceleration."""
        p = self.p
        M, h, J, Jdqd = terms.M, terms.h, terms.J, terms.Jdqd
        a_feet = np.where(contact[:, None], -p.k_stance * terms.feet_vel, swing_acc)  # [4, 3]
        Jb = J[:, :, :6]  # [4, 3, 6]
        G = np.zeros((12, 6))
        g = np.zeros(12)
        for i in range(4):
            Jii_inv = np.linalg.inv(J[i, :, 6 + 3 * i : 9 + 3 * i])
            G[3 * i : 3 * i + 3] = -Jii_inv @ Jb[i]
            g[3 * i : 3 * i + 3] = Jii_inv @ (a_feet[i] - Jdqd[i])
        JbT = Jb.reshape(12, 6).T  # [6, 12]
        Jj = J.reshape(12, 18)[:, 6:]  # [12, 12]
        Mbb, Mbj, Mjb, Mjj = M[:6, :6], M[:6, 6:], M[6:, :6], M[6:, 6:]
        K = np.linalg.inv(Mbb + Mbj @ G)
        Af = K @ JbT
        a0 = -K @ (h[:6] + Mbj @ g)
        W = Mjb + Mjj @ G
        Tf = W @ Af - Jj.T
        tau0 = W @ a0 + Mjj @ g + h[6:]
        B = np.zeros((6, 6))
        B[:3, :3] = np.eye(3)
        B[3:, 3:] = terms.R
        BA = B @ Af
        H = p.w_force * np.eye(NF) + p.w_base * BA.T @ BA + p.w_reg * np.eye(NF)
        q = -p.w_force * f_mpc.ravel() + p.w_base * BA.T @ (B @ a0 - base_acc)
        A = self._A_const.copy()
        A[:12] = Tf
        lo = np.empty(self.n_rows)
        hi = np.empty(self.n_rows)
        lo[:12] = -self.tau_max - tau0
        hi[:12] = self.tau_max - tau0
        lo[12:28], hi[12:28] = -np.inf, 0.0
        fmax = p.f_max * np.repeat(contact.astype(float), 3)
        is_z = np.tile([0.0, 0.0, 1.0], 4)
        lo[28:], hi[28:] = -fmax * (1 - is_z), fmax
        self._solver.update(Px=H[self._triu_rows, self._triu_cols], q=q, Ax=A.ravel(order="F"), l=lo, u=hi)
        if self._first:
            self._solver.warm_start(x=f_mpc.ravel())
            self._first = False
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        f = res.x
        if f is None or not np.all(np.isfinite(f)) or not status.startswith("solved"):
            # torque limits infeasible (or a solver failure): drop them, then clip the torques
            lo[:12], hi[:12] = -np.inf, np.inf
            self._solver.update(l=lo, u=hi)
            res = self._solver.solve(raise_error=False)
            f = res.x if res.x is not None and np.all(np.isfinite(res.x)) else f_mpc.ravel() * np.repeat(contact, 3)
            status = "relaxed:" + str(res.info.status)
            self._first = True
        a_b = Af @ f + a0
        qdd = np.concatenate([a_b, G @ a_b + g])
        tau = np.clip(Tf @ f + tau0, -self.tau_max, self.tau_max)
        return WbcResult(tau=tau, qdd=qdd, forces=f.reshape(4, 3), status=status)
