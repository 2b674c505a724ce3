"""Whole-body controller QP (thesis 3.1, stage 4): tracks the MPC forces, the swing-foot trajectories and
a base task, and returns joint torques within the Go2 limits.

Decision variables x = (qdd [18] in MuJoCo's qvel convention, f [12] foot forces, world, N).

Constraints::

    M[:6] qdd + h[:6] = J[:, :6]^T f              floating-base rows of the equations of motion
    -tau_max <= M[6:] qdd + h[6:] - J[:, 6:]^T f <= tau_max     joint torques (the actuated rows)
    |f_x|, |f_y| <= mu f_z,  0 <= f_z <= f_max     stance feet;  f = 0 for swing feet

Cost (weights in :class:`WbcParams`)::

    w_force ||f - f_mpc||^2 + w_swing sum_swing ||J_i qdd + Jdot_i qd - a_i||^2
    + w_stance sum_stance ||J_i qdd + Jdot_i qd + k_stance v_i||^2 + w_base ||a_base(qdd) - a_base_des||^2
    + w_reg ||qdd||^2

The torques are tau = M[6:] qdd + h[6:] - J[:, 6:]^T f (N m, qpos joint order). One OSQP instance with a
dense fixed pattern (30 variables, 46 rows) is set up once and then updated and warm-started.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from stages.dataset.dynamics import RobotTerms
from stages.robot import constants as C

NV = 18
NF = 12
NXV = NV + NF


@dataclass(frozen=True)
class WbcParams:
    w_force: float = 1.0
    w_swing: float = 300.0
    w_stance: float = 1000.0
    w_base: float = 20.0
    w_reg: float = 1e-4
    k_stance: float = 10.0  # 1/s, damping of stance-foot velocity
    mu: float = 0.6
    f_max: float = 250.0  # N
    eps: float = 1e-5
    max_iter: int = 200


@dataclass
class WbcResult:
    tau: np.ndarray  # [12] N m
    qdd: np.ndarray  # [18]
    forces: np.ndarray  # [4, 3] N
    status: str


class WholeBodyController:
    def __init__(self, params: WbcParams, torque_limits: np.ndarray = C.TORQUE_LIMITS):
        import osqp

        self.p = params
        self.tau_max = np.asarray(torque_limits, float)
        mu = params.mu
        self.n_rows = 6 + 12 + 16 + 12
        Ai = np.ones((self.n_rows, NXV))
        self._A_pattern = sp.csc_matrix(Ai)
        self._A_pattern.sort_indices()
        cols_, rows_ = np.nonzero(np.tril(np.ones((NXV, NXV))))  # (col, row) pairs in column-major order
        self._triu_rows, self._triu_cols = rows_, cols_
        P = sp.csc_matrix(np.triu(np.ones((NXV, NXV))))
        P.sort_indices()
        # friction rows (constant)
        self._fric = np.zeros((16, NXV))
        pyr = np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], float)
        for f in range(4):
            self._fric[4 * f : 4 * f + 4, NV + 3 * f : NV + 3 * f + 3] = pyr
        self._bound = np.zeros((12, NXV))
        self._bound[:, NV:] = np.eye(12)
        self._solver = osqp.OSQP()
        self._solver.setup(
            P, np.zeros(NXV), self._A_pattern, -np.ones(self.n_rows), np.ones(self.n_rows), verbose=False,
            warm_starting=True, polishing=False, eps_abs=params.eps, eps_rel=params.eps,
            max_iter=params.max_iter, adaptive_rho=True,
        )
        self._first = True

    @staticmethod
    def _csc_data(dense: np.ndarray) -> np.ndarray:
        return dense.ravel(order="F")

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
        (world, m/s^2, PD terms included; ignored for stance feet); base_acc [6] desired base linear (world) and
        angular (world) acceleration."""
        p = self.p
        M, h, J, Jdqd = terms.M, terms.h, terms.J, terms.Jdqd
        Jc = J.reshape(12, NV)
        # --- cost
        H = np.zeros((NXV, NXV))
        g = np.zeros(NXV)
        # force tracking
        H[NV:, NV:] += p.w_force * np.eye(NF)
        g[NV:] -= p.w_force * f_mpc.ravel()
        for i in range(4):
            Ai = np.zeros((3, NXV))
            Ai[:, :NV] = J[i]
            if contact[i]:
                bi = -p.k_stance * terms.feet_vel[i] - Jdqd[i]
                w = p.w_stance
            else:
                bi = swing_acc[i] - Jdqd[i]
                w = p.w_swing
            H += w * Ai.T @ Ai
            g -= w * Ai.T @ bi
        # base task: linear accel = qdd[0:3]; angular accel (world) = R qdd[3:6]
        Ab = np.zeros((6, NXV))
        Ab[0:3, 0:3] = np.eye(3)
        Ab[3:6, 3:6] = terms.R
        H += p.w_base * Ab.T @ Ab
        g -= p.w_base * Ab.T @ base_acc
        H[:NV, :NV] += p.w_reg * np.eye(NV)
        H[NV:, NV:] += 1e-6 * np.eye(NF)
        # --- constraints
        A = np.zeros((self.n_rows, NXV))
        lo = np.zeros(self.n_rows)
        hi = np.zeros(self.n_rows)
        A[0:6, :NV] = M[:6]
        A[0:6, NV:] = -Jc[:, :6].T
        lo[0:6] = hi[0:6] = -h[:6]
        A[6:18, :NV] = M[6:]
        A[6:18, NV:] = -Jc[:, 6:].T
        lo[6:18] = -self.tau_max - h[6:]
        hi[6:18] = self.tau_max - h[6:]
        A[18:34] = self._fric
        lo[18:34] = -np.inf
        hi[18:34] = 0.0
        A[34:46] = self._bound
        cb = np.repeat(contact.astype(float), 3)
        fmax = p.f_max * cb
        is_z = np.tile([0.0, 0.0, 1.0], 4)
        lo[34:46] = -fmax * (1 - is_z)
        hi[34:46] = fmax
        Px = H[self._triu_rows, self._triu_cols]  # upper triangle, CSC order
        self._solver.update(Px=Px, q=g, Ax=self._csc_data(A), l=lo, u=hi)
        if self._first:
            x0 = np.zeros(NXV)
            x0[NV:] = f_mpc.ravel()
            self._solver.warm_start(x=x0)
            self._first = False
        res = self._solver.solve()
        x = res.x
        status = str(res.info.status)
        if x is None or not np.all(np.isfinite(x)):
            x = np.zeros(NXV)
            x[NV:] = f_mpc.ravel()
            self._first = True
        qdd, f = x[:NV], x[NV:]
        tau = M[6:] @ qdd + h[6:] - Jc[:, 6:].T @ f
        tau = np.clip(tau, -self.tau_max, self.tau_max)
        return WbcResult(tau=tau, qdd=qdd, forces=f.reshape(4, 3), status=status)
