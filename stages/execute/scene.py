"""The simulation scene for execute: the menagerie Go2 scene plus a scenario's obstacles, step
obstacles and goals, built with ``mujoco.MjSpec`` (no XML editing).

- Obstacles (circles -> cylinders, rectangles -> boxes, 0.4 m tall) are physical: the robot collides with
  them, and every robot-obstacle contact counts as a collision in the metrics. A moving obstacle (a shape
  with a ``motion``, :mod:`stages.motion`) is the geom of a mocap body, which the simulation moves to where
  the motion is at the simulated time before every physics step (:func:`place_obstacles`); it is as
  physical as a static one, and pushes the robot when it walks into it.
- Step obstacles ("holes": don't step here) are thin red patches drawn on the floor that nothing collides
  with; a foot in contact inside one counts as a step-obstacle contact (checked geometrically).
- Goals are green discs (visual only).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

OBSTACLE_HEIGHT = 0.4
OBSTACLE_RGBA = (0.75, 0.35, 0.25, 1.0)
STEP_RGBA = (0.85, 0.1, 0.1, 0.9)
GOAL_RGBA = (0.1, 0.8, 0.2, 0.6)


@dataclass(frozen=True)
class Circle:
    """``x``, ``y``: the centre (at t = 0 for a moving one); ``motion``: a stages.motion.Motion or None."""

    x: float
    y: float
    radius: float
    motion: Any = None


@dataclass(frozen=True)
class Rect:
    """Axis lengths ``size_x``, ``size_y`` (full side lengths, m) and yaw (rad) about the centre (at t = 0
    for a moving one, ``motion``: a stages.motion.Motion or None)."""

    x: float
    y: float
    size_x: float
    size_y: float
    yaw: float = 0.0
    motion: Any = None


@dataclass(frozen=True)
class SceneSpec:
    obstacles: tuple[Circle | Rect, ...] = ()
    step_obstacles: tuple[Circle | Rect, ...] = ()
    goals: tuple[tuple[float, float], ...] = ()
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def moving(self) -> list[int]:
        """Indices of the obstacles that move."""
        return [i for i, ob in enumerate(self.obstacles) if ob.motion is not None]

    @property
    def static_obstacles(self) -> tuple[Circle | Rect, ...]:
        return tuple(ob for ob in self.obstacles if ob.motion is None)


def centre_at(shape: Circle | Rect, t: Any) -> np.ndarray:
    """Where the shape's centre is at time(s) t [...] -> [..., 2]."""
    from stages.motion import position

    return position(shape.motion, (shape.x, shape.y), t)


def at_time(shape: Circle | Rect, t: float) -> Circle | Rect:
    """The shape where it is at time ``t`` (static: itself), without its motion."""
    if shape.motion is None:
        return shape
    x, y = centre_at(shape, float(t))
    return replace(shape, x=float(x), y=float(y), motion=None)


def obstacle_tracks(scene: SceneSpec, times: Any) -> np.ndarray:
    """Centres [N, M, 2] of the M moving obstacles (:attr:`SceneSpec.moving` order) at times [N] (s)."""
    t = np.asarray(times, float)
    return np.stack([centre_at(scene.obstacles[i], t) for i in scene.moving], 1) if scene.moving else np.zeros((len(t), 0, 2))


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def build_model(scene: SceneSpec, entry: str = "scene"):
    """Compile the Go2 scene with the scenario's geometry. Returns (MjModel, geom ids of obstacles)."""
    import mujoco

    from stages.robot.model import load_mj_spec

    spec = load_mj_spec(entry)
    world = spec.worldbody
    for i, ob in enumerate(scene.obstacles):
        pos, quat = [ob.x, ob.y, OBSTACLE_HEIGHT / 2], _yaw_quat(ob.yaw) if isinstance(ob, Rect) else [1.0, 0, 0, 0]
        parent = world
        if ob.motion is not None:  # a mocap body at its t = 0 pose; the geom sits at the body's origin
            x0, y0 = centre_at(ob, 0.0)
            parent = world.add_body(name=f"obstacle_{i}_body", mocap=True, pos=[x0, y0, OBSTACLE_HEIGHT / 2], quat=quat)
            pos, quat = [0.0, 0.0, 0.0], [1.0, 0, 0, 0]
        if isinstance(ob, Circle):
            parent.add_geom(name=f"obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                            size=[ob.radius, OBSTACLE_HEIGHT / 2, 0], pos=pos, quat=quat, rgba=list(OBSTACLE_RGBA))
        else:
            parent.add_geom(name=f"obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=[ob.size_x / 2, ob.size_y / 2, OBSTACLE_HEIGHT / 2], pos=pos, quat=quat,
                            rgba=list(OBSTACLE_RGBA))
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


def mocap_ids(model, scene: SceneSpec) -> np.ndarray:
    """The mocap index of each moving obstacle (:attr:`SceneSpec.moving` order) in a model of
    :func:`build_model`."""
    return np.array([int(model.body(f"obstacle_{i}_body").mocapid[0]) for i in scene.moving], dtype=int)


def place_obstacles(data, scene: SceneSpec, ids: np.ndarray, t: float) -> None:
    """Move the mocap bodies of the moving obstacles (``ids``: :func:`mocap_ids`) to where they are at time t."""
    for k, i in enumerate(scene.moving):
        data.mocap_pos[ids[k], :2] = centre_at(scene.obstacles[i], t)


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
