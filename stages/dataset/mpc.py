"""Single-rigid-body convex MPC (thesis 3.1, stage 2), a sparse QP solved with OSQP.

State x = (roll, pitch, yaw, com position (world, m), angular velocity (world, rad/s), com velocity
(world, m/s)), 12 values; input u = ground-reaction forces of the four feet (world, N), 12 values.
Dynamics, yaw-linearised and discretised with forward Euler (step ``dt``)::

    rpy'   = Rz(yaw0)^T w            (small roll/pitch; yaw0 = current yaw)
    p'     = v
    w'     = I_w^-1 sum_i r_i x f_i  (I_w = Rz(yaw_k) I_b Rz(yaw_k)^T with the reference yaw of stage k,
                                       r_i = foothold_i - reference com of stage k)
    v'     = sum_i f_i / m + g

Constraints: a 4-sided friction pyramid and 0 <= f_z <= f_max for feet in contact, f = 0 for swing feet.
Cost: sum_k (x_k - xref_k)^T Q (x_k - xref_k) + (u_k - uref_k)^T R (u_k - uref_k), where uref_k shares the
weight equally among the stance feet (m g / n_stance vertically). Regularising towards that rather than
towards zero matters: with ``u^T R u`` two-foot support costs twice four-foot support, and the optimum
lets the body sag during trot.

The QP keeps one sparsity pattern for every solve (swing feet are bounded to zero rather than removed),
so OSQP is set up once and then only updated (values, bounds) and warm-started.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from stages.robot.rotations import rot_z

GRAVITY = 9.81
NX = 12
NU = 12


@dataclass(frozen=True)
class MpcParams:
    horizon: int = 20  # stages
    dt: float = 0.01  # s per stage
    mu: float = 0.5  # friction coefficient of the pyramid
    f_max: float = 180.0  # N, per foot
    q_weights: tuple[float, ...] = (40.0, 40.0, 20.0, 2.0, 2.0, 100.0, 0.5, 0.5, 1.0, 10.0, 10.0, 1.0)
    r_weight: float = 1e-5
    eps: float = 1e-4  # OSQP absolute and relative tolerance
    max_iter: int = 400


def _skew(r: np.ndarray) -> np.ndarray:
    """[..., 3] -> [..., 3, 3] cross-product matrices."""
    z = np.zeros(r.shape[:-1])
    return np.stack(
        [
            np.stack([z, -r[..., 2], r[..., 1]], -1),
            np.stack([r[..., 2], z, -r[..., 0]], -1),
            np.stack([-r[..., 1], r[..., 0], z], -1),
        ],
        -2,
    )


@dataclass
class MpcSolution:
    forces: np.ndarray  # [N, 4, 3] N, world
    states: np.ndarray  # [N, 12] predicted x_1..x_N
    status: str
    iterations: int
    solve_time: float  # s (OSQP's own)


@dataclass
class SrbdMpc:
    params: MpcParams
    mass: float
    inertia_body: np.ndarray  # [3, 3] about the com, base frame
    _solver: object = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        N, dt = self.params.horizon, self.params.dt
        self.nz = N * (NX + NU)
        rows, cols, self._const_vals = [], [], []
        self._var_slices: dict[str, slice] = {}

        def add(r, c, v):
            start = len(rows)
            rows.extend(np.ravel(r).tolist())
            cols.extend(np.ravel(c).tolist())
            self._const_vals.extend(np.broadcast_to(v, np.shape(r)).ravel().tolist())
            return slice(start, len(rows))

        xi = lambda k: k * NX  # x_{k+1} columns for k = 0..N-1  # noqa: E731
        ui = lambda k: N * NX + k * NU  # noqa: E731
        self._yaw_slices, self._b_slices = [], []
        for k in range(N):
            r0 = k * NX
            add(r0 + np.arange(NX), xi(k) + np.arange(NX), 1.0)  # x_{k+1}
            if k > 0:  # -A x_k
                add(r0 + np.arange(NX), xi(k - 1) + np.arange(NX), -1.0)
                rr, cc = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
                self._yaw_slices.append(add(r0 + rr, xi(k - 1) + 6 + cc, 0.0))  # -dt Rz^T (filled per solve)
                add(r0 + 3 + np.arange(3), xi(k - 1) + 9 + np.arange(3), -dt)
            rr, cc = np.meshgrid(np.arange(3), np.arange(NU), indexing="ij")
            self._b_slices.append(add(r0 + 6 + rr, ui(k) + cc, 0.0))  # -dt I_w^-1 [r_i]x (filled per solve)
            for f in range(4):
                add(r0 + 9 + np.arange(3), ui(k) + 3 * f + np.arange(3), -dt / self.mass)
        n_eq = N * NX
        mu = self.params.mu
        pyramid = np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], float)
        for k in range(N):
            for f in range(4):
                r0 = n_eq + (k * 4 + f) * 4
                rr, cc = np.meshgrid(np.arange(4), np.arange(3), indexing="ij")
                add(r0 + rr, ui(k) + 3 * f + cc, pyramid)
        n_fr = N * 16
        add(n_eq + n_fr + np.arange(N * NU), N * NX + np.arange(N * NU), 1.0)
        self.n_rows = n_eq + n_fr + N * NU
        self.n_eq, self.n_fr = n_eq, n_fr
        self._const_vals = np.asarray(self._const_vals)
        order = sp.coo_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(self.n_rows, self.nz))
        csc = order.tocsc()
        csc.sort_indices()
        self._perm = csc.data.astype(int) - 1
        placeholder = np.where(self._const_vals == 0.0, 1.0, self._const_vals)  # keep every entry structural
        self._A = sp.csc_matrix((placeholder[self._perm], csc.indices, csc.indptr), shape=csc.shape)
        qd = np.tile(np.asarray(self.params.q_weights, float), N)
        self._qdiag = qd
        P = sp.diags(np.concatenate([qd, np.full(N * NU, self.params.r_weight)])).tocsc()
        self._l = np.zeros(self.n_rows)
        self._u = np.zeros(self.n_rows)
        self._l[n_eq : n_eq + n_fr] = -np.inf
        self._solver = osqp.OSQP()
        self._solver.setup(
            P, np.zeros(self.nz), self._A, self._l, self._u, verbose=False, warm_starting=True,
            polishing=False, eps_abs=self.params.eps, eps_rel=self.params.eps, max_iter=self.params.max_iter,
            adaptive_rho=True, check_termination=5,
        )
        self._inv_ib = np.linalg.inv(self.inertia_body)
        self._last = None

    def solve(self, x0: np.ndarray, xref: np.ndarray, contact: np.ndarray, r: np.ndarray) -> MpcSolution:
        """x0 [12]; xref [N, 12] (stages 1..N); contact [N, 4] bool (stages 0..N-1); r [N, 4, 3] foot minus com
        (world, m) per stage."""
        p = self.params
        N, dt = p.horizon, p.dt
        vals = self._const_vals.copy()
        Rz0 = rot_z(x0[2])
        for sl in self._yaw_slices:
            vals[sl] = (-dt * Rz0.T).ravel()
        Rk = rot_z(xref[:, 2])  # [N, 3, 3]
        inv_iw = Rk @ self._inv_ib @ np.transpose(Rk, (0, 2, 1))  # [N, 3, 3]
        blocks = np.einsum("kab,kfbc->kafc", inv_iw, _skew(r)).reshape(N, 3, NU)  # [N, 3, 12]
        for k, sl in enumerate(self._b_slices):
            vals[sl] = (-dt * blocks[k]).ravel()
        A0 = np.eye(NX)
        A0[0:3, 6:9] = dt * Rz0.T
        A0[3:6, 9:12] = dt * np.eye(3)
        c = np.zeros(NX)
        c[11] = -GRAVITY * dt
        beq = np.tile(c, N)
        beq[:NX] += A0 @ x0
        lo, hi = self._l, self._u
        lo[: self.n_eq] = beq
        hi[: self.n_eq] = beq
        cb = np.repeat(contact.astype(float), 3, axis=1)  # [N, 12]
        fmax = p.f_max * cb
        is_z = np.tile([0.0, 0.0, 1.0], 4)[None]
        lo[self.n_eq + self.n_fr :] = (-fmax * (1 - is_z)).ravel()
        hi[self.n_eq + self.n_fr :] = fmax.ravel()
        uref = self._initial_guess(x0, xref, contact)[N * NX :]
        q = np.concatenate([-(self._qdiag * xref.ravel()), -p.r_weight * uref])
        self._solver.update(q=q, l=lo, u=hi, Ax=vals[self._perm])
        if self._last is None:
            self._solver.warm_start(x=self._initial_guess(x0, xref, contact))
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        z = res.x
        if z is None or not np.all(np.isfinite(z)):
            z = self._initial_guess(x0, xref, contact)
            self._last = None
        else:
            self._last = z
        return MpcSolution(
            forces=z[N * NX :].reshape(N, 4, 3),
            states=z[: N * NX].reshape(N, NX),
            status=status,
            iterations=int(res.info.iter),
            solve_time=float(res.info.solve_time),
        )

    def _initial_guess(self, x0: np.ndarray, xref: np.ndarray, contact: np.ndarray) -> np.ndarray:
        n = np.maximum(contact.sum(1, keepdims=True), 1)
        f = np.zeros((self.params.horizon, 4, 3))
        f[..., 2] = contact * self.mass * GRAVITY / n
        return np.concatenate([xref.ravel(), f.ravel()])
