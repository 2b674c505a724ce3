"""The simulation scene for execute: the menagerie Go2 scene plus a scenario's obstacles, step
obstacles and goals, built with ``mujoco.MjSpec`` (no XML editing).

- Obstacles (circles -> cylinders, rectangles -> boxes, 0.4 m tall) are physical: the robot collides with
  them, and every robot-obstacle contact counts as a collision in the metrics.
- Step obstacles ("holes": don't step here) are thin red patches drawn on the floor that nothing collides
  with; a foot in contact inside one counts as a step-obstacle contact (checked geometrically).
- Goals are green discs (visual only).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

OBSTACLE_HEIGHT = 0.4
OBSTACLE_RGBA = (0.75, 0.35, 0.25, 1.0)
STEP_RGBA = (0.85, 0.1, 0.1, 0.9)
GOAL_RGBA = (0.1, 0.8, 0.2, 0.6)


@dataclass(frozen=True)
class Circle:
    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class Rect:
    """Axis lengths ``size_x``, ``size_y`` (full side lengths, m) and yaw (rad) about the centre."""

    x: float
    y: float
    size_x: float
    size_y: float
    yaw: float = 0.0


@dataclass(frozen=True)
class SceneSpec:
    obstacles: tuple[Circle | Rect, ...] = ()
    step_obstacles: tuple[Circle | Rect, ...] = ()
    goals: tuple[tuple[float, float], ...] = ()
    extras: dict[str, Any] = field(default_factory=dict)


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def build_model(scene: SceneSpec, entry: str = "scene"):
    """Compile the Go2 scene with the scenario's geometry. Returns (MjModel, geom ids of obstacles)."""
    import mujoco

    from stages.robot.model import load_mj_spec

    spec = load_mj_spec(entry)
    world = spec.worldbody
    for i, ob in enumerate(scene.obstacles):
        if isinstance(ob, Circle):
            world.add_geom(name=f"obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                           size=[ob.radius, OBSTACLE_HEIGHT / 2, 0], pos=[ob.x, ob.y, OBSTACLE_HEIGHT / 2],
                           rgba=list(OBSTACLE_RGBA))
        else:
            world.add_geom(name=f"obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                           size=[ob.size_x / 2, ob.size_y / 2, OBSTACLE_HEIGHT / 2],
                           pos=[ob.x, ob.y, OBSTACLE_HEIGHT / 2], quat=_yaw_quat(ob.yaw), rgba=list(OBSTACLE_RGBA))
    for i, ob in enumerate(scene.step_obstacles):
        common = dict(contype=0, conaffinity=0, group=1, rgba=list(STEP_RGBA))
        if isinstance(ob, Circle):
            world.add_geom(name=f"step_obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                           size=[ob.radius, 0.0005, 0], pos=[ob.x, ob.y, 0.0006], **common)
        else:
            world.add_geom(name=f"step_obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                           size=[ob.size_x / 2, ob.size_y / 2, 0.0005], pos=[ob.x, ob.y, 0.0006],
                           quat=_yaw_quat(ob.yaw), **common)
    for i, (gx, gy) in enumerate(scene.goals):
        world.add_geom(name=f"goal_{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.08, 0.0005, 0],
                       pos=[gx, gy, 0.0008], contype=0, conaffinity=0, group=1, rgba=list(GOAL_RGBA))
    model = spec.compile()
    obstacle_ids = np.array([model.geom(f"obstacle_{i}").id for i in range(len(scene.obstacles))], dtype=int)
    return model, obstacle_ids


def inside(shape: Circle | Rect, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether points xy [..., 2] lie inside the shape (grown by ``margin``)."""
    xy = np.asarray(xy, dtype=float)
    if isinstance(shape, Circle):
        return np.linalg.norm(xy - [shape.x, shape.y], axis=-1) <= shape.radius + margin
    return np.all(np.abs(rect_local(shape, xy)) <= np.array([shape.size_x, shape.size_y]) / 2 + margin, axis=-1)


def rect_local(shape: Rect, xy: np.ndarray) -> np.ndarray:
    """Points xy [..., 2] in the rectangle's own frame (centre at 0, sides along the axes)."""
    c, s = np.cos(shape.yaw), np.sin(shape.yaw)
    d = np.asarray(xy, dtype=float) - [shape.x, shape.y]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def robot_obstacle_contact_bodies(model, data, obstacle_ids: np.ndarray) -> np.ndarray:
    """Robot body ids of the active contacts between a robot geom and an obstacle geom (one per contact)."""
    if len(obstacle_ids) == 0 or data.ncon == 0:
        return np.zeros(0, int)
    g1 = data.contact.geom1[: data.ncon]
    g2 = data.contact.geom2[: data.ncon]
    is_obstacle = np.zeros(model.ngeom, bool)  # a lookup table: np.isin sorts, 10x slower for these sizes
    is_obstacle[obstacle_ids] = True
    hit1 = is_obstacle[g1]
    hit2 = is_obstacle[g2]
    # an obstacle touching the floor is not a collision; keep contacts with a robot geom on the other side
    body = model.geom_bodyid[np.where(hit1, g2, g1)]
    return body[(hit1 | hit2) & (body != 0)]


def robot_obstacle_contacts(model, data, obstacle_ids: np.ndarray) -> int:
    """Number of active contacts between any robot geom and any obstacle geom."""
    return int(robot_obstacle_contact_bodies(model, data, obstacle_ids).size)
