"""execute's pieces: the scene, start and reference conversions, the simulation with its log, the
metrics, and open-loop tracking. The MPC loop is :mod:`stages.execute.mpc`; the stage (configs,
inputs, ``run``) is :mod:`stages.execute.stage`.

Open loop (thesis 4.3.2): plan once from the start state (or take a plan artifact), turn the best
trajectory into the policy's reference (the current step followed by the planned steps) and track it to
its end at 50 Hz.

Goals of a sequence switch when the base is within ``reach_tolerance`` and wrap around (goals, laps and
wrap-arounds: :mod:`stages.execute.metrics`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from stages.execute import footholds, metrics
from stages.execute.scene import (
    Circle,
    Rect,
    SceneSpec,
    build_model,
    mocap_ids,
    place_obstacles,
    robot_obstacle_contacts,
)
from stages.policy.reference import feet_ik, feet_to_base, from_abs
from stages.policy.runner import Runner
from stages.robot import constants
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import quat_to_rpy, rpy_to_quat
from stages.vae.api import StartState

# ----------------------------------------------------------------------------------------------
# scene and start
# ----------------------------------------------------------------------------------------------


def scene_from_scenario(sc: Any) -> SceneSpec:
    """The plan stage's Scenario -> the simulation scene (obstacles, step obstacles, goals)."""

    def shapes(circles, rects, motions=((), ())):
        cm, rm = (tuple(m) + (None,) * (n - len(m)) for m, n in zip(motions, (len(circles), len(rects)), strict=True))
        out: list[Circle | Rect] = [Circle(float(c[0][0]), float(c[0][1]), float(c[1]), m) for c, m in zip(circles, cm, strict=True)]
        out += [Rect(float(r[0][0]), float(r[0][1]), float(r[1][0]), float(r[1][1]), float(r[2]), m)
                for r, m in zip(rects, rm, strict=True)]
        return tuple(out)

    goals = list(sc.goal_sequence)
    if not goals:
        goals = [g for g in (sc.goal_mid, sc.goal_end) if g is not None]
    return SceneSpec(obstacles=shapes(sc.circles, sc.rectangles, getattr(sc, "motions", ((), ()))),
                     step_obstacles=shapes(sc.step_circles, sc.step_rectangles),
                     goals=tuple((float(g[0]), float(g[1])) for g in goals))


def start_qpos(start: StartState, joint_pos: np.ndarray | None = None) -> np.ndarray:
    """A MuJoCo qpos for the robot at the start state (joints by IK of the start feet unless given)."""
    quat = rpy_to_quat(np.asarray(start.base_rpy, float))
    if joint_pos is None:
        fb = feet_to_base(np.asarray(start.base_pos, float), quat, np.asarray(start.feet_pos, float))
        joint_pos = feet_ik(fb)
    return np.concatenate([np.asarray(start.base_pos, float), quat, np.asarray(joint_pos, float)])


def _step_abs(start: StartState) -> AbsTrajectory:
    return AbsTrajectory(*(np.asarray(a, float)[None] for a in (start.base_pos, start.base_rpy, start.feet_pos, start.contact)))


def _concat(a: AbsTrajectory, b: AbsTrajectory) -> AbsTrajectory:
    return AbsTrajectory(*(np.concatenate([np.asarray(x, float), np.asarray(y, float)], 0) for x, y in zip(a, b, strict=True)))


def reference_from_plan(start: StartState, plan_abs: AbsTrajectory, joint_pos0: np.ndarray | None = None):
    """The policy reference: step 0 = the current (start) state, steps 1.. = the planned steps."""
    traj = _concat(_step_abs(start), plan_abs)
    quat = rpy_to_quat(traj.base_rpy)
    fb = feet_to_base(traj.base_pos, quat, traj.feet_pos)
    q = feet_ik(fb)
    if joint_pos0 is not None:
        q[0] = joint_pos0
    return from_abs(traj, joint_pos=q)


# ----------------------------------------------------------------------------------------------
# recording
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Log:
    time: list = dataclasses.field(default_factory=list)
    qpos: list = dataclasses.field(default_factory=list)
    base_pos: list = dataclasses.field(default_factory=list)
    base_quat: list = dataclasses.field(default_factory=list)
    base_rpy: list = dataclasses.field(default_factory=list)
    feet_pos: list = dataclasses.field(default_factory=list)
    contact: list = dataclasses.field(default_factory=list)
    ref_base_pos: list = dataclasses.field(default_factory=list)
    ref_base_rpy: list = dataclasses.field(default_factory=list)
    ref_feet_pos: list = dataclasses.field(default_factory=list)
    ref_contact: list = dataclasses.field(default_factory=list)
    collisions: list = dataclasses.field(default_factory=list)
    goal_index: list = dataclasses.field(default_factory=list)
    goal_reached: list = dataclasses.field(default_factory=list)  # 1 at the steps a goal was reached
    plan_index: list = dataclasses.field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in dataclasses.asdict(self).items()}


@dataclasses.dataclass
class Replan:
    step: int  # control step whose state the plan started from
    active_step: int  # control step at which it became active
    delay_steps: int
    plan_seconds: float
    goal_index: int
    best_reward: float
    plan_base_pos: np.ndarray  # [T, 3] the planned base path (for plots/video)
    plan_feet_pos: np.ndarray  # [T, 4, 3]
    plan_contact: np.ndarray  # [T, 4]
    warm: bool = False  # MPC: started from the previous plan (warm start)


@dataclasses.dataclass
class ExecuteOutput:
    log: dict[str, np.ndarray]
    replans: list[Replan]
    metrics: dict[str, Any]
    scene: SceneSpec
    config: dict[str, Any]
    model: Any  # the MjModel with obstacles (for rendering)


def _record(log: Log, runner, ref_rpy: np.ndarray, info, collisions: int, goal_index: int, plan_index: int,
            reached: bool = False) -> None:
    """Append one control step; ``ref_rpy`` [T, 3]: the base rpy of the runner's reference."""
    ref, k = runner.reference, runner.ref_t
    rb, rr, rf, rc = np.asarray(ref.base_pos[k]), ref_rpy[k], np.asarray(ref.feet_pos[k]), np.asarray(ref.contact[k])
    log.time.append(info.time)
    log.qpos.append(np.asarray(runner.data.qpos).copy())
    log.base_pos.append(info.base_pos)
    log.base_quat.append(info.base_quat)
    log.base_rpy.append(info.base_rpy)
    log.feet_pos.append(info.feet_pos)
    log.contact.append(info.contact)
    log.ref_base_pos.append(rb)
    log.ref_base_rpy.append(rr)
    log.ref_feet_pos.append(rf)
    log.ref_contact.append(rc)
    log.collisions.append(collisions)
    log.goal_index.append(goal_index)
    log.goal_reached.append(int(reached))
    log.plan_index.append(plan_index)


# ----------------------------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------------------------


def goal_visits(goal_index: np.ndarray, time: np.ndarray, num_goals: int,
                reached: np.ndarray | None = None) -> tuple[int, float | None]:
    """(distinct goals reached at least once, time at which the last of all goals was first reached or
    None) from the per-step active goal index (it moves on, wrapping, when its goal is reached) and the
    per-step reach flags (``reached``; without them, the index changes: a one-goal sequence never
    changes its index, so those need the flags)."""
    gi = np.asarray(goal_index)
    if num_goals == 0 or gi.size < 2:
        return 0, None
    if reached is not None and np.size(reached) == gi.size:
        changed = np.nonzero(np.asarray(reached)[1:])[0] + 1
    else:
        changed = np.nonzero(gi[1:] != gi[:-1])[0] + 1
    seen: set[int] = set()
    t_all = None
    for k in changed:
        seen.add(int(gi[k - 1]))
        if t_all is None and len(seen) == num_goals:
            t_all = float(time[k])
    return len(seen), t_all


def compute_metrics(log: dict[str, np.ndarray], replans: list[Replan], scene: SceneSpec, mode: str, wall_s: float,
                    goals_reached: int, scenario_name: str, end_goal: Any = None, goals_before_end: int = 0) -> dict[str, Any]:
    """The run's metrics. ``end_goal``: the goal the final base position is measured to
    (``final_goal_error_m``; default the scene's last goal); ``goals_before_end``: how many of the scene's
    first goals the plan was asked to pass on its way there (open loop: 1 with a mid goal, else 0)."""
    err = metrics.tracking_errors(log["base_pos"], log["base_quat"], log["feet_pos"], log["ref_base_pos"], log["ref_base_rpy"],
                            log["ref_feet_pos"])
    duration = float(max(len(log["time"]) - 1, 0) * constants.CONTROL_DT)
    plan_s = [r.plan_seconds for r in replans]
    contact_match = float(np.mean((log["contact"] > 0.5) == (log["ref_contact"] > 0.5))) if len(log["time"]) else 0.0
    visited, t_all = goal_visits(log["goal_index"], log["time"], len(scene.goals), log.get("goal_reached"))
    laps, wrap = metrics.goal_laps(goals_reached, len(scene.goals))
    end = end_goal if end_goal is not None else (scene.goals[-1] if scene.goals else None)
    has_end = end is not None and len(log["time"]) > 0
    final_err = float(np.linalg.norm(log["base_pos"][-1, :2] - np.asarray(end))) if has_end else None
    # where the reference (open loop: the plan) ended: a run short of the goal by its plan, or by tracking
    ref_err = float(np.linalg.norm(log["ref_base_pos"][-1, :2] - np.asarray(end))) if has_end else None
    return {
        "scenario": scenario_name,
        "mode": mode,
        "duration_s": duration,
        "goals_reached": int(goals_reached),
        "goals_total": len(scene.goals),
        "goals_visited": visited,
        "laps": laps,  # complete passes through the sequence
        "wrap_around_goals": wrap,  # goals reached again after the last complete lap
        "goals_before_end": int(goals_before_end),
        "time_all_goals_s": t_all,
        "final_goal_error_m": final_err,
        "reference_goal_error_m": ref_err,
        "fell": metrics.fell(log["base_pos"], log["base_quat"]) if len(log["time"]) else False,
        "collisions": metrics.contact_events(log["collisions"]),
        "collision_steps": int(np.sum(np.asarray(log["collisions"]) > 0)),
        # how close the base centre came to an obstacle (moving ones where they were at each step); None without
        "min_base_obstacle_distance_m": _min_distance(scene, log),
        # feet touching the floor inside a hole (the success criterion); "near": the policy's contact label
        # (the foot within 1 cm of the floor), the definition before 2026-12-17 late
        "step_obstacle_contacts": metrics.step_obstacle_contacts(scene, log["feet_pos"], metrics.touching(log["feet_pos"])),
        "step_obstacle_near_contacts": metrics.step_obstacle_contacts(scene, log["feet_pos"], log["contact"] > 0.5),
        # the reference's own: a followed planned stance inside a hole (after the foothold moves) -- the
        # plan's fault, not the tracking's
        "reference_hole_steps": metrics.step_obstacle_contacts(scene, log["ref_feet_pos"], log["ref_contact"] > 0.5),
        "base_pos_err_m": float(np.mean(err["base_pos_err_m"])) if duration else None,
        "base_angle_err_rad": float(np.mean(err["base_angle_err_rad"])) if duration else None,
        "feet_err_m": float(np.mean(err["feet_err_m"])) if duration else None,
        "base_pos_err_max_m": float(np.max(err["base_pos_err_m"])) if duration else None,
        "contact_match": contact_match,
        "replans": max(len(replans) - 1, 0) if mode == "mpc" else 0,
        "plans": len(replans),
        "plan_seconds": [float(v) for v in plan_s],
        "mean_plan_seconds": float(np.mean(plan_s)) if plan_s else 0.0,
        "max_plan_seconds": float(np.max(plan_s)) if plan_s else 0.0,
        "mean_delay_steps": float(np.mean([r.delay_steps for r in replans[1:]])) if len(replans) > 1 else 0.0,
        "wall_seconds": float(wall_s),
        "realtime_factor": duration / wall_s if wall_s > 0 else None,
    }


def _min_distance(scene: SceneSpec, log: dict[str, np.ndarray]) -> float | None:
    if not scene.obstacles or not len(log["time"]):
        return None
    return float(np.min(metrics.base_obstacle_distance(scene, log["base_pos"], log["time"])))


def replan_jump(errors: np.ndarray, replans: list[Replan], window: int = 10) -> float | None:
    """Mean over replans of (mean error in the ``window`` steps after a switch) - (mean in the steps before)."""
    jumps = []
    for r in replans[1:]:
        k = r.active_step
        if k - window >= 0 and k + window <= len(errors):
            jumps.append(float(np.mean(errors[k : k + window]) - np.mean(errors[k - window : k])))
    return float(np.mean(jumps)) if jumps else None


# ----------------------------------------------------------------------------------------------
# the two modes
# ----------------------------------------------------------------------------------------------


def goal_step(goals, index: int, was_inside: bool, xy: np.ndarray, reach: float) -> tuple[int, bool, bool]:
    """Goal-sequence bookkeeping for one control step: (new index, inside the active goal, reached now).

    A goal counts when the base enters its tolerance; the sequence then moves on and wraps around. The
    next goal counts on entering it too, so with one goal (or the same goal twice) the base must leave
    and come back: staying near a goal is one reach, not one per step."""
    inside = bool(np.linalg.norm(xy - np.asarray(goals[index])) < reach)
    if not inside or was_inside:
        return index, inside, False
    index = (index + 1) % len(goals)
    return index, bool(np.linalg.norm(xy - np.asarray(goals[index])) < reach), True


class Sim:
    """The runner in the scenario scene, with collision counting, goal bookkeeping and the log."""

    def __init__(self, policy: Any, scene: SceneSpec, cfg: dict[str, Any], reach_tolerance: float):
        self.scene = scene
        self.model, self.obstacle_ids = build_model(scene)
        self.runner = Runner(policy, mj_model=self.model, pushes=bool(cfg["pushes"]), seed=int(cfg["seed"]),
                             xy_err_gain=float(cfg["tracking"]["xy_err_gain"]))
        if scene.moving:  # moving obstacles follow the simulated time, before every physics step
            ids = mocap_ids(self.model, scene)
            self.runner.before_substep = lambda data: place_obstacles(data, scene, ids, float(data.time))
        self.log = Log()
        self.goal_index = 0
        self.goals_reached = 0
        self.reach = reach_tolerance
        self.plan_index = 0
        self._inside = False  # base inside the active goal's tolerance (a goal counts on entering it)
        self._ref_rpy: tuple[Any, np.ndarray] = (None, np.zeros((0, 3)))  # (reference, its base rpy [T, 3])
        self.footholds = cfg.get("footholds")
        self.foothold_moves = 0  # planned stances moved off hole edges

    def _reference_rpy(self) -> np.ndarray:
        ref = self.runner.reference
        if self._ref_rpy[0] is not ref:  # once per reference (plan), not per step
            self._ref_rpy = (ref, quat_to_rpy(np.asarray(ref.base_quat)))
        return self._ref_rpy[1]

    def reference(self, start: StartState, plan_abs: AbsTrajectory, joint_pos0: np.ndarray | None = None,
                  active_from: int = 0):
        """The policy reference of a plan in this scene: footholds moved off hole edges
        (:mod:`stages.execute.footholds`, ``cfg["footholds"]``), then :func:`reference_from_plan`.
        ``active_from``: the reference step the robot will follow first (MPC: the delay); planned stances
        that begin by then keep their place."""
        fh = self.footholds
        if fh and self.scene.step_obstacles:  # footholds.adapt itself does nothing at clearance 0
            # reference step k is plan step k - 1: stances beginning at plan steps <= active_from stay
            feet, stats = footholds.adapt(np.asarray(plan_abs.feet_pos), np.asarray(plan_abs.contact),
                                          self.scene.step_obstacles, self.scene.static_obstacles,
                                          clearance=float(fh["clearance"]), max_shift=float(fh["max_shift"]),
                                          fixed_until=int(active_from) + 1)
            self.foothold_moves += stats["moved"]
            plan_abs = plan_abs._replace(feet_pos=feet)
        return reference_from_plan(start, plan_abs, joint_pos0)

    def reset(self, reference, qpos: np.ndarray) -> None:
        info = self.runner.reset(reference, 0, qpos=qpos, qvel=np.zeros(constants.NV))
        _record(self.log, self.runner, self._reference_rpy(), info, 0, self.goal_index, self.plan_index)

    def step(self):
        info = self.runner.step()
        hits = robot_obstacle_contacts(self.model, self.runner.data, self.obstacle_ids)
        reached = False
        if self.scene.goals:
            self.goal_index, self._inside, reached = goal_step(self.scene.goals, self.goal_index, self._inside,
                                                               info.base_pos[:2], self.reach)
            self.goals_reached += int(reached)
        _record(self.log, self.runner, self._reference_rpy(), info, hits, self.goal_index, self.plan_index,
                reached=reached)
        return info


def run_open_loop(policy: Any, scenario: Any, start: StartState, plan_abs: AbsTrajectory, cfg: dict[str, Any], *,
                  joint_pos0: np.ndarray | None = None, plan_seconds: float = 0.0, progress: Any = None) -> ExecuteOutput:
    """Track one plan (``plan_abs``: T planned steps after ``start``) to its end."""
    scene = scene_from_scenario(scenario)
    sim = Sim(policy, scene, cfg, scenario.reach_tolerance)
    ref = sim.reference(start, plan_abs, joint_pos0)
    sim.reset(ref, start_qpos(start, joint_pos0))
    T = int(ref.length)
    steps = T - 1 if cfg["duration_s"] <= 0 else min(T - 1, int(round(cfg["duration_s"] / constants.CONTROL_DT)))
    replans = [Replan(0, 0, 0, plan_seconds, 0, float("nan"), np.asarray(plan_abs.base_pos), np.asarray(plan_abs.feet_pos),
                      np.asarray(plan_abs.contact))]
    task = progress.task("execute (open loop)", total=steps * constants.CONTROL_DT) if progress else None
    t0 = time.perf_counter()
    for k in range(steps):
        info = sim.step()
        if task:
            task.update((k + 1) * constants.CONTROL_DT, info=f"err {info.errors.get('base_xy', float('nan')):.3f} m")
        if info.fell:
            break
    wall = time.perf_counter() - t0
    log = sim.log.arrays()
    out = compute_metrics(log, replans, scene, "open_loop", wall, sim.goals_reached, scenario.name,
                          end_goal=scenario.active_end_goal, goals_before_end=scenario.goals_before_end)
    out["foothold_moves"] = int(sim.foothold_moves)  # the one plan's stances moved off hole edges
    return ExecuteOutput(log, replans, out, scene, cfg, sim.model)
