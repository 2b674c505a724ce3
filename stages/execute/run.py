"""execute as a library: track a plan with the policy in CPU MuJoCo, open loop or as closed-loop MPC.

Open loop (thesis 4.3.2): plan once from the start state (or take a plan artifact), turn the best
trajectory into the policy's reference (the current step followed by the planned steps) and track it to
its end at 50 Hz.

Closed-loop MPC (3.4.6, 4.4): plan a ``horizon_s`` (2 s) horizon from the current state, execute
``replan_steps`` (50) steps, replan from the new state. While an optimisation runs the old reference
keeps playing: a plan computed from the state at step s becomes active at step s + d, starting at its
own step d, where d is the delay (fixed ``delay`` steps, or ``auto``: the measured planning time rounded
up to control steps). The match-old-reference reward (``r_match_old_ref_abs``) asks the new plan to agree
with the reference being executed over the delay window (steps 0..d_expected of the new plan, d_expected
= the last delay). Goals of a sequence switch when the base is within ``reach_tolerance`` and wrap around.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from stages.config import require
from stages.execute import metrics as M
from stages.execute.scene import Circle, Rect, SceneSpec, build_model, robot_obstacle_contacts
from stages.robot import constants as C
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import rpy_to_quat
from stages.vae.api import StartState, start_state_from_abs


def default_config() -> dict[str, Any]:
    return {
        "mode": "open_loop",  # open_loop | mpc
        "duration_s": 0.0,  # 0: open loop tracks the plan to its end; MPC uses the scenario's mpc.duration_s (else 10 s)
        "seed": 0,
        "pushes": False,
        "mpc": {
            "horizon_s": 2.0,
            "replan_steps": 50,
            "delay": 15,  # control steps; -1 means "auto" (measured planning time)
            "match_old_ref": True,
            "iterations": 70,
            "replan_on_goal": False,  # also replan as soon as the base reaches the active goal (ours)
        },
        "record_plans": True,
    }


def check_config(cfg: dict[str, Any]) -> None:
    require(cfg["mode"] in ("open_loop", "mpc"), f"mode must be open_loop or mpc, got {cfg['mode']!r}")
    require(cfg["duration_s"] >= 0, f"--duration must be >= 0 s, got {cfg['duration_s']}")
    m = cfg["mpc"]
    require(m["horizon_s"] > 0, f"mpc.horizon_s must be > 0, got {m['horizon_s']}")
    require(m["replan_steps"] >= 1, f"mpc.replan_steps must be >= 1, got {m['replan_steps']}")
    require(m["delay"] == -1 or m["delay"] >= 0, f"--delay must be >= 0 steps or auto, got {m['delay']}")
    steps = int(round(m["horizon_s"] / C.CONTROL_DT))
    require(m["delay"] < 0 or m["delay"] + m["replan_steps"] < steps,
            f"delay ({m['delay']}) + replan_steps ({m['replan_steps']}) must be shorter than the horizon ({steps} steps)")


# ----------------------------------------------------------------------------------------------
# scene and start
# ----------------------------------------------------------------------------------------------


def scene_from_scenario(sc: Any) -> SceneSpec:
    """The plan stage's Scenario -> the simulation scene (obstacles, step obstacles, goals)."""

    def shapes(circles, rects):
        out: list[Circle | Rect] = [Circle(float(c[0][0]), float(c[0][1]), float(c[1])) for c in circles]
        out += [Rect(float(r[0][0]), float(r[0][1]), float(r[1][0]), float(r[1][1]), float(r[2])) for r in rects]
        return tuple(out)

    goals = list(sc.goal_sequence)
    if not goals:
        goals = [g for g in (sc.goal_mid, sc.goal_end) if g is not None]
    return SceneSpec(obstacles=shapes(sc.circles, sc.rectangles),
                     step_obstacles=shapes(sc.step_circles, sc.step_rectangles),
                     goals=tuple((float(g[0]), float(g[1])) for g in goals))


def start_qpos(start: StartState, joint_pos: np.ndarray | None = None) -> np.ndarray:
    """A MuJoCo qpos for the robot at the start state (joints by IK of the start feet unless given)."""
    from stages.policy.reference import feet_ik, feet_to_base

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
    from stages.policy.reference import feet_ik, feet_to_base, from_abs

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


@dataclasses.dataclass
class ExecuteOutput:
    log: dict[str, np.ndarray]
    replans: list[Replan]
    metrics: dict[str, Any]
    scene: SceneSpec
    config: dict[str, Any]
    model: Any  # the MjModel with obstacles (for rendering)


def _ref_arrays(runner) -> tuple[np.ndarray, ...]:
    ref, k = runner.reference, runner.ref_t
    from stages.robot.rotations import quat_to_rpy

    return (np.asarray(ref.base_pos[k]), quat_to_rpy(np.asarray(ref.base_quat[k])), np.asarray(ref.feet_pos[k]),
            np.asarray(ref.contact[k]))


def _record(log: Log, runner, info, collisions: int, goal_index: int, plan_index: int) -> None:
    rb, rr, rf, rc = _ref_arrays(runner)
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
    log.plan_index.append(plan_index)


def _history_from_log(log: Log, n: int = 3) -> AbsTrajectory:
    """The last n executed steps as an absolute trajectory (pads by repeating the first step)."""
    k = len(log.base_pos)
    idx = [max(0, k - n + i) for i in range(n)]
    return AbsTrajectory(np.asarray([log.base_pos[i] for i in idx], float), np.asarray([log.base_rpy[i] for i in idx], float),
                         np.asarray([log.feet_pos[i] for i in idx], float), np.asarray([log.contact[i] for i in idx], float))


# ----------------------------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------------------------


def compute_metrics(log: dict[str, np.ndarray], replans: list[Replan], scene: SceneSpec, mode: str, wall_s: float,
                    goals_reached: int, scenario_name: str) -> dict[str, Any]:
    err = M.tracking_errors(log["base_pos"], log["base_quat"], log["feet_pos"], log["ref_base_pos"], log["ref_base_rpy"],
                            log["ref_feet_pos"])
    duration = float(max(len(log["time"]) - 1, 0) * C.CONTROL_DT)
    plan_s = [r.plan_seconds for r in replans]
    contact_match = float(np.mean((log["contact"] > 0.5) == (log["ref_contact"] > 0.5))) if len(log["time"]) else 0.0
    return {
        "scenario": scenario_name,
        "mode": mode,
        "duration_s": duration,
        "goals_reached": int(goals_reached),
        "goals_total": len(scene.goals),
        "fell": M.fell(log["base_pos"], log["base_quat"]) if len(log["time"]) else False,
        "collisions": M.contact_events(log["collisions"]),
        "collision_steps": int(np.sum(np.asarray(log["collisions"]) > 0)),
        "step_obstacle_contacts": M.step_obstacle_contacts(scene, log["feet_pos"], log["contact"] > 0.5),
        "base_pos_err_m": float(np.mean(err["base_pos_err_m"])) if duration else None,
        "base_angle_err_rad": float(np.mean(err["base_angle_err_rad"])) if duration else None,
        "feet_err_m": float(np.mean(err["feet_err_m"])) if duration else None,
        "base_pos_err_max_m": float(np.max(err["base_pos_err_m"])) if duration else None,
        "contact_match": contact_match,
        "replans": max(len(replans) - 1, 0) if mode == "mpc" else 0,
        "plans": len(replans),
        "mean_plan_seconds": float(np.mean(plan_s)) if plan_s else 0.0,
        "max_plan_seconds": float(np.max(plan_s)) if plan_s else 0.0,
        "mean_delay_steps": float(np.mean([r.delay_steps for r in replans[1:]])) if len(replans) > 1 else 0.0,
        "wall_seconds": float(wall_s),
        "realtime_factor": duration / wall_s if wall_s > 0 else None,
    }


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


class _Sim:
    """The runner in the scenario scene, with collision counting and goal bookkeeping."""

    def __init__(self, policy: Any, scene: SceneSpec, cfg: dict[str, Any], reach_tolerance: float):
        from stages.policy.runner import Runner

        self.scene = scene
        self.model, self.obstacle_ids = build_model(scene)
        self.runner = Runner(policy, mj_model=self.model, pushes=bool(cfg["pushes"]), seed=int(cfg["seed"]))
        self.log = Log()
        self.goal_index = 0
        self.goals_reached = 0
        self.reach = reach_tolerance
        self.plan_index = 0
        self._inside = False  # base inside the active goal's tolerance (a goal counts on entering it)

    def reset(self, reference, qpos: np.ndarray) -> None:
        info = self.runner.reset(reference, 0, qpos=qpos, qvel=np.zeros(C.NV))
        _record(self.log, self.runner, info, 0, self.goal_index, self.plan_index)

    def step(self):
        info = self.runner.step()
        hits = robot_obstacle_contacts(self.model, self.runner.data, self.obstacle_ids)
        if self.scene.goals:
            self.goal_index, self._inside, reached = goal_step(self.scene.goals, self.goal_index, self._inside,
                                                               info.base_pos[:2], self.reach)
            self.goals_reached += int(reached)
        _record(self.log, self.runner, info, hits, self.goal_index, self.plan_index)
        return info


def run_open_loop(policy: Any, scenario: Any, start: StartState, plan_abs: AbsTrajectory, cfg: dict[str, Any], *,
                  joint_pos0: np.ndarray | None = None, plan_seconds: float = 0.0, progress: Any = None) -> ExecuteOutput:
    """Track one plan (``plan_abs``: T planned steps after ``start``) to its end."""
    scene = scene_from_scenario(scenario)
    sim = _Sim(policy, scene, cfg, scenario.reach_tolerance)
    ref = reference_from_plan(start, plan_abs, joint_pos0)
    sim.reset(ref, start_qpos(start, joint_pos0))
    T = int(ref.length)
    steps = T - 1 if cfg["duration_s"] <= 0 else min(T - 1, int(round(cfg["duration_s"] / C.CONTROL_DT)))
    replans = [Replan(0, 0, 0, plan_seconds, 0, float("nan"), np.asarray(plan_abs.base_pos), np.asarray(plan_abs.feet_pos),
                      np.asarray(plan_abs.contact))]
    task = progress.task("execute (open loop)", total=steps * C.CONTROL_DT) if progress else None
    t0 = time.perf_counter()
    for k in range(steps):
        info = sim.step()
        if task:
            task.update((k + 1) * C.CONTROL_DT, info=f"err {info.errors.get('base_xy', float('nan')):.3f} m")
        if info.fell:
            break
    wall = time.perf_counter() - t0
    log = sim.log.arrays()
    out = compute_metrics(log, replans, scene, "open_loop", wall, sim.goals_reached, scenario.name)
    out["plan_seconds"] = plan_seconds
    return ExecuteOutput(log, replans, out, scene, cfg, sim.model)


def run_mpc(policy: Any, scenario: Any, start: StartState, planner: Any, plan_cfg: dict[str, Any], cfg: dict[str, Any], *,
            key: Any = None, joint_pos0: np.ndarray | None = None, progress: Any = None) -> ExecuteOutput:
    """Closed-loop MPC for ``duration_s``; see the module docstring. ``planner`` is a compiled-once
    :class:`stages.plan.planner.Planner` for the MPC horizon; ``plan_cfg`` the resolved plan config."""
    import jax

    from stages.plan.planner import build_task

    m = cfg["mpc"]
    scene = scene_from_scenario(scenario)
    goals = list(scene.goals) or [None]
    sim = _Sim(policy, scene, cfg, scenario.reach_tolerance)
    T = planner.horizon_steps
    R = int(m["replan_steps"])
    auto = int(m["delay"]) < 0
    duration = cfg["duration_s"] or float(scenario.mpc.get("duration_s", 10.0))
    total_steps = int(round(duration / C.CONTROL_DT))
    key = jax.random.PRNGKey(int(cfg["seed"])) if key is None else key
    weights = dict(plan_cfg["weights"])
    if not m["match_old_ref"]:
        weights["match_old_ref_abs"] = 0.0
    plan_cfg = {**plan_cfg, "weights": weights}
    def make_task(goal, old_ref, old_mask):
        # same scenario geometry every replan -> same array shapes -> the planner never recompiles
        sc = scenario.with_goals(end=goal, mid=None, end_yaw=None) if goal is not None else scenario
        return build_task(sc, plan_cfg, T, old_ref=old_ref, old_ref_mask=old_mask)

    def plan_from(start_state, goal, old_ref, old_mask, key):
        task = make_task(goal, old_ref, old_mask)
        res = planner.plan(start_state, task, key)
        return res, float(planner.last_seconds)

    # the first plan: the robot stands at the start while it is computed (no delay)
    replans: list[Replan] = []
    key, sub = jax.random.split(key)
    planner.compile(start, make_task(goals[0], None, None), sub)  # compile outside the timed loop
    res, secs = plan_from(start, goals[0], None, None, sub)
    ref = reference_from_plan(start, res.best_abs, joint_pos0)
    sim.reset(ref, start_qpos(start, joint_pos0))
    replans.append(Replan(0, 0, 0, secs, 0, float(res.best_reward), np.asarray(res.best_abs.base_pos),
                          np.asarray(res.best_abs.feet_pos), np.asarray(res.best_abs.contact)))
    last_delay = 0 if auto else int(m["delay"])
    task_bar = progress.task("execute (MPC)", total=duration) if progress else None
    t0 = time.perf_counter()
    step = 0
    fell = False
    next_replan = R
    while step < total_steps and not fell:
        if step == next_replan:
            # plan from the current state; the old reference keeps playing during the delay
            start_now = start_state_from_abs(_history_from_log(sim.log))
            exp_delay = last_delay
            old = sim.runner.reference
            i_now = sim.runner.ref_t
            idx = np.clip(i_now + 1 + np.arange(T), 0, int(old.length) - 1)
            from stages.robot.rotations import quat_to_rpy

            old_abs = AbsTrajectory(np.asarray(old.base_pos)[idx], quat_to_rpy(np.asarray(old.base_quat)[idx]),
                                    np.asarray(old.feet_pos)[idx], np.asarray(old.contact)[idx])
            mask = (np.arange(T) <= exp_delay).astype(np.float32)
            key, sub = jax.random.split(key)
            goal = goals[sim.goal_index] if goals[0] is not None else None
            res, secs = plan_from(start_now, goal, old_abs, mask, sub)
            d = int(math.ceil(secs / C.CONTROL_DT)) if auto else int(m["delay"])
            d = min(d, R - 1)
            last_delay = d
            for _ in range(d):  # the old plan plays while the optimisation "runs"
                info = sim.step()
                step += 1
                if info.fell:
                    fell = True
                    break
            if fell:
                break
            sim.plan_index += 1
            new_ref = reference_from_plan(start_now, res.best_abs)
            sim.runner.set_reference(new_ref, d)
            replans.append(Replan(step - d, step, d, secs, sim.goal_index, float(res.best_reward),
                                  np.asarray(res.best_abs.base_pos), np.asarray(res.best_abs.feet_pos),
                                  np.asarray(res.best_abs.contact)))
            next_replan = step - d + R
            continue
        goal_before = sim.goal_index
        info = sim.step()
        step += 1
        fell = info.fell
        if m["replan_on_goal"] and sim.goal_index != goal_before and next_replan > step:
            next_replan = step  # the running plan ends at the goal just reached: plan for the next one now
        if task_bar:
            task_bar.update(step * C.CONTROL_DT, info=f"goals {sim.goals_reached} replans {len(replans)}")
    wall = time.perf_counter() - t0
    log = sim.log.arrays()
    out = compute_metrics(log, replans, scene, "mpc", wall, sim.goals_reached, scenario.name)
    err = M.tracking_errors(log["base_pos"], log["base_quat"], log["feet_pos"], log["ref_base_pos"], log["ref_base_rpy"],
                            log["ref_feet_pos"])
    out["replan_jump_base_pos_m"] = replan_jump(err["base_pos_err_m"], replans)
    out["replan_jump_feet_m"] = replan_jump(err["feet_err_m"], replans)
    out["delay"] = "auto" if auto else int(m["delay"])
    out["match_old_ref"] = bool(m["match_old_ref"])
    out["replan_on_goal"] = bool(m["replan_on_goal"])
    return ExecuteOutput(log, replans, out, scene, cfg, sim.model)
