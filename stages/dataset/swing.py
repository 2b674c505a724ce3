"""Swing-foot trajectories and Raibert-style footholds (thesis 3.1, stage 3).

Horizontal motion follows a smooth step s(x) = 3x^2 - 2x^3 from lift-off to the target; height rises
with one smooth step to ``height`` above the lift-off/target level at mid-swing and falls with a second
one (the MIT / DFKI construction). Positions m, velocities m/s, accelerations m/s^2, world frame.
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY = 9.81


def rz(yaw: float) -> np.ndarray:
    """[3, 3] rotation about z (fast scalar version of ``stages.robot.rotations.rot_z``)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rz2(yaw: float) -> np.ndarray:
    """[2, 2] planar rotation."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def smoothstep(x: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dx, d2s/dx2 of 3x^2 - 2x^3 on [0, 1] (clipped)."""
    x = np.clip(x, 0.0, 1.0)
    return 3 * x**2 - 2 * x**3, 6 * x - 6 * x**2, 6 - 12 * x


def swing_point(
    start: np.ndarray, target: np.ndarray, height: float, progress: float, duration: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired foot position, velocity and acceleration [3] at ``progress`` in [0, 1] of a swing of
    ``duration`` s from ``start`` [3] to ``target`` [3] with apex ``height`` m above the higher end."""
    s, ds, dds = smoothstep(progress)
    pos = start + (target - start) * s
    vel = (target - start) * ds / duration
    acc = (target - start) * dds / duration**2
    top = max(start[2], target[2]) + height
    if progress < 0.5:
        s2, ds2, dds2 = smoothstep(2 * progress)
        z0, z1 = start[2], top
    else:
        s2, ds2, dds2 = smoothstep(2 * progress - 1)
        z0, z1 = top, target[2]
    pos[2] = z0 + (z1 - z0) * s2
    vel[2] = (z1 - z0) * ds2 * 2 / duration
    acc[2] = (z1 - z0) * dds2 * 4 / duration**2
    return pos, vel, acc


def raibert_foothold(
    shoulder_body: np.ndarray,
    base_xy: np.ndarray,
    yaw: float,
    vel_world: np.ndarray,
    cmd: np.ndarray,
    time_to_touchdown: float,
    stance_time: float,
    *,
    k_vel: float = 0.03,
    max_offset: float = 0.15,
    ground_z: float = 0.0,
    foot_radius: float = 0.022,
) -> np.ndarray:
    """Foothold (foot-centre position, world, [3]) for one foot.

    The shoulder point ``shoulder_body`` [2] (base frame) is moved to where the base will be at touchdown
    under the command (vx, vy in the yaw frame, yaw rate), then offset by ``stance_time / 2 * v_cmd``
    (symmetric stance), ``k_vel * (v - v_cmd)`` (velocity feedback) and the centripetal term
    ``0.5 sqrt(h / g) v x w_cmd``; the offset from the shoulder is clipped to ``max_offset`` m.
    """
    dt = max(time_to_touchdown, 0.0)
    wz = cmd[2]
    yaw_mid = yaw + 0.5 * wz * dt
    v_cmd_w = rz2(yaw_mid) @ cmd[:2]
    base_td = base_xy + v_cmd_w * dt
    yaw_td = yaw + wz * dt
    R_td = rz2(yaw_td)
    shoulder = base_td + R_td @ shoulder_body
    v_cmd_td = R_td @ cmd[:2]
    v = vel_world[:2]
    h = cmd[3]
    offset = 0.5 * stance_time * v_cmd_td + k_vel * (v - v_cmd_td)
    offset += 0.5 * np.sqrt(h / GRAVITY) * np.array([v[1] * wz, -v[0] * wz])
    norm = np.linalg.norm(offset)
    if norm > max_offset:
        offset *= max_offset / norm
    return np.array([*(shoulder + offset), ground_z + foot_radius])
