"""Closed-loop MPC (thesis 3.4.6, 4.4) as a small state machine: :class:`MpcState` and :func:`mpc_step`.

One call of :func:`mpc_step` is one 50 Hz control step of the loop::

    state = MpcState(next_replan=R, ...)            # after the first plan is applied at step 0
    while not mpc_done(state, total_steps):
        mpc_step(state, sim, driver, settings)

Per step: (1) if no optimisation is in flight and the step has come (every ``replan_steps`` steps,
or at once after a goal was reached with ``replan_on_goal``), one starts from the current state (the
last 3 executed steps) for the active goal, with the old reference over the expected-delay window
for the match-old-reference reward; (2) if an optimisation in flight is ready at this step, its plan
becomes the policy's reference from its own step d = (this step - the step it started from), so the
robot keeps following the old reference while the optimisation "runs"; (3) the simulation advances
one control step.

Latency compensation (ours, ``predict_start``): the thesis's replan starts from the measured state and
relies on the match-old-reference reward to make the new plan agree with the old reference over the
expected delay window, at whose end it takes over. With 5 x 20-sample replans that agreement is loose,
and it gets worse with the window: at a 45-step delay a 25 s slalom had 9 cm base jumps at the switches
(1.7 cm at 15 steps) and fell. With ``predict_start`` a replan starts instead from the state the robot is
expected to be in when the plan is applied: its current reference followed for the expected delay (the
fixed delay, else the last measured one), moved rigidly so that the reference's current step lies on
the measured pose (:func:`predicted_history`); the plan is applied at that step from its own step 0
(an early plan waits for it, a late one is followed from the steps it is late), and the match-old-
reference window shrinks to the first planned step. Sampling-based MPC on robots compensates its
latency the same way (plan from the predicted state at the time the command takes effect).

When an optimisation is ready is the driver's business (:class:`SimulatedDelay`: a fixed number of
steps, or the measured planning time rounded up to control steps, the plan itself computed at once;
:class:`RealtimeDriver` in :mod:`stages.execute.realtime`: the planner runs beside a wall-clock
simulation and the plan is applied at the first control step after it is done). The planner is
anything with ``plan(request) -> (result, seconds)`` (:class:`stages.execute.planning.MpcPlanner`,
or a fake in the tests); the simulation anything like :class:`stages.execute.run.Sim`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, NamedTuple

import numpy as np

from stages.execute import metrics
from stages.execute.run import (
    ExecuteOutput,
    Replan,
    Sim,
    compute_metrics,
    replan_jump,
    scene_from_scenario,
    start_qpos,
)
from stages.plan.planner import align_old_reference, delay_mask
from stages.robot.constants import CONTROL_DT
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import quat_to_rpy, wrap_angle
from stages.vae.api import StartState, start_state_from_abs


@dataclasses.dataclass(frozen=True)
class MpcSettings:
    """Static loop settings. delay_mode: fixed | auto (simulated) | realtime."""

    horizon_steps: int
    replan_steps: int = 50
    delay: int = 15
    delay_mode: str = "fixed"
    match_old_ref: bool = True
    replan_on_goal: bool = False
    blend_steps: int = 0  # steps over which a new plan takes over from the old reference (0: at once)
    predict_start: bool = False  # plan from the state predicted at the switch (latency compensation; the
                                 # execute config's default is on)

    def __post_init__(self) -> None:
        # a fixed delay shorter than the replan period: every plan is applied before the next optimisation
        # starts, so the predicted start, the match-old-reference window and the replan slots agree
        # (stages.execute.stage.check_config says so in one line for the user's settings)
        if self.delay_mode == "fixed" and not 0 <= self.delay < self.replan_steps:
            raise ValueError(f"a fixed delay ({self.delay}) must be in [0, replan_steps ({self.replan_steps}))")


class PlanRequest(NamedTuple):
    """What one MPC optimisation gets. ``previous``/``elapsed``: the plan being executed and the
    control steps since the state it started from (for warm starts); None/0 for the first plan.
    ``start_step``: the control step the plan's start state belongs to (``step``, or with predict_start
    the step it is predicted for): moving obstacles are where they are at that step's time."""

    start: StartState
    goal: Any  # (x, y) or None
    old_ref: AbsTrajectory | None
    old_mask: np.ndarray | None
    step: int
    previous: Any
    elapsed: int
    start_step: int = 0


@dataclasses.dataclass
class Pending:
    """An optimisation in flight: started from the state at control step ``started``."""

    request: PlanRequest
    started: int
    goal_index: int
    handle: Any = None  # driver data (the plan and its seconds, or a future)
    ready_step: int | None = None  # simulated delays: the step at which it is applied
    offset: int = 0  # predict_start: the plan starts from the state predicted ``offset`` steps after ``started``


@dataclasses.dataclass
class MpcState:
    """Everything the loop carries between control steps."""

    next_replan: int
    last_delay: int = 0
    step: int = 0
    fell: bool = False
    pending: Pending | None = None
    current: Any = None  # the plan result being executed
    current_start: int = 0  # the control step its start state belongs to (taken, or predicted for)
    replans: list[Replan] = dataclasses.field(default_factory=list)
    missed: int = 0  # replan slots that passed while an optimisation was still running


def mpc_done(state: MpcState, total_steps: int) -> bool:
    return state.fell or state.step >= total_steps


def _history(sim: Any, n: int = 3) -> AbsTrajectory:
    """The last n executed steps as an absolute trajectory (pads by repeating the first step)."""
    log = sim.log
    k = len(log.base_pos)
    idx = [max(0, k - n + i) for i in range(n)]
    return AbsTrajectory(np.asarray([log.base_pos[i] for i in idx], float), np.asarray([log.base_rpy[i] for i in idx], float),
                         np.asarray([log.feet_pos[i] for i in idx], float), np.asarray([log.contact[i] for i in idx], float))


def old_reference(runner: Any, horizon_steps: int, ahead: int = 0) -> tuple[AbsTrajectory, np.ndarray]:
    """The reference the policy follows now, aligned with a plan that starts ``ahead`` steps after the
    current one: (step k = the reference step ahead + 1 + k after the current one, the [T] 0/1 mask of
    the steps the old reference still has)."""
    ref = runner.reference
    old = AbsTrajectory(np.asarray(ref.base_pos)[1:], quat_to_rpy(np.asarray(ref.base_quat)[1:]),
                        np.asarray(ref.feet_pos)[1:], np.asarray(ref.contact)[1:])
    return align_old_reference(old, runner.ref_t + int(ahead), horizon_steps)


def blend_switch(new_abs: AbsTrajectory, old: AbsTrajectory, valid: np.ndarray, d: int, steps: int) -> AbsTrajectory:
    """Reference blending at a plan switch (ours): the new plan's steps d .. d+steps-1 (the ones the
    policy follows first when the plan is applied d steps after its start) move linearly from the old
    reference (``old`` [T], step k = k + 1 steps from now; ``valid`` its mask) to the new plan: base
    position, heading and feet with weight (k+1)/(steps+1) on the new plan, the contact pattern the old
    one's while that weight is below 1/2."""
    if steps <= 0:
        return new_abs
    out = [np.array(a, float, copy=True) for a in new_abs]
    T = out[0].shape[0]
    for k in range(steps):
        j = d + k
        if j >= T or k >= len(valid) or not valid[k]:
            break
        a = (k + 1) / (steps + 1)
        out[0][j] = (1 - a) * old.base_pos[k] + a * out[0][j]
        out[1][j] = old.base_rpy[k] + a * wrap_angle(out[1][j] - old.base_rpy[k])
        out[2][j] = (1 - a) * old.feet_pos[k] + a * out[2][j]
        if a < 0.5:
            out[3][j] = old.contact[k]
    return AbsTrajectory(*out)


def replan_record(pending: Pending, active_step: int, result: Any, seconds: float, warm: bool) -> Replan:
    b = result.best_abs
    return Replan(pending.started, active_step, active_step - pending.started, float(seconds), pending.goal_index,
                  float(result.best_reward), np.asarray(b.base_pos), np.asarray(b.feet_pos), np.asarray(b.contact), warm)


def expected_delay(state: MpcState, settings: MpcSettings) -> int:
    """The delay a replan that starts now is expected to have: the fixed one, else the last measured."""
    return int(settings.delay) if settings.delay_mode == "fixed" else int(state.last_delay)


def anchor(traj: AbsTrajectory, ref_xy: np.ndarray, ref_yaw: float, act_xy: np.ndarray, act_yaw: float) -> AbsTrajectory:
    """``traj`` (world) moved by the planar rigid motion that takes the reference pose (ref_xy, ref_yaw)
    onto the robot's (act_xy, act_yaw): base and feet xy rotated and shifted, headings turned; heights,
    roll, pitch and contacts as they are."""
    dyaw = float(wrap_angle(act_yaw - ref_yaw))
    c, s = np.cos(dyaw), np.sin(dyaw)
    R = np.array([[c, -s], [s, c]])

    def move(p: np.ndarray) -> np.ndarray:
        p = np.array(p, float, copy=True)
        p[..., :2] = (p[..., :2] - ref_xy) @ R.T + act_xy
        return p

    rpy = np.array(traj.base_rpy, float, copy=True)
    rpy[..., 2] = wrap_angle(rpy[..., 2] + dyaw)
    return AbsTrajectory(move(traj.base_pos), rpy, move(traj.feet_pos), np.asarray(traj.contact, float))


def _ref_now(runner: Any) -> tuple[np.ndarray, float]:
    """The base xy and heading of the reference step the robot is compared with now."""
    ref, k = runner.reference, int(runner.ref_t)
    return np.asarray(ref.base_pos)[k][:2], float(quat_to_rpy(np.asarray(ref.base_quat)[k][None])[0, 2])


def predicted_history(runner: Any, history: AbsTrajectory, steps: int, n: int = 3) -> tuple[AbsTrajectory, int]:
    """Latency compensation (ours): the last ``n`` steps of the state the robot is expected to be in
    ``steps`` control steps from now, while it follows its current reference: the reference's steps up to
    ref_t + steps, anchored (:func:`anchor`) so that the reference's current step lies on the robot's
    measured pose (``history``'s last step). Returns (history, steps), ``steps`` cut to the reference's end."""
    ref = runner.reference
    L = int(ref.length)
    steps = int(max(0, min(int(steps), L - 1 - int(runner.ref_t))))
    if steps <= 0:
        return history, 0
    idx = np.clip(int(runner.ref_t) + steps - (n - 1) + np.arange(n), 0, L - 1)
    future = AbsTrajectory(np.asarray(ref.base_pos)[idx], quat_to_rpy(np.asarray(ref.base_quat)[idx]),
                           np.asarray(ref.feet_pos)[idx], np.asarray(ref.contact)[idx])
    return anchor(future, *_ref_now(runner), *_measured_pose(history)), steps


def _measured_pose(history: AbsTrajectory) -> tuple[np.ndarray, float]:
    return np.asarray(history.base_pos[-1], float)[:2], float(history.base_rpy[-1][2])


def start_optimisation(state: MpcState, sim: Any, driver: Any, settings: MpcSettings) -> None:
    """Begin a replan from the current state (the old reference keeps playing); with ``predict_start``
    from the state predicted at the step the plan is expected to be applied (:func:`predicted_history`)."""
    history = measured = _history(sim)
    offset = 0
    if settings.predict_start and state.current is not None and sim.runner.reference is not None:
        history, offset = predicted_history(sim.runner, measured, expected_delay(state, settings))
    start_now = start_state_from_abs(history)
    old, mask = None, None
    if settings.match_old_ref:
        old, valid = old_reference(sim.runner, settings.horizon_steps, ahead=offset)
        if offset:  # the plan starts where the old reference is expected to be: it compares the step after
            old = anchor(old, *_ref_now(sim.runner), *_measured_pose(measured))
            mask = delay_mask(settings.horizon_steps, 0, valid)
        else:
            mask = delay_mask(settings.horizon_steps, state.last_delay)
    goals = sim.scene.goals
    goal = tuple(goals[sim.goal_index]) if goals else None
    req = PlanRequest(start_now, goal, old, mask, state.step, state.current, state.step + offset - state.current_start,
                      state.step + offset)
    state.pending = Pending(req, state.step, sim.goal_index, offset=offset)
    driver.start(state.pending, state)


def apply_plan(state: MpcState, sim: Any, result: Any, seconds: float, warm: bool, blend_steps: int = 0) -> None:
    """The pending plan becomes the policy's reference from its step d = now - (started + offset), the
    step of the state it starts from (its first ``blend_steps`` steps from there blended with the old
    reference, :func:`blend_switch`)."""
    p = state.pending
    d = state.step - p.started - p.offset
    sim.plan_index += 1
    plan_abs = result.best_abs
    if blend_steps > 0 and sim.runner.reference is not None:
        old, valid = old_reference(sim.runner, int(np.shape(plan_abs.base_pos)[0]))
        plan_abs = blend_switch(plan_abs, old, valid, d, int(blend_steps))
    sim.runner.set_reference(sim.reference(p.request.start, plan_abs, active_from=d), d)
    state.replans.append(replan_record(p, state.step, result, seconds, warm))
    state.last_delay = state.step - p.started
    state.current, state.current_start = result, p.started + p.offset
    state.pending = None


def _apply_if_ready(state: MpcState, sim: Any, driver: Any, settings: MpcSettings) -> None:
    p = state.pending
    if p is None or state.step < p.started + p.offset:  # a plan from a predicted start waits for its step
        return
    ready = driver.poll(p, state)
    if ready is not None:
        started = p.started
        state.missed += max(0, (state.step - started - 1) // settings.replan_steps)  # slots that passed meanwhile
        apply_plan(state, sim, *ready, blend_steps=settings.blend_steps)
        state.next_replan = started + settings.replan_steps


def mpc_step(state: MpcState, sim: Any, driver: Any, settings: MpcSettings) -> None:
    """One control step of the MPC loop (see the module docstring)."""
    driver.tick(state)
    _apply_if_ready(state, sim, driver, settings)
    if state.pending is None and state.step >= state.next_replan:
        start_optimisation(state, sim, driver, settings)
        _apply_if_ready(state, sim, driver, settings)  # a zero delay applies at once
    goal_before = sim.goal_index
    info = sim.step()
    state.step += 1
    state.fell = bool(info.fell)
    if (settings.replan_on_goal and state.pending is None and sim.goal_index != goal_before
            and state.next_replan > state.step):
        state.next_replan = state.step  # the running plan ends at the goal just reached: plan for the next one now


class SimulatedDelay:
    """The optimisation runs to completion when it starts; its plan is applied ``delay`` control steps
    later (``fixed``: the configured delay, which the execute config keeps below replan_steps; ``auto``:
    the measured planning time rounded up to control steps). An ``auto`` plan that takes longer than
    the replan period is applied when it is done, and the next optimisation starts then: the slots that
    passed are counted as missed, as with ``--realtime`` (before, the delay was capped at
    replan_steps - 1, which at 0.2 s replans hid most of a 0.7 s CPU replan)."""

    def __init__(self, planner: Any, settings: MpcSettings):
        self.planner = planner
        self.settings = settings

    def tick(self, state: MpcState) -> None:
        pass

    def start(self, pending: Pending, state: MpcState) -> None:
        result, seconds, warm = self.planner.plan(pending.request)
        s = self.settings
        d = int(math.ceil(seconds / CONTROL_DT)) if s.delay_mode == "auto" else int(s.delay)
        pending.handle = (result, seconds, warm)
        pending.ready_step = pending.started + d

    def poll(self, pending: Pending, state: MpcState) -> tuple | None:
        return pending.handle if state.step >= pending.ready_step else None


def delay_stats(replans: list[Replan]) -> dict[str, Any]:
    """Mean / p95 / max delay (control steps) over the replans after the first plan."""
    d = np.asarray([r.delay_steps for r in replans[1:]], float)
    if d.size == 0:
        return {"mean_delay_steps": 0.0, "p95_delay_steps": 0.0, "max_delay_steps": 0}
    return {"mean_delay_steps": float(d.mean()), "p95_delay_steps": float(np.percentile(d, 95)),
            "max_delay_steps": int(d.max())}


def run_mpc(policy: Any, scenario: Any, start: StartState, planner: Any, settings: MpcSettings, cfg: dict[str, Any], *,
            joint_pos0: np.ndarray | None = None, driver: Any = None, progress: Any = None) -> ExecuteOutput:
    """Closed-loop MPC for ``cfg["duration_s"]`` seconds from ``start``. ``planner``: an
    :class:`stages.execute.planning.MpcPlanner` (or anything with ``compile``/``plan``); ``driver``: when
    plans are applied (default :class:`SimulatedDelay`)."""
    scene = scene_from_scenario(scenario)
    sim = Sim(policy, scene, cfg, scenario.reach_tolerance)
    total_steps = int(round(float(cfg["duration_s"]) / CONTROL_DT))
    goal0 = tuple(scene.goals[0]) if scene.goals else None
    compile_s = planner.compile(start, goal0)  # outside the timed loop
    # the first plan: the robot stands at the start while it is computed (no delay)
    first = Pending(PlanRequest(start, goal0, None, None, 0, None, 0), 0, 0)
    res, secs, warm = planner.plan(first.request)
    sim.reset(sim.reference(start, res.best_abs, joint_pos0), start_qpos(start, joint_pos0))
    state = MpcState(next_replan=settings.replan_steps, last_delay=0 if settings.delay_mode != "fixed" else settings.delay,
                     current=res, current_start=0)
    state.replans.append(replan_record(first, 0, res, secs, warm))
    driver = driver or SimulatedDelay(planner, settings)
    bar = progress.task("execute (MPC)", total=total_steps * CONTROL_DT) if progress else None
    t0 = time.perf_counter()
    if hasattr(driver, "begin"):
        driver.begin(state)
    try:
        while not mpc_done(state, total_steps):
            mpc_step(state, sim, driver, settings)
            if bar:
                n = len(scene.goals)  # goals are reached in order: the distinct ones are the first reaches
                goals = metrics.goals_text({"goals_visited": min(sim.goals_reached, n), "goals_total": n,
                                            "goals_reached": sim.goals_reached})
                bar.update(state.step * CONTROL_DT, info=f"goals {goals}, replans {len(state.replans)}")
    finally:
        if hasattr(driver, "close"):
            driver.close()
    wall = time.perf_counter() - t0
    log = sim.log.arrays()
    out = compute_metrics(log, state.replans, scene, "mpc", wall, sim.goals_reached, scenario.name)
    err = metrics.tracking_errors(log["base_pos"], log["base_quat"], log["feet_pos"], log["ref_base_pos"],
                                  log["ref_base_rpy"], log["ref_feet_pos"])
    out["replan_jump_base_pos_m"] = replan_jump(err["base_pos_err_m"], state.replans)
    out["replan_jump_feet_m"] = replan_jump(err["feet_err_m"], state.replans)
    out.update(delay_stats(state.replans))
    out["delay"] = settings.delay_mode if settings.delay_mode != "fixed" else int(settings.delay)
    out["match_old_ref"] = bool(settings.match_old_ref)
    out["predict_start"] = bool(settings.predict_start)
    out["replan_on_goal"] = bool(settings.replan_on_goal)
    out["warm_replans"] = int(sum(r.warm for r in state.replans))
    out["missed_replans"] = int(state.missed)
    out["foothold_moves"] = int(sim.foothold_moves)
    out["compile_seconds"] = float(compile_s or 0.0)  # tracing + compiling (or loading from the cache) the planners
    out["first_plan_seconds"] = float(secs)
    out["fallback_replans"] = int(getattr(planner, "fallbacks", 0))
    out["fallback_replans_kept"] = int(getattr(planner, "fallbacks_kept", 0))
    out["fallback_replans_skipped"] = int(getattr(planner, "fallbacks_skipped", 0))
    if hasattr(driver, "stats"):
        out.update(driver.stats())
    return ExecuteOutput(log, state.replans, out, scene, cfg, sim.model)
