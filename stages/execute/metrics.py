"""Per-run metrics of an executed plan: tracking errors, goals, falls, collisions, step-obstacle contacts.

Goals of a sequence are reached in order (the active goal moves on when the base enters its tolerance,
and after the last it wraps around to the first), so a run's reach events say it all: ``goals_visited``
(distinct goals reached) of ``goals_total``, complete ``laps`` of the sequence, and ``wrap_around_goals``,
the goals reached again after the last complete lap (the slalom robot back at its first goal after all
six: "6/6, laps 1 (+1 wrap-around)"). ``goals_reached`` counts the reach events, wrap-arounds included
(7 there).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from stages.execute.scene import SceneSpec, inside
from stages.robot import constants
from stages.robot.rotations import quat_conj, quat_mul, quat_to_matrix, rpy_to_matrix, rpy_to_quat


def tracking_errors(
    base_pos: np.ndarray,
    base_quat: np.ndarray,
    feet_pos: np.ndarray,
    ref_base_pos: np.ndarray,
    ref_base_rpy: np.ndarray,
    ref_feet_pos: np.ndarray,
) -> dict[str, np.ndarray]:
    """Per-step errors [T]: base xy (m), base angle (rad, geodesic), feet in the base frame (m, mean of 4).

    Executed: base_pos [T,3], base_quat [T,4] (w,x,y,z), feet_pos [T,4,3] world. Reference likewise with rpy.
    """
    xy = np.linalg.norm(base_pos[:, :2] - ref_base_pos[:, :2], axis=-1)
    q_ref = rpy_to_quat(ref_base_rpy)
    dq = quat_mul(quat_conj(base_quat / np.linalg.norm(base_quat, axis=-1, keepdims=True)), q_ref)
    angle = 2 * np.arctan2(np.linalg.norm(dq[:, 1:], axis=-1), np.abs(dq[:, 0]))
    R = quat_to_matrix(base_quat)
    R_ref = rpy_to_matrix(ref_base_rpy)
    fb = np.einsum("tji,tfj->tfi", R, feet_pos - base_pos[:, None])
    fb_ref = np.einsum("tji,tfj->tfi", R_ref, ref_feet_pos - ref_base_pos[:, None])
    feet = np.linalg.norm(fb - fb_ref, axis=-1).mean(-1)
    return {"base_pos_err_m": xy, "base_angle_err_rad": angle, "feet_err_m": feet}


def in_step_obstacle(scene: SceneSpec, feet_pos: np.ndarray) -> np.ndarray:
    """Whether each foot lies inside any step obstacle: feet_pos [T,4,3] -> bool [T,4]."""
    hit = np.zeros(feet_pos.shape[:-1], bool)
    for shape in scene.step_obstacles:
        hit |= inside(shape, feet_pos[..., :2])
    return hit


def base_obstacle_distance(scene: SceneSpec, base_pos: np.ndarray, time: np.ndarray) -> np.ndarray:
    """Per step [T], the distance (m, negative inside) of the base centre to the nearest obstacle, each
    where it is at that step's time (moving obstacles: their motion); inf without obstacles. The robot's
    body reaches about 0.35 m ahead of the base centre and 0.16 m to the side (the contacts in the
    ``collisions`` metric are the physical test; this says how close a run came)."""
    from stages.execute.scene import Circle, centre_at
    from stages.geometry import circle_distance, rect_distance

    xy = np.asarray(base_pos, float)[:, :2]
    out = np.full(len(xy), np.inf)
    for ob in scene.obstacles:
        c = centre_at(ob, np.asarray(time, float))  # [T, 2]
        rel = xy - c  # the shape at the origin, the base relative to it
        d = (circle_distance(rel, (0.0, 0.0), ob.radius) if isinstance(ob, Circle)
             else rect_distance(rel, (0.0, 0.0), (ob.size_x, ob.size_y), ob.yaw))
        out = np.minimum(out, d)
    return out


def touching(feet_pos: np.ndarray) -> np.ndarray:
    """Whether each foot touches the (flat, z = 0) floor: its sphere centre is lower than the foot radius,
    i.e. MuJoCo has a foot-floor contact (the menagerie feet carry no contact margin). feet_pos [T,4,3]
    -> bool [T,4]. The policy's contact label (centre below radius + ``env.contact_height``, 1 cm) also
    counts a foot up to 1 cm above the floor as in contact: at lift-off and touchdown a foot passing a
    hole's edge in the air is "in contact" by the label, and the label is what the hole metric used before
    (kept as ``step_obstacle_near_contacts``)."""
    return np.asarray(feet_pos)[..., 2] < constants.FOOT_RADIUS


def hole_contacts(scene: SceneSpec, feet_pos: np.ndarray) -> np.ndarray:
    """bool [T,4]: the foot touches the floor at a point inside a step obstacle (on flat ground the
    sphere's contact point lies under its centre). feet_pos [T,4,3] world."""
    return in_step_obstacle(scene, feet_pos) & touching(feet_pos)


def step_obstacle_contacts(scene: SceneSpec, feet_pos: np.ndarray, contact: np.ndarray) -> int:
    """Number of (step, foot) pairs with the foot in contact inside a step obstacle. feet_pos [T,4,3];
    ``contact`` [T,4] says which feet count as in contact (:func:`touching` for the run metric)."""
    return int(np.sum(in_step_obstacle(scene, feet_pos) & contact.astype(bool)))


def contact_events(per_step_counts: np.ndarray) -> int:
    """Number of distinct collision events (runs of consecutive steps with contact)."""
    c = np.asarray(per_step_counts) > 0
    return int(np.sum(c[1:] & ~c[:-1]) + (1 if len(c) and c[0] else 0))


def fell(base_pos: np.ndarray, base_quat: np.ndarray, min_height: float = 0.12) -> bool:
    """A fall: the base below ``min_height`` or tilted more than 60 degrees at any step."""
    up_z = quat_to_matrix(base_quat)[:, 2, 2]
    return bool(np.any(base_pos[:, 2] < min_height) or np.any(up_z < 0.5))


def goal_laps(reaches: int, total: int) -> tuple[int, int]:
    """(complete laps of a ``total``-goal sequence, goals reached again after the last complete lap) from
    the run's ``reaches`` reach events, which come in sequence order. Before the first lap is complete
    nothing has wrapped around: (0, 0)."""
    if total <= 0:
        return 0, 0
    laps, extra = divmod(int(reaches), int(total))
    return laps, (extra if laps else 0)


def goals_text(m: Mapping[str, Any]) -> str:
    """``6/6, laps 1 (+1 wrap-around)``: a run's goals visited of its goals, its laps and wrap-around reaches
    (metrics as :func:`stages.execute.run.compute_metrics` names them; records written before ``laps``
    existed, or whose ``laps`` is None, get theirs from ``goals_reached``)."""
    total = int(m.get("goals_total") or 0)
    if not total:
        return "no goals"
    if m.get("laps") is not None:
        laps, wrap = int(m["laps"]), int(m.get("wrap_around_goals") or 0)
    else:  # a record of before
        laps, wrap = goal_laps(int(m.get("goals_reached") or 0), total)
    return f"{int(m['goals_visited'])}/{total}, laps {laps}" + (f" (+{wrap} wrap-around)" if wrap else "")
