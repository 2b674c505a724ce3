"""Planner reward terms (thesis 3.4.1-3.4.4, 3.4.6), their default weights and tolerances.

Each term is a small named function ``r_<name>(d, start, task, static) -> scalar`` of one decoded
sample ``d`` (:class:`stages.vae.api.Decoded`: rel [T, 22], abs [T steps], latents, aux), the start
state and the runtime :class:`Task`; the planner's log density is ``sum_k w_k r_k`` (Algorithm 2,
line 5) with the weights in ``task.weights``. Penalties are <= 0; the two velocity regularisers are
in [0, 1] (Eq. 33). Everything numeric in :class:`Task` (weights, tolerances, goals, obstacles, the
start state, an old MPC reference) is a traced runtime input: changing it never recompiles. What is
static (:class:`RewardStatic`): the VAE kind, the ellipsoid exponents/weights and the array shapes
(horizon, obstacle capacities).

Time indexing: decoded step k is k + 1 control steps after the current one, so with T steps the
mid goal is checked at index T/2 - 1 (half the horizon ahead) and the end goal at T - 1.

Moving obstacles: the plan's current step is at time ``task.t0`` (s, the run's simulated time), so step k
is at t0 + (k + 1) dt, and the obstacle terms and :func:`violations` compare its points with the obstacles
where they are then (:func:`stages.plan.obstacles.at_times`: centre + velocity x time). Holes are static.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax.numpy as jnp
import numpy as np
from flax import struct

from stages.plan.navigation import GoalField, field_distance
from stages.plan.obstacles import Obstacles, at_times, inside, margin_penalty, potential
from stages.robot.constants import CONTROL_DT, FOOT_RADIUS
from stages.robot.representation import CONTACT, FEET, VEL_XY, YAW_RATE, AbsTrajectory
from stages.robot.rotations import wrap_angle

#: Table A.12 (+ three the table does not list, our choice: goal_angle_end, match_old_ref_abs and
#: step_obs_margin_feet, which the plan config applies in the polish only; see r_step_obs_margin_feet), except
#: goal_pos_mid: 6e4 (Table A.12: 1e4; ours since 2026-12-18): the end goal is pulled by goal_pos_end
#: plus goal_pos_end_steps (1e4 + 1e3 x 30.5 steps, about 4e4), the mid goal only by its one step, and at
#: 1e4 the 6 s plans cut past it 0.1-0.3 m away (docs/history.md).
DEFAULT_WEIGHTS: dict[str, float] = {
    "z_in_range": 1.0e4,
    "indbias_contact": 9.0,
    "indbias_slip": 9.0e6,
    "indbias_footz": 9.0e4,
    "reg_base_angular_z_vel": 10.0,
    "reg_base_linear_xy_vel": 10.0,
    "spline_dphase_in_range": 1.0e4,
    "spline_start_rel": 5.0e4,
    "spline_start_abs": 5.0e5,
    "goal_pos_end": 1.0e4,
    "goal_pos_mid": 6.0e4,
    "goal_pos_end_steps": 1.0e3,
    "goal_angle_end": 1.0e4,
    "obs_avoid_feet": 1.0e4,
    "obs_avoid_additional": 2.0e4,
    "obs_avoid_base": 1.0e4,
    "step_obs_avoid_feet": 1.3e4,
    "step_obs_margin_feet": 1.0e4,
    "match_old_ref_abs": 1.0e4,
}
REWARD_NAMES: tuple[str, ...] = tuple(DEFAULT_WEIGHTS)
#: terms that are not computed at all while their configured weight is 0
OPTIONAL_TERMS: tuple[str, ...] = ("step_obs_margin_feet",)
#: the Task obstacle set a term looks at: without any (a padded capacity of 0) it is 0 for every plan
TERM_OBSTACLES: dict[str, str] = {"step_obs_margin_feet": "step_obstacles"}


def term_is_void(name: str, task: Task) -> bool:
    """Whether a term is 0 for every plan of this task by its shapes alone (static under jit)."""
    field = TERM_OBSTACLES.get(name)
    return field is not None and sum(getattr(task, field).capacity) == 0


def term_active(name: str, task: Task) -> Any:
    """Whether a term can be non-zero for this task (traced bool []): its obstacle set holds a real shape."""
    field = TERM_OBSTACLES.get(name)
    if field is None:
        return jnp.bool_(True)
    obs = getattr(task, field)
    return (jnp.sum(obs.circle_mask) + jnp.sum(obs.rect_mask)) > 0
SPLINE_TERMS: tuple[str, ...] = ("spline_dphase_in_range", "spline_start_rel", "spline_start_abs")
#: The "common" rewards of the thesis's evaluation (4.3.1): all but the spline-specific ones.
COMMON_TERMS: tuple[str, ...] = tuple(n for n in REWARD_NAMES if n not in SPLINE_TERMS)

#: Tables A.10 and A.11 (scalars; runtime). step_obs_circle_tol is not in the tables: our choice.
DEFAULT_TOLERANCES: dict[str, float] = {
    "contact_max_total": 0.01,
    "slip_max_step": 1.0e-4,  # in the unit below
    "slip_speed_scale": 1.0,  # feet xy speed unit: 1 = m per control step (default), 50 = m/s; see r_indbias_slip
    "slip_max_total": 5.0e-4,
    "footz_max_step": 0.02,  # m
    "footz_max_total": 1.0e-6,
    "z_max_autoregressive": 3.0,
    "z_max_spline": 3.5,
    "delta_lin": 0.4,  # m (rad for the angle goal)
    "goal_end_steps_frac": 0.2,
    "obs_circle_tol": 0.1,  # m
    "obs_rect_tol": 0.25,
    "step_obs_circle_tol": 0.1,
    "step_obs_rect_tol": 0.15,
    "step_obs_margin": 0.06,  # m: the clearance from a hole's edge that r_step_obs_margin_feet asks of a foot in contact
    "foot_radius": FOOT_RADIUS,  # m
}

#: Table A.11 collision points (base frame, m): 8 around the base, one "knee" offset per foot.
DEFAULT_BASE_POINTS: tuple[tuple[float, float], ...] = (
    (-0.25, -0.16), (0.05, -0.16), (0.35, -0.16), (-0.25, 0.16), (0.05, 0.16), (0.35, 0.16), (-0.25, 0.0), (0.35, 0.0),
)
DEFAULT_KNEE_OFFSET: tuple[float, float] = (-0.175, 0.0)


@dataclasses.dataclass(frozen=True)
class RewardStatic:
    """Compile-time reward settings (Table A.11 ellipsoids; hashable)."""

    kind: str = "autoregressive"  # selects z_max; the spline terms need the spline aux keys
    obs_rect_ells_expos: tuple[int, ...] = (2, 4, 6)
    obs_rect_ells_weights: tuple[float, ...] = (1.0, 1.0, 3.0)
    step_obs_rect_ells_expos: tuple[int, ...] = (2, 4)
    step_obs_rect_ells_weights: tuple[float, ...] = (1.0, 1.0)
    dt: float = CONTROL_DT
    # terms not computed (valued 0): an optional term whose configured weight is 0 costs nothing
    # (stages.plan.stage.planner_spec), and a polish-only term is left out of the GMMVI run
    skip: tuple[str, ...] = ()


@struct.dataclass
class Task:
    """Runtime task parameters (all float32 arrays; a pytree).

    weights/tol: dicts over :data:`REWARD_NAMES` / :data:`DEFAULT_TOLERANCES` keys (scalars).
    goal_mid, goal_end [2] m (world xy); goal_yaw [] rad; *_active [] 0/1.
    obstacles / step_obstacles: :class:`Obstacles`. base_points [8, 2], knee_offset [2] (base frame, m).
    old_ref: AbsTrajectory of T steps aligned with the new plan's steps; old_ref_mask [T] (which steps
    the match-old-reference reward compares; all 0 = off).
    goal_field: path distance to the end goal (:mod:`stages.plan.navigation`); when active, the end-goal
    rewards use it instead of the straight-line error.
    t0 [] s: the time of the plan's current step (moving obstacles are where they are at t0 + (k + 1) dt
    at step k; 0 for an open-loop plan).
    """

    weights: dict
    tol: dict
    goal_mid: Any
    goal_mid_active: Any
    goal_end: Any
    goal_end_active: Any
    goal_yaw: Any
    goal_yaw_active: Any
    obstacles: Obstacles
    step_obstacles: Obstacles
    base_points: Any
    knee_offset: Any
    old_ref: AbsTrajectory
    old_ref_mask: Any
    goal_field: GoalField
    t0: Any = np.float32(0.0)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


def safe_norm(x: Any, axis: int = -1) -> Any:
    """Euclidean norm with a finite gradient at 0."""
    return jnp.sqrt(jnp.sum(x * x, axis) + 1e-12)


def huber(a: Any, delta: Any) -> Any:
    """Eq. 35: a^2 / (2 delta) inside |a| < delta, |a| - delta/2 outside."""
    absa = jnp.abs(a)
    return jnp.where(absa < delta, a * a / (2.0 * delta), absa - 0.5 * delta)


def feet_velocity(d: Any, start: Any, dt: float) -> Any:
    """World feet velocities [T, 4, 3] m/s by backward differences, step 0 from the start state."""
    feet = d.abs.feet_pos
    prev = jnp.concatenate([jnp.asarray(start.feet_pos)[None], feet[:-1]], 0)
    return (feet - prev) / dt


def collision_points(d: Any, task: Task) -> tuple[Any, Any, Any]:
    """(base [T, 1, 2], feet [T, 4, 2], additional [T, 12, 2]) world xy points (Eq. 41)."""
    base_xy = d.abs.base_pos[:, :2]
    yaw = d.abs.base_rpy[:, 2]
    c, s = jnp.cos(yaw)[:, None], jnp.sin(yaw)[:, None]  # elementwise rotation (see obstacles._local)
    px, py = task.base_points[:, 0], task.base_points[:, 1]
    box = base_xy[:, None] + jnp.stack([c * px - s * py, s * px + c * py], -1)
    kx, ky = task.knee_offset[0], task.knee_offset[1]
    feet_xy = d.abs.feet_pos[..., :2]
    knees = feet_xy + jnp.stack([c * kx - s * ky, s * kx + c * ky], -1)
    return base_xy[:, None], feet_xy, jnp.concatenate([box, knees], 1)


# ----------------------------------------------------------------------------------------------
# base task (3.4.1)
# ----------------------------------------------------------------------------------------------


def r_z_in_range(d, start, task, static):
    """Eq. 31: -(1/D) ||max(|z~| - z_max, 0)||^2 over the Cartesian latents."""
    z_max = task.tol[f"z_max_{static.kind}"]
    return -jnp.mean(jnp.maximum(jnp.abs(d.latents) - z_max, 0.0) ** 2)


def r_indbias_contact(d, start, task, static):
    """Eq. 32: contacts that are not clearly 0 or 1, mean c(1 - c) above a tolerance."""
    c = d.abs.contact
    return -jnp.maximum(jnp.mean(c * (1.0 - c)) - task.tol["contact_max_total"], 0.0)


def r_indbias_slip(d, start, task, static):
    """Eq. 32: xy speed of feet in contact above s_slip_max_step, mean above s_slip_max_total.

    The speed is the feet xy displacement per control step times ``slip_speed_scale``. Table A.10
    labels s_slip_max_step in m/s, but with the Table A.12 weight (9e6) a speed in m/s makes even the
    dataset's own stance slip (~0.02 m/s) cost ~1e5, ten times a 1 m goal miss, and plans stand
    still; per-step displacement (scale 1, our default) balances the weights as the thesis's results
    need. Set ``tolerances.slip_speed_scale=50`` for m/s."""
    speed = safe_norm(feet_velocity(d, start, 1.0)[..., :2]) * task.tol["slip_speed_scale"]
    v = jnp.mean(d.abs.contact * jnp.maximum(speed - task.tol["slip_max_step"], 0.0))
    return -jnp.maximum(v - task.tol["slip_max_total"], 0.0)


def r_indbias_footz(d, start, task, static):
    """Eq. 32: feet in contact above the flat ground (foot centre at r_foot) by more than s_footz_max_step."""
    h = d.abs.feet_pos[..., 2] - task.tol["foot_radius"] - task.tol["footz_max_step"]
    v = jnp.mean(d.abs.contact * jnp.maximum(h, 0.0))
    return -jnp.maximum(v - task.tol["footz_max_total"], 0.0)


def r_reg_base_angular_z_vel(d, start, task, static):
    """Eq. 33: mean exp(-yaw_rate^2)."""
    return jnp.mean(jnp.exp(-d.rel[:, YAW_RATE] ** 2))


def r_reg_base_linear_xy_vel(d, start, task, static):
    """Eq. 33: mean over steps of (exp(-vx^2) + exp(-vy^2)) / 2 (yaw-frame base velocity)."""
    return jnp.mean(jnp.exp(-d.rel[:, VEL_XY] ** 2))


# ----------------------------------------------------------------------------------------------
# spline VAE terms (3.4.1); zero for models without the spline aux outputs
# ----------------------------------------------------------------------------------------------


def r_spline_dphase_in_range(d, start, task, static):
    """Eq. 34: phase velocity outside mean +- 3 std (dataset z-score statistics)."""
    if "dphase" not in d.aux:
        return jnp.zeros(())
    dev = jnp.abs(d.aux["dphase"] - d.aux["dphase_mean"]) - 3.0 * d.aux["dphase_std"]
    return -jnp.mean(jnp.maximum(dev, 0.0) ** 2)


def r_spline_start_rel(d, start, task, static):
    """Sum of 2-norm errors of the model's current step vs the start state: base xy velocity, yaw rate,
    feet in the base frame (12 values), contacts."""
    if "start_rel" not in d.aux:
        return jnp.zeros(())
    e = d.aux["start_rel"] - jnp.asarray(start.rel)
    return -(safe_norm(e[VEL_XY]) + jnp.abs(e[YAW_RATE]) + safe_norm(e[FEET]) + safe_norm(e[CONTACT]))


def r_spline_start_abs(d, start, task, static):
    """Sum of 2-norm errors of the model's current step vs the start state: base roll/pitch/yaw
    (yaw wrapped), base position, world feet positions (12 values)."""
    if "start_abs" not in d.aux:
        return jnp.zeros(())
    s = d.aux["start_abs"]
    drot = jnp.asarray(s.base_rpy).reshape(3) - jnp.asarray(start.base_rpy)
    drot = drot.at[2].set(wrap_angle(drot[2]))
    dpos = jnp.asarray(s.base_pos).reshape(3) - jnp.asarray(start.base_pos)
    dfeet = jnp.asarray(s.feet_pos).reshape(12) - jnp.asarray(start.feet_pos).reshape(12)
    return -(safe_norm(drot) + safe_norm(dpos) + safe_norm(dfeet))


# ----------------------------------------------------------------------------------------------
# goals (3.4.2)
# ----------------------------------------------------------------------------------------------


def r_goal_pos_mid(d, start, task, static):
    """Eq. 36: Huber distance of the base xy at half the horizon to the mid goal (if active)."""
    T = d.abs.base_pos.shape[0]
    err = d.abs.base_pos[max(T // 2 - 1, 0), :2] - task.goal_mid
    return -0.5 * jnp.sum(huber(err, task.tol["delta_lin"])) * task.goal_mid_active


def goal_end_error(xy, task, climb=0.0):
    """Huber error of base positions xy [..., 2] to the end goal -> [...]: Eq. 36 (per-axis Huber of
    the straight-line error), or the Huber of the path distance (plus ``climb``, m) when the task's goal
    field is active."""
    delta = task.tol["delta_lin"]
    straight = jnp.sum(huber(xy - task.goal_end, delta), -1)
    path = huber(field_distance(task.goal_field, xy) + climb, delta)
    return jnp.where(task.goal_field.active > 0, path, straight)


def r_goal_pos_end(d, start, task, static):
    """Eq. 36: Huber distance of the final base xy to the end goal (if active). With the path distance
    (ours), the distance is that of the end plus ``rise_gain`` x how far the plan climbed the path
    distance above its first step, beyond ``rise_slack``: a plan that steps over a hole the path goes
    round (or cuts through an obstacle's margin) ends nearer the goal, but gains nothing by it."""
    f = task.goal_field
    dist = field_distance(f, d.abs.base_pos[:, :2])  # [T]
    climb = f.rise_gain * jnp.maximum(jnp.max(dist) - dist[0] - f.rise_slack, 0.0)
    return -0.5 * goal_end_error(d.abs.base_pos[-1, :2], task, climb) * task.goal_end_active


def r_goal_angle_end(d, start, task, static):
    """Eq. 36: Huber error of the final base yaw (wrapped) to the goal yaw (if active)."""
    err = wrap_angle(d.abs.base_rpy[-1, 2] - task.goal_yaw)
    return -0.5 * huber(err, task.tol["delta_lin"]) * task.goal_yaw_active


def r_goal_pos_end_steps(d, start, task, static):
    """Eq. 36: Huber distance to the end goal over the last g_end_steps = round(frac * T) steps,
    weighted linearly up to 1 at the last step (if the end goal is active)."""
    T = d.abs.base_pos.shape[0]
    G = jnp.maximum(jnp.round(task.tol["goal_end_steps_frac"] * T), 1.0)
    tt = jnp.arange(T, dtype=jnp.float32) - (T - G) + 1.0
    w = jnp.where(tt >= 1.0, tt / G, 0.0)
    e = goal_end_error(d.abs.base_pos[:, :2], task)
    return -0.5 * jnp.sum(w * e) * task.goal_end_active


# ----------------------------------------------------------------------------------------------
# obstacles (3.4.3, 3.4.4)
# ----------------------------------------------------------------------------------------------


def step_times(task: Task, T: int, dt: float = CONTROL_DT) -> Any:
    """The times [T] (s) of a plan's T steps: t0 + (k + 1) dt."""
    return task.t0 + dt * jnp.arange(1, T + 1, dtype=jnp.float32)


def obstacles_at_steps(task: Task, T: int, dt: float = CONTROL_DT) -> Obstacles:
    """The task's obstacles where they are at each of the plan's T steps (centres [T, 1, ., 2])."""
    return at_times(task.obstacles, step_times(task, T, dt))


def _obs(points, task, static):
    """Obstacle potential of points [T, P, 2] (plan step k against the obstacles at its time) -> [T, P]."""
    return potential(points, obstacles_at_steps(task, points.shape[0], static.dt), task.tol["obs_circle_tol"],
                     task.tol["obs_rect_tol"], static.obs_rect_ells_expos, static.obs_rect_ells_weights)


def r_obs_avoid_base(d, start, task, static):
    """Eq. 40 for the base position: -(1/T) sum_t potential."""
    base, _, _ = collision_points(d, task)
    return -jnp.mean(jnp.sum(_obs(base, task, static), -1))


def r_obs_avoid_feet(d, start, task, static):
    """Eq. 40 for the four feet."""
    _, feet, _ = collision_points(d, task)
    return -jnp.mean(jnp.sum(_obs(feet, task, static), -1))


def r_obs_avoid_additional(d, start, task, static):
    """Eq. 40 for the 8 base bounding-box points and the 4 knee points (Eq. 41)."""
    _, _, extra = collision_points(d, task)
    return -jnp.mean(jnp.sum(_obs(extra, task, static), -1))


def r_step_obs_avoid_feet(d, start, task, static):
    """Eq. 42: step-obstacle potential at the feet, counted only in contact."""
    f = potential(d.abs.feet_pos[..., :2], task.step_obstacles, task.tol["step_obs_circle_tol"],
                  task.tol["step_obs_rect_tol"], static.step_obs_rect_ells_expos, static.step_obs_rect_ells_weights)
    return -jnp.mean(jnp.sum(d.abs.contact * f, -1))


def r_step_obs_margin_feet(d, start, task, static):
    """Ours: feet in contact closer than ``step_obs_margin`` to a hole's edge (exact geometry, the same
    metres for a narrow strip as for a wide patch), ((margin - distance)+ / margin)^2 per foot and hole,
    growing with the depth inside; -(1/T) sum_t.

    Eq. 42's potential is bounded (1 anywhere inside a hole, flat at its middle) and its reach outside
    scales with the hole's size, so plans keep feet 1-4 cm from narrow strips and a foot inside is not
    pushed out. This term asks for the same clearance next to every hole and slopes all the way in. In
    the GMMVI run it shuts plans out of the hole fields (Step Crosswalk tuning seed 0 stopped 0.75 m
    short), so the plan config applies it in the polish only (``polish.only_terms``): the run finds the
    basin on the thesis's rewards, the polish moves the footholds (docs/history.md)."""
    f = margin_penalty(d.abs.feet_pos[..., :2], task.step_obstacles, task.tol["step_obs_margin"])
    return -jnp.mean(jnp.sum(d.abs.contact * f, -1))


# ----------------------------------------------------------------------------------------------
# MPC (3.4.6)
# ----------------------------------------------------------------------------------------------


def r_match_old_ref_abs(d, start, task, static):
    """Mean squared error to the old reference at the masked steps: world feet positions (12), base
    position (3), base roll/pitch (2), contacts (4) -> mean over these 21 values, averaged over the mask."""
    a, o = d.abs, task.old_ref
    sq = jnp.concatenate([
        ((a.feet_pos - o.feet_pos) ** 2).reshape(a.feet_pos.shape[0], 12),
        (a.base_pos - o.base_pos) ** 2,
        (a.base_rpy[:, :2] - o.base_rpy[:, :2]) ** 2,
        (a.contact - o.contact) ** 2,
    ], -1)
    mse = jnp.mean(sq, -1)
    return -jnp.sum(task.old_ref_mask * mse) / jnp.maximum(jnp.sum(task.old_ref_mask), 1.0)


TERMS: dict[str, Callable] = {name: globals()[f"r_{name}"] for name in REWARD_NAMES}


def reward_terms(d, start, task: Task, static: RewardStatic) -> dict[str, Any]:
    """Unweighted values of every term for one decoded sample (0 for the terms in ``static.skip``)."""
    return {name: (jnp.zeros((), jnp.float32) if name in static.skip else fn(d, start, task, static))
            for name, fn in TERMS.items()}


def total_reward(d, start, task: Task, static: RewardStatic) -> tuple[Any, dict[str, Any]]:
    """(sum_k w_k r_k, {name: w_k r_k}) for one decoded sample."""
    weighted = {k: task.weights[k] * v for k, v in reward_terms(d, start, task, static).items()}
    return sum(weighted.values()), weighted


# ----------------------------------------------------------------------------------------------
# evaluation metrics (not differentiated)
# ----------------------------------------------------------------------------------------------


def violations(d, task: Task) -> dict[str, Any]:
    """Time steps where any collision point is inside an obstacle (exact geometry, no tolerance; the
    obstacles where they are at the step's time), and where a foot in contact (c > 0.5) is inside a step
    obstacle."""
    base, feet, extra = collision_points(d, task)
    pts = jnp.concatenate([base, feet, extra], 1)
    obs_steps = jnp.sum(jnp.any(inside(pts, obstacles_at_steps(task, pts.shape[0])), -1))
    in_step = inside(d.abs.feet_pos[..., :2], task.step_obstacles) & (d.abs.contact > 0.5)
    return {"obstacle_violation_steps": obs_steps, "step_obstacle_violation_steps": jnp.sum(jnp.any(in_step, -1))}
