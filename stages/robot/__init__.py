"""Unitree Go2: constants, model loading (mujoco-menagerie), kinematics and trajectory representations."""

from stages.robot import constants
from stages.robot.constants import FEET, FOOT_RADIUS, JOINT_NAMES

__all__ = ["constants", "FEET", "FOOT_RADIUS", "JOINT_NAMES"]
