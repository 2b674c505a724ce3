"""Simulator backends behind one small interface (thesis 3.1 uses Drake; CPU MuJoCo is the alternative).

Every backend exposes ``reset(qpos, qvel)``, ``step(tau, duration)`` (joint torques [12] N m in qpos
joint order, held constant for ``duration`` s), ``state() -> SimState`` in MuJoCo's convention (see
:mod:`stages.dataset.dynamics`), ``foot_forces() -> [4]`` normal contact forces on the feet (N) and
``body_ground_contact() -> bool`` (a non-foot robot geometry touches the ground), plus ``time_step``.

:class:`MujocoSim` runs menagerie ``scene.xml`` (torque motors, MuJoCo's default soft contacts, elliptic
cones, foot friction 0.8 against a floor of friction 1, feet with MuJoCo's default stiff impedance instead
of menagerie's soft one); the Drake backend is in
:mod:`stages.dataset.sim_drake`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from stages.robot import constants
from stages.robot.model import load_mj_model

BACKENDS = ("drake", "mujoco")
#: MuJoCo's default solver impedance, used for the feet instead of menagerie's soft one (see MujocoSim).
FOOT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)


@dataclass
class SimState:
    t: float  # s
    qpos: np.ndarray  # [19]
    qvel: np.ndarray  # [18]


class Simulator(Protocol):
    time_step: float

    def reset(self, qpos: np.ndarray, qvel: np.ndarray) -> None: ...

    def step(self, tau: np.ndarray, duration: float) -> None: ...

    def state(self) -> SimState: ...

    def foot_forces(self) -> np.ndarray: ...

    def body_ground_contact(self) -> bool: ...


class MujocoSim:
    """CPU MuJoCo simulation of menagerie ``scene.xml``."""

    def __init__(self, time_step: float = 0.001):
        self.model = load_mj_model("scene")
        self.model.opt.timestep = time_step
        self.time_step = time_step
        self.data = mujoco.MjData(self.model)
        name = lambda kind, n: mujoco.mj_name2id(self.model, kind, n)  # noqa: E731
        self.floor = name(mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.foot_geoms = np.array([name(mujoco.mjtObj.mjOBJ_GEOM, g) for g in constants.FOOT_GEOMS])
        self.qpos_adr = np.array([self.model.jnt_qposadr[name(mujoco.mjtObj.mjOBJ_JOINT, j)] for j in constants.JOINT_NAMES])
        assert np.all(self.qpos_adr == np.arange(7, 19)), "unexpected joint layout of scene.xml"
        # ctrl[a] drives the joint of actuator a
        act_joint = [self.model.actuator_trnid[a, 0] for a in range(self.model.nu)]
        self.act_to_joint = np.array([self.model.jnt_qposadr[j] - 7 for j in act_joint])
        # menagerie's feet are very soft (solimp 0.015 1 0.031: ~2 cm of penetration under the robot's
        # weight); use MuJoCo's default, stiff impedance so that feet in contact sit at the foot radius
        self.model.geom_solimp[self.foot_geoms] = FOOT_SOLIMP
        self._force = np.zeros(6)

    def reset(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def step(self, tau: np.ndarray, duration: float) -> None:
        self.data.ctrl[:] = np.asarray(tau)[self.act_to_joint]
        for _ in range(max(1, int(round(duration / self.time_step)))):
            mujoco.mj_step(self.model, self.data)

    def state(self) -> SimState:
        return SimState(float(self.data.time), self.data.qpos.copy(), self.data.qvel.copy())

    def foot_forces(self) -> np.ndarray:
        out = np.zeros(4)
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if self.floor not in (g1, g2):
                continue
            other = g2 if g1 == self.floor else g1
            hit = np.nonzero(self.foot_geoms == other)[0]
            if hit.size:
                mujoco.mj_contactForce(self.model, d, i, self._force)
                out[hit[0]] += self._force[0]
        return out

    def body_ground_contact(self) -> bool:
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if self.floor in (g1, g2):
                other = g2 if g1 == self.floor else g1
                if other not in self.foot_geoms and c.dist < 0:
                    return True
        return False


def make_simulator(backend: str, time_step: float) -> Simulator:
    if backend == "mujoco":
        return MujocoSim(time_step)
    if backend == "drake":
        from stages.dataset.sim_drake import DrakeSim  # imports pydrake: only for this backend

        return DrakeSim(time_step)
    raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
