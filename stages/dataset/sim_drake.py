"""Drake simulation of the Go2 (the default backend of gen-dataset, as in thesis 3.1).

A discrete ``MultibodyPlant`` (time step 1 ms by default, as in Drake and the DFKI stack) built from the
explicit URDF of :mod:`stages.dataset.drake_model` (not Drake's MJCF parser; see DESIGN.md), with a
ground half-space at z = 0. Contact parameters (documented here, used everywhere):

- contact model: point contact (the robot has no hydroelastic properties), discrete approximation
  ``lagged`` (Drake's recommendation; TAMSI is deprecated);
- compliance from Drake's ``penetration_allowance`` = 1e-3 m (Drake picks point stiffness/damping from it
  and the robot mass), ``stiction_tolerance`` = 1e-4 m/s;
- Coulomb friction 0.8 on every robot geometry and the ground (combined 0.8);
- robot-robot collisions are filtered out (only robot-ground contact).

State conversion: Drake's floating base positions are (quaternion w x y z, position) and its velocities
(world angular, world linear); :meth:`state` and :meth:`reset` use MuJoCo's convention (see
:mod:`stages.dataset.dynamics`). This module imports pydrake; :func:`stages.dataset.sim.make_simulator`
imports it only for the Drake backend.
"""

from __future__ import annotations

import logging

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, HalfSpace
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from stages.dataset.drake_model import FRICTION, go2_urdf_path
from stages.dataset.sim import SimState
from stages.robot import constants
from stages.robot.rotations import quat_to_matrix

PENETRATION_ALLOWANCE = 1e-3
STICTION_TOLERANCE = 1e-4
DISCRETE_APPROXIMATION = "lagged"


class DrakeSim:
    def __init__(self, time_step: float = 0.001):
        self.time_step = time_step
        builder = DiagramBuilder()
        config = MultibodyPlantConfig(
            time_step=time_step,
            contact_model="point",
            discrete_contact_approximation=DISCRETE_APPROXIMATION,
            penetration_allowance=PENETRATION_ALLOWANCE,
            stiction_tolerance=STICTION_TOLERANCE,
        )
        plant, scene_graph = AddMultibodyPlant(config, builder)
        (robot,) = Parser(plant).AddModels(str(go2_urdf_path()))
        self.ground_id = plant.RegisterCollisionGeometry(
            plant.world_body(), RigidTransform(), HalfSpace(), "ground", CoulombFriction(FRICTION, FRICTION)
        )
        plant.Finalize()
        robot_geoms = []
        for b in plant.GetBodyIndices(robot):
            robot_geoms += plant.GetCollisionGeometriesForBody(plant.get_body(b))
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(robot_geoms))
        )
        self.plant, self.scene_graph = plant, scene_graph
        self.diagram = builder.Build()
        drake_log = logging.getLogger("drake")
        level = drake_log.level
        drake_log.setLevel(logging.ERROR)  # "half spaces are not supported for deformable contact": irrelevant
        try:
            self.simulator = Simulator(self.diagram)  # (the warning comes with the first context)
        finally:
            drake_log.setLevel(level)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.base = plant.GetBodyByName(constants.BASE_BODY)
        inspector = scene_graph.model_inspector()
        self.foot_ids = []
        for leg, calf in zip(constants.FOOT_GEOMS, constants.CALF_BODIES, strict=True):
            ids = [g for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(calf))
                   if inspector.GetName(g).split("::")[-1] == leg]
            if len(ids) != 1:
                raise RuntimeError(f"Drake model: foot geometry {leg} not found on {calf}")
            self.foot_ids.append(ids[0])
        self._foot_index = {g: i for i, g in enumerate(self.foot_ids)}
        self.q_idx = np.array([plant.GetJointByName(j).position_start() for j in constants.JOINT_NAMES])
        self.v_idx = np.array([plant.GetJointByName(j).velocity_start() for j in constants.JOINT_NAMES])
        act_joints = [plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices(robot)]
        self.act_to_joint = np.array([constants.JOINT_NAMES.index(n) for n in act_joints])
        self._actuation = plant.get_actuation_input_port()
        self._contacts = plant.get_contact_results_output_port()
        self.simulator.Initialize()

    def reset(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        plant, ctx = self.plant, self.plant_context
        self.context.SetTime(0.0)
        q = np.zeros(plant.num_positions())
        v = np.zeros(plant.num_velocities())
        q[0:4] = qpos[3:7] / np.linalg.norm(qpos[3:7])
        q[4:7] = qpos[0:3]
        q[self.q_idx] = qpos[7:19]
        R = quat_to_matrix(qpos[3:7])
        v[0:3] = R @ qvel[3:6]
        v[3:6] = qvel[0:3]
        v[self.v_idx] = qvel[6:18]
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        self._actuation.FixValue(ctx, np.zeros(plant.num_actuators()))
        self.simulator.Initialize()

    def step(self, tau: np.ndarray, duration: float) -> None:
        self._actuation.FixValue(self.plant_context, np.asarray(tau, float)[self.act_to_joint])
        self.simulator.AdvanceTo(self.context.get_time() + duration)

    def state(self):
        q = self.plant.GetPositions(self.plant_context)
        v = self.plant.GetVelocities(self.plant_context)
        quat = q[0:4] / np.linalg.norm(q[0:4])
        R = quat_to_matrix(quat)
        qpos = np.concatenate([q[4:7], quat, q[self.q_idx]])
        qvel = np.concatenate([v[3:6], R.T @ v[0:3], v[self.v_idx]])
        return SimState(float(self.context.get_time()), qpos, qvel)

    def _contact_pairs(self):
        results = self._contacts.Eval(self.plant_context)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            pair = info.point_pair()
            yield pair.id_A, pair.id_B, info.contact_force()

    def foot_forces(self) -> np.ndarray:
        out = np.zeros(4)
        for a, b, force in self._contact_pairs():
            other = b if a == self.ground_id else a if b == self.ground_id else None
            if other in self._foot_index:
                out[self._foot_index[other]] += abs(force[2])
        return out

    def body_ground_contact(self) -> bool:
        for a, b, _force in self._contact_pairs():
            other = b if a == self.ground_id else a if b == self.ground_id else None
            if other is not None and other not in self._foot_index:
                return True
        return False
