"""Go2 constants. Joint order everywhere in gmmloco is the MuJoCo qpos order of menagerie ``go2.xml``:
FL, FR, RL, RR legs, each (hip, thigh, calf). Units: rad, N m, rad/s, m, kg.

Note: the menagerie *actuator* order of ``go2.xml`` / ``go2_mjx.xml`` is FR, FL, RR, RL; use
:data:`ACTUATOR_TO_JOINT` / :data:`JOINT_TO_ACTUATOR` (or look actuators up by name) when writing ``ctrl``.
"""

from __future__ import annotations

import numpy as np

ROBOT = "unitree_go2"
FEET: tuple[str, ...] = ("FL", "FR", "RL", "RR")
LEG_JOINTS: tuple[str, ...] = ("hip", "thigh", "calf")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}_joint" for leg in FEET for j in LEG_JOINTS)
#: MuJoCo body names of the base and of each calf (the foot sphere is a geom of the calf body).
BASE_BODY = "base"
CALF_BODIES: tuple[str, ...] = tuple(f"{leg}_calf" for leg in FEET)
#: Foot collision geoms (spheres) are named like the legs in menagerie go2.xml.
FOOT_GEOMS: tuple[str, ...] = FEET

NUM_JOINTS = 12
NQ = 19  # 7 free-joint positions (xyz, quaternion w x y z) + 12 joints
NV = 18

#: Default (home) pose of menagerie go2.xml: base height 0.27 m, joints (0, 0.9, -1.8) per leg.
DEFAULT_BASE_HEIGHT = 0.27
DEFAULT_JOINT_POS = np.array([0.0, 0.9, -1.8] * 4)

#: Joint position limits (menagerie go2.xml, same as the unitree_ros URDF).
_HIP = (-1.0472, 1.0472)
_FRONT_THIGH = (-1.5708, 3.4907)
_REAR_THIGH = (-0.5236, 4.5379)
_CALF = (-2.7227, -0.83776)
JOINT_LOWER = np.array([_HIP[0], _FRONT_THIGH[0], _CALF[0]] * 2 + [_HIP[0], _REAR_THIGH[0], _CALF[0]] * 2)
JOINT_UPPER = np.array([_HIP[1], _FRONT_THIGH[1], _CALF[1]] * 2 + [_HIP[1], _REAR_THIGH[1], _CALF[1]] * 2)
#: Torque limits (menagerie motor ctrlrange): hip and thigh 23.7, knee 45.43 N m.
TORQUE_LIMITS = np.array([23.7, 23.7, 45.43] * 4)
#: Joint speed limits (unitree_ros URDF hip/thigh 30.1; knee 15.7 as in the DFKI Go2 URDF), rad/s.
VELOCITY_LIMITS = np.array([30.1, 30.1, 15.7] * 4)

#: Kinematic chain (base frame, m). Hip joint axis x, thigh and calf axes y; all body frames unrotated.
HIP_OFFSETS = np.array([[0.1934, 0.0465, 0.0], [0.1934, -0.0465, 0.0], [-0.1934, 0.0465, 0.0], [-0.1934, -0.0465, 0.0]])
THIGH_OFFSETS = np.array([[0.0, 0.0955, 0.0], [0.0, -0.0955, 0.0], [0.0, 0.0955, 0.0], [0.0, -0.0955, 0.0]])
CALF_OFFSET = np.array([0.0, 0.0, -0.213])
#: Foot sphere centre in the calf frame (menagerie ``foot`` geom class).
FOOT_OFFSET = np.array([-0.002, 0.0, -0.213])
FOOT_RADIUS = 0.022
THIGH_LENGTH = 0.213
CALF_LENGTH = 0.213

#: Total mass of menagerie go2.xml (sum of link masses), kg, and the base link mass.
TOTAL_MASS = 15.206
BASE_MASS = 6.921

#: Actuator order of menagerie go2.xml / go2_mjx.xml: FR, FL, RR, RL legs.
ACTUATOR_LEGS: tuple[str, ...] = ("FR", "FL", "RR", "RL")
ACTUATOR_TO_JOINT = np.array([3 * FEET.index(leg) + j for leg in ACTUATOR_LEGS for j in range(3)])
JOINT_TO_ACTUATOR = np.argsort(ACTUATOR_TO_JOINT)

#: Simulation and dataset rates.
CONTROL_DT = 0.02  # 50 Hz: dataset, VAEs, policy

STANDING_QPOS = np.concatenate([[0.0, 0.0, DEFAULT_BASE_HEIGHT, 1.0, 0.0, 0.0, 0.0], DEFAULT_JOINT_POS])
