"""The locomotion controller: gait sequencer -> SRBD MPC -> swing legs -> WBC (thesis 3.1).

Simulator-agnostic: :meth:`LocomotionController.step` takes the time, the state in MuJoCo's convention
(see :mod:`stages.dataset.dynamics`) and the command (vx, vy in the yaw frame m/s, yaw rate rad/s, base
height m) and returns joint torques [12] (N m, qpos joint order). The MPC runs at ``mpc_rate`` Hz inside
the control loop; the WBC runs every call (the caller's control rate, 500 Hz by default).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stages.dataset.dynamics import RobotDynamics
from stages.dataset.gait import GaitParams, TrotGait
from stages.dataset.mpc import MpcParams, SrbdMpc
from stages.dataset.swing import raibert_foothold, rz, swing_point
from stages.dataset.wbc import WbcParams, WholeBodyController
from stages.robot.rotations import matrix_to_rpy, rot_z, wrap_angle

#: Shoulder points (base frame, m): hip x, hip y + thigh offset.
SHOULDERS = np.array([[0.1934, 0.142], [0.1934, -0.142], [-0.1934, 0.142], [-0.1934, -0.142]])


@dataclass(frozen=True)
class ControllerParams:
    mpc_rate: float = 100.0  # Hz
    swing_height: float = 0.07  # m
    swing_kp: float = 600.0  # 1/s^2
    swing_kd: float = 40.0  # 1/s
    swing_touchdown_depth: float = 0.005  # m below the ground the swing target ends (firm touchdown)
    base_kp: tuple[float, float, float] = (0.0, 0.0, 100.0)  # xyz position gains (only z)
    base_kd: tuple[float, float, float] = (10.0, 10.0, 20.0)
    rot_kp: tuple[float, float, float] = (150.0, 150.0, 0.0)
    rot_kd: tuple[float, float, float] = (20.0, 20.0, 10.0)
    raibert_k: float = 0.03
    ref_max_yaw_error: float = 0.15  # rad, the integrated yaw reference stays this close to the base yaw
    gait: GaitParams = field(default_factory=GaitParams)
    mpc: MpcParams = field(default_factory=MpcParams)
    wbc: WbcParams = field(default_factory=WbcParams)


@dataclass
class ControllerInfo:
    """Diagnostics of the last step."""

    contact_plan: np.ndarray
    mpc_status: str = ""
    wbc_status: str = ""
    mpc_iterations: int = 0


class LocomotionController:
    def __init__(self, params: ControllerParams | None = None, dynamics: RobotDynamics | None = None):
        self.p = params or ControllerParams()
        self.dyn = dynamics or RobotDynamics()
        self.mpc = SrbdMpc(self.p.mpc, self.dyn.mass, self.dyn.inertia)
        self.wbc = WholeBodyController(self.p.wbc)
        self.gait = TrotGait(self.p.gait)
        self._next_mpc = 0.0
        self._mpc_t = 0.0
        self._mpc_forces = np.zeros((self.p.mpc.horizon, 4, 3))
        self._mpc_forces[..., 2] = self.dyn.mass * 9.81 / 4
        self._prev_contact = np.ones(4, bool)
        self._liftoff = np.zeros((4, 3))
        self._target = np.zeros((4, 3))
        self._swing_dur = np.full(4, self.p.gait.swing_time)
        self.info = ControllerInfo(contact_plan=np.ones(4, bool))
        self._ref_yaw = 0.0
        self._t_prev: float | None = None

    def reset(self, t: float) -> None:
        self.gait = TrotGait(self.p.gait, t0=t)
        self._next_mpc = t
        self._prev_contact = np.ones(4, bool)
        self._t_prev = None

    def _update_reference(self, t: float, yaw: float, cmd: np.ndarray) -> None:
        """Integrate the commanded yaw rate into a yaw reference that the MPC tracks (removes the
        steady-state yaw-rate lag), clamped to ``ref_max_yaw_error`` from the actual yaw."""
        if self._t_prev is None:
            self._ref_yaw = yaw
        else:
            self._ref_yaw += cmd[2] * (t - self._t_prev)
        self._t_prev = t
        m = self.p.ref_max_yaw_error
        self._ref_yaw = yaw + float(np.clip(wrap_angle(self._ref_yaw - yaw), -m, m))

    # ------------------------------------------------------------------------------------------
    def _foothold(self, f: int, t: float, t_td: float, base_xy, yaw, vel, cmd) -> np.ndarray:
        target = raibert_foothold(
            SHOULDERS[f], base_xy, yaw, vel, cmd, t_td - t, self.gait.stance_time(cmd), k_vel=self.p.raibert_k
        )
        target[2] -= self.p.swing_touchdown_depth
        return target

    def step(self, t: float, qpos: np.ndarray, qvel: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        p = self.p
        cmd = np.asarray(cmd, float)
        terms = self.dyn.terms(qpos, qvel)
        R = terms.R
        rpy = matrix_to_rpy(R)
        yaw = float(rpy[2])
        pos = qpos[0:3]
        vel = qvel[0:3]
        omega = R @ qvel[3:6]
        self._update_reference(t, yaw, cmd)
        self.gait.advance(t, cmd)
        contact = self.gait.contact_now()
        phase = self.gait.swing_phase(t)
        t_td = self.gait.next_touchdown(t, cmd)
        # --- swing bookkeeping
        for f in range(4):
            if self._prev_contact[f] and not contact[f]:
                self._liftoff[f] = terms.feet[f]
                self._swing_dur[f] = self.gait.seg_dur
            if not contact[f] and phase[f] <= 0.5:
                self._target[f] = self._foothold(f, t, t_td[f], pos[:2], yaw, vel, cmd)
        self._prev_contact = contact.copy()
        # --- MPC
        if t >= self._next_mpc - 1e-9:
            self._run_mpc(t, terms, pos, rpy, omega, vel, cmd, contact, t_td)
            self._mpc_t = t
            self._next_mpc = t + 1.0 / p.mpc_rate
        k = min(int((t - self._mpc_t) / p.mpc.dt + 1e-9), p.mpc.horizon - 1)
        f_mpc = self._mpc_forces[k]
        # --- swing accelerations
        swing_acc = np.zeros((4, 3))
        for f in range(4):
            if not contact[f]:
                pd, vd, ad = swing_point(self._liftoff[f], self._target[f], p.swing_height, phase[f], self._swing_dur[f])
                swing_acc[f] = ad + p.swing_kp * (pd - terms.feet[f]) + p.swing_kd * (vd - terms.feet_vel[f])
        # --- base task
        v_ref = np.zeros(3)
        Rz = rz(yaw)
        v_ref[:2] = Rz[:2, :2] @ cmd[:2]
        base_acc = np.zeros(6)
        kp, kd = np.asarray(p.base_kp), np.asarray(p.base_kd)
        base_acc[:3] = kd * (v_ref - vel)
        base_acc[2] += kp[2] * (cmd[3] - pos[2])
        rot_err = Rz @ np.array([-rpy[0], -rpy[1], 0.0])  # roll/pitch error, world frame
        kp_rot = (Rz * np.asarray(p.rot_kp)) @ Rz.T
        kd_rot = (Rz * np.asarray(p.rot_kd)) @ Rz.T
        base_acc[3:] = kp_rot @ rot_err + kd_rot @ (np.array([0, 0, cmd[2]]) - omega)
        res = self.wbc.solve(terms, qvel, contact, f_mpc, swing_acc, base_acc)
        self.info = ControllerInfo(contact_plan=contact, mpc_status=self.info.mpc_status, wbc_status=res.status,
                                   mpc_iterations=self.info.mpc_iterations)
        return res.tau

    def _run_mpc(self, t, terms, pos, rpy, omega, vel, cmd, contact_now, t_td) -> None:
        p = self.p
        N, dt = p.mpc.horizon, p.mpc.dt
        com = terms.com
        com_vel = vel + np.cross(omega, com - pos)
        yaw = float(rpy[2])
        x0 = np.concatenate([rpy, com, omega, com_vel])
        tk = dt * np.arange(1, N + 1)
        yaw_k = yaw + float(wrap_angle(self._ref_yaw - yaw)) + cmd[2] * tk
        vref = np.einsum("kij,j->ki", rot_z(yaw_k)[:, :2, :2], cmd[:2])
        xref = np.zeros((N, 12))
        xref[:, 2] = yaw_k
        # the reference com xy starts at the current com and follows the commanded velocity
        xref[:, 3:5] = com[:2] + np.cumsum(vref, 0) * dt
        xref[:, 5] = cmd[3] + self.dyn.com_offset[2]
        xref[:, 8] = cmd[2]
        xref[:, 9:11] = vref
        times = t + dt * np.arange(N)
        contact = self.gait.contacts_at(times, cmd)
        lift = self.gait.next_liftoff(t, cmd)
        feet_k = np.zeros((N, 4, 3))
        for f in range(4):
            if contact_now[f]:
                future = self._foothold(f, t, t_td[f], pos[:2], yaw, vel, cmd)
                stay = times < lift[f] - 1e-9
                feet_k[:, f] = np.where(stay[:, None], terms.feet[f], future)
            else:
                feet_k[:, f] = self._target[f]
        com_k = np.concatenate([com[None], xref[:-1, 3:6]], 0)
        sol = self.mpc.solve(x0, xref, contact, feet_k - com_k[:, None, :])
        self._mpc_forces = sol.forces
        self.info.mpc_status = sol.status
        self.info.mpc_iterations = sol.iterations

