"""The MPC state machine (stages.execute.mpc) driven by a fake planner and a fake simulation: delay
handling, goal switching and wrap-around, replan timing, warm-start hand-over, the real-time driver.
No shipped artifacts, no MuJoCo."""

from types import SimpleNamespace

import numpy as np
import pytest

from stages.execute.mpc import MpcSettings, MpcState, SimulatedDelay, mpc_done, mpc_step
from stages.execute.realtime import RealtimeDriver
from stages.execute.run import reference_from_plan
from stages.plan.start import standing_history
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import rpy_to_quat

T = 100


def _plan(tag: float):
    """A plan result: T standing steps; ``tag`` marks it (best_reward)."""
    h = standing_history(T)
    return SimpleNamespace(best_abs=AbsTrajectory(*(np.asarray(a, float) for a in h)), best_reward=tag,
                           best_rel=np.zeros((T, 22)), best_z=np.zeros(80))


class FakePlanner:
    def __init__(self, seconds=0.1):
        self.requests = []
        self.seconds = seconds

    def plan(self, request):
        self.requests.append(request)
        return _plan(float(len(self.requests))), self.seconds, request.previous is not None


class FakeRunner:
    def __init__(self):
        self.reference = None
        self.ref_t = 0
        self.swaps = []  # (step, start index, tag of the plan)

    def set_reference(self, ref, start_index=0):
        self.reference, self.ref_t = ref, start_index


class FakeSim:
    """Steps count up; the base reaches goal i at the steps in ``reach_at``."""

    def __init__(self, goals=((1.0, 0.0), (2.0, 0.0)), reach_at=(), fall_at=None):
        self.scene = SimpleNamespace(goals=goals)
        self.goal_index = 0
        self.plan_index = 0
        self.goals_reached = 0
        self.runner = FakeRunner()
        h = standing_history(3)
        self.log = SimpleNamespace(base_pos=list(h.base_pos), base_rpy=list(h.base_rpy), feet_pos=list(h.feet_pos),
                                   contact=list(h.contact))
        self.steps = 0
        self.reach_at = set(reach_at)
        self.fall_at = fall_at

    def reference(self, start, plan_abs, joint_pos0=None, active_from=0):
        return reference_from_plan(start, plan_abs, joint_pos0)

    def step(self):
        self.steps += 1
        self.runner.ref_t += 1
        if self.steps in self.reach_at:
            self.goal_index = (self.goal_index + 1) % len(self.scene.goals)
            self.goals_reached += 1
        for k in ("base_pos", "base_rpy", "feet_pos", "contact"):
            getattr(self.log, k).append(getattr(self.log, k)[-1])
        return SimpleNamespace(fell=self.fall_at is not None and self.steps >= self.fall_at)


def _reference(plan):
    a = plan.best_abs
    return SimpleNamespace(base_pos=a.base_pos, base_quat=rpy_to_quat(a.base_rpy), feet_pos=a.feet_pos, contact=a.contact,
                           length=a.base_pos.shape[0])


def _run(settings, steps, sim=None, planner=None, driver=None):
    sim = sim or FakeSim()
    planner = planner or FakePlanner()
    first = _plan(0.0)
    sim.runner.set_reference(_reference(first), 0)
    state = MpcState(next_replan=settings.replan_steps, last_delay=settings.delay if settings.delay_mode == "fixed" else 0,
                     current=first, current_start=0)
    driver = driver or SimulatedDelay(planner, settings)
    while not mpc_done(state, steps):
        mpc_step(state, sim, driver, settings)
    return state, sim, planner


def test_fixed_delay_applies_plans_late_from_their_own_step():
    s = MpcSettings(horizon_steps=T, replan_steps=50, delay=15)
    state, sim, planner = _run(s, 200)
    assert [r.step for r in planner.requests] == [50, 100, 150]  # one optimisation per 50 steps
    assert [(r.step, r.active_step, r.delay_steps) for r in state.replans] == [(50, 65, 15), (100, 115, 15), (150, 165, 15)]
    assert sim.runner.ref_t == 15 + (200 - 165)  # the last plan runs from its own step 15
    # the match-old-reference window is the expected delay: new-plan steps 0..15
    assert all(r.old_mask.sum() == 16 and r.old_mask[:16].all() for r in planner.requests)
    assert sim.plan_index == 3 and state.missed == 0


def test_auto_delay_rounds_the_measured_time_up_and_a_slow_plan_misses_slots():
    s = MpcSettings(horizon_steps=T, replan_steps=50, delay=0, delay_mode="auto")
    state, _, _ = _run(s, 120, planner=FakePlanner(seconds=0.101))  # 5.05 control steps -> 6
    assert [r.delay_steps for r in state.replans] == [6, 6]
    # longer than a replan period (1.5 s = 75 steps): applied when it is done, as --realtime does, and the
    # next optimisation starts then; the slot that passed meanwhile is missed
    state, _, planner = _run(s, 260, planner=FakePlanner(seconds=1.5))
    assert [(r.step, r.active_step, r.delay_steps) for r in state.replans] == [(50, 125, 75), (125, 200, 75)]
    assert [r.step for r in planner.requests] == [50, 125, 200] and state.missed == 2


def test_zero_delay_and_match_old_ref_off():
    s = MpcSettings(horizon_steps=T, replan_steps=25, delay=0, match_old_ref=False)
    state, _, planner = _run(s, 60)
    assert [(r.step, r.active_step) for r in state.replans] == [(25, 25), (50, 50)]
    assert all(r.old_ref is None and r.old_mask is None for r in planner.requests)


def test_goal_switching_wraps_and_each_plan_gets_the_active_goal():
    goals = ((1.0, 0.0), (2.0, 0.0), (3.0, 0.0))
    sim = FakeSim(goals=goals, reach_at=(30, 70, 120, 160))
    s = MpcSettings(horizon_steps=T, replan_steps=50, delay=15)
    _, sim, planner = _run(s, 200, sim=sim)
    # goal index at steps 50, 100, 150: 1 (after 30), 2 (after 70), 0 (after 120: wrapped)
    assert [r.goal for r in planner.requests] == [goals[1], goals[2], goals[0]]
    assert sim.goals_reached == 4


def test_replan_on_goal_starts_an_optimisation_at_once():
    sim = FakeSim(reach_at=(30,))
    s = MpcSettings(horizon_steps=T, replan_steps=50, delay=15, replan_on_goal=True)
    _, _, planner = _run(s, 120, sim=sim)
    assert [r.step for r in planner.requests][:2] == [30, 80]
    # without it the optimisation waits for its slot
    _, _, planner = _run(MpcSettings(horizon_steps=T, replan_steps=50, delay=15), 120, sim=FakeSim(reach_at=(30,)))
    assert [r.step for r in planner.requests] == [50, 100]


def test_warm_start_hand_over_gets_the_executed_plan_and_elapsed_steps():
    s = MpcSettings(horizon_steps=T, replan_steps=50, delay=15)
    state, _, planner = _run(s, 170)
    reqs = planner.requests
    assert reqs[0].previous.best_reward == 0.0 and reqs[0].elapsed == 50  # the first plan, started at step 0
    assert reqs[1].previous.best_reward == 1.0 and reqs[1].elapsed == 50  # the plan from step 50
    assert [r.warm for r in state.replans] == [True, True, True]


def test_a_fall_stops_the_loop():
    state, sim, _ = _run(MpcSettings(horizon_steps=T, replan_steps=50, delay=15), 500, sim=FakeSim(fall_at=70))
    assert state.fell and state.step == 70


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


class SlowFuture:
    """Done once the fake clock passes ``ready_t``."""

    def __init__(self, clock, ready_t, value):
        self.clock, self.ready_t, self.value = clock, ready_t, value

    def done(self):
        return self.clock.t >= self.ready_t

    def result(self):
        return self.value


@pytest.mark.parametrize("plan_s,expected_delay", [(0.05, 3), (0.31, 16), (1.31, 66)])
def test_realtime_driver_applies_plans_when_they_are_ready(plan_s, expected_delay):
    clock = FakeClock()
    s = MpcSettings(horizon_steps=150, replan_steps=50, delay=0, delay_mode="realtime")
    planner = FakePlanner(seconds=plan_s)
    driver = RealtimeDriver(planner, s, clock=clock, sleep=clock.sleep)

    def start(pending, state):  # the "thread": the result is there plan_s seconds after the start
        value = planner.plan(pending.request)
        pending.handle = SlowFuture(clock, clock.t + plan_s, value)

    driver.start = start
    state, _, _ = _run(s, 200, driver=driver)
    driver.close()
    delays = [r.delay_steps for r in state.replans]
    assert delays[0] == expected_delay
    assert clock.t == pytest.approx(199 * 0.02, abs=1e-6)  # paced to the wall clock
    assert driver.late_steps == 0
    if plan_s > 1.0:  # longer than the replan period: the next optimisation starts at once, a slot was missed
        assert state.replans[1].step == state.replans[0].active_step and state.missed >= 1


def test_mpc_planner_plans_first_with_the_thesis_budget_and_replans_with_its_own(monkeypatch):
    """MpcPlanner: the first plan with the plan config's iterations/samples, every later replan with
    mpc.replan_iterations/replan_samples, warm (a WarmStart) only with warm_start and a model that
    encodes. Iteration counts are runtime inputs: one planner per sample count, each plan with its count."""
    from stages.execute import planning
    from stages.execute.mpc import PlanRequest
    from stages.plan.stage import default_config

    made = {}

    class SpecPlanner:
        def __init__(self, spec):
            self.spec, self.dim, self.calls = spec, 8, []

        def plan(self, start, task, key, warm=None, iterations=None):
            self.calls.append((iterations, warm))
            return SimpleNamespace(best_z=np.zeros(8), best_rel=np.zeros((T, 22))), 0.0

    def fake_cached(model, spec):
        return made.setdefault(spec.samples_per_component, SpecPlanner(spec))

    monkeypatch.setattr(planning, "cached_planner", fake_cached)
    monkeypatch.setattr(planning, "build_task", lambda sc, cfg, T: "task")
    model = SimpleNamespace(kind="autoregressive", dt=0.02, latent_dim=4, steps_per_latent=25,
                            num_latents=lambda T: 2, encode=lambda rel, context: np.zeros(4, np.float32))
    cfg = {**default_config(), "iterations": 70, "samples": 50, "horizon_s": 2.0}
    first = PlanRequest(SimpleNamespace(context=np.zeros(3)), None, None, None, 0, None, 0)
    later = first._replace(previous=SimpleNamespace(best_z=np.zeros(8), best_rel=np.zeros((T, 22))), elapsed=50)
    for warm_start in (False, True):
        made.clear()
        p = planning.MpcPlanner(model, SimpleNamespace(), cfg, key=np.zeros(2, np.uint32), replan_steps=50,
                                replan_iterations=5, replan_samples=20, warm_start=warm_start)
        p._encode = lambda rel, ctx, last: np.zeros(8, np.float32)
        _, _, w0 = p.plan(first)
        _, _, w1 = p.plan(later)
        assert set(made) == {50, 20} and not w0 and w1 == warm_start
        assert made[50].calls == [(70, None)] and [n for n, _ in made[20].calls] == [5]
        assert (made[20].calls[0][1] is not None) == warm_start
    # a model without an encoder replans cold even with warm_start
    made.clear()
    plain = SimpleNamespace(kind="spline", dt=0.02)
    p = planning.MpcPlanner(plain, SimpleNamespace(), cfg, key=np.zeros(2, np.uint32), replan_steps=50,
                            replan_iterations=5, replan_samples=20, warm_start=True)
    assert p.plan(later)[2] is False and made[20].calls == [(5, None)]


def test_a_replan_that_violates_is_planned_again_with_the_first_plans_budget(monkeypatch):
    """MpcPlanner fallback: only a replan whose best plan has violation steps is planned again (cold,
    the first plan's budget); the second plan is kept when it has fewer violations (or, as many, more reward)."""
    from stages.execute import planning
    from stages.execute.mpc import PlanRequest
    from stages.plan.stage import default_config

    made = {}
    script = {}  # (iterations, samples) -> list of (violation steps, reward) answers in call order
    seconds = {}  # (iterations, samples) -> the seconds each call reports (0 if not given)

    class ScriptedPlanner:  # one per sample count; answers per (iterations, samples) in call order
        def __init__(self, spec):
            self.spec, self.dim, self.calls = spec, 8, {}

        def plan(self, start, task, key, warm=None, iterations=None):
            k = (iterations, self.spec.samples_per_component)
            n = self.calls[k] = self.calls.get(k, 0) + 1
            v, r = script[k][n - 1]
            return SimpleNamespace(violations={"obstacle_violation_steps": 0, "step_obstacle_violation_steps": v},
                                   best_reward=r, tag=(iterations, n)), seconds.get(k, 0.0)

    monkeypatch.setattr(planning, "cached_planner", lambda model, spec: made.setdefault(
        spec.samples_per_component, ScriptedPlanner(spec)))
    monkeypatch.setattr(planning, "build_task", lambda sc, cfg, T: "task")
    model = SimpleNamespace(kind="spline", dt=0.02)
    cfg = {**default_config(), "iterations": 70, "samples": 50, "horizon_s": 2.0}
    first = PlanRequest(SimpleNamespace(context=np.zeros(3)), None, None, None, 0, None, 0)
    later = first._replace(previous=SimpleNamespace(), elapsed=50)
    # first plan violates (never re-planned); replan 1 clean; replan 2 violates and the fallback is
    # cleaner (kept); replan 3 violates and the fallback is worse (dropped)
    script[(70, 50)] = [(4, 0.0), (0, -5.0), (9, 1.0)]
    script[(5, 20)] = [(0, 1.0), (3, 2.0), (2, 0.0)]
    p = planning.MpcPlanner(model, SimpleNamespace(), cfg, key=np.zeros(2, np.uint32), replan_steps=50,
                            replan_iterations=5, replan_samples=20, fallback=True)
    tags = [p.plan(r)[0].tag for r in (first, later, later, later)]
    assert tags == [(70, 1), (5, 1), (70, 2), (5, 3)]
    assert p.fallbacks == 2 and p.fallbacks_kept == 1
    # switched off: never planned again
    made.clear()
    script[(70, 50)] = [(4, 0.0)]
    script[(5, 20)] = [(3, 0.0)]
    p = planning.MpcPlanner(model, SimpleNamespace(), cfg, key=np.zeros(2, np.uint32), replan_steps=50,
                            replan_iterations=5, replan_samples=20, fallback=False)
    assert [p.plan(r)[0].tag for r in (first, later)] == [(70, 1), (5, 1)] and p.fallbacks == 0
    # realtime (fallback_within_s = the replan interval): skipped while the first-budget plan is slower
    # than the interval, planned again when it fits
    for first_s, tags, counts in ((3.0, [(70, 1), (5, 1)], (0, 1)), (0.5, [(70, 1), (70, 2)], (1, 0))):
        made.clear()
        seconds[(70, 50)] = first_s
        script[(70, 50)] = [(0, 0.0), (0, 1.0)]
        script[(5, 20)] = [(3, 0.0)]
        p = planning.MpcPlanner(model, SimpleNamespace(), cfg, key=np.zeros(2, np.uint32), replan_steps=50,
                                replan_iterations=5, replan_samples=20, fallback=True, fallback_within_s=1.0)
        assert [p.plan(r)[0].tag for r in (first, later)] == tags
        assert (p.fallbacks, p.fallbacks_skipped) == counts
    # a cheaper fallback (fallback_iterations 20: the first plan's planner at 20 iterations), and in realtime its expected time is the
    # first plan's scaled by 20/70 until one has run, then the last one's
    made.clear()
    seconds[(70, 50)], seconds[(20, 50)] = 2.8, 1.4  # first expected 2.8 s * 20 / 70 = 0.8 s: fits; then 1.4 s: not
    script[(70, 50)] = [(0, 0.0)]
    script[(20, 50)] = [(0, 5.0), (0, 6.0)]
    script[(5, 20)] = [(3, 0.0), (3, 0.0), (3, 0.0)]
    p = planning.MpcPlanner(model, SimpleNamespace(), cfg, key=np.zeros(2, np.uint32), replan_steps=50,
                            replan_iterations=5, replan_samples=20, fallback=True, fallback_iterations=20,
                            fallback_within_s=1.0)
    assert [p.plan(r)[0].tag for r in (first, later, later)] == [(70, 1), (20, 1), (5, 2)]
    assert (p.fallbacks, p.fallbacks_kept, p.fallbacks_skipped) == (1, 1, 1)


def test_blend_switch_moves_from_the_old_reference_to_the_new_plan():
    from stages.execute.mpc import blend_switch

    n = 40
    new = AbsTrajectory(np.tile([1.0, 0.0, 0.3], (n, 1)), np.tile([0.0, 0.0, np.pi - 0.05], (n, 1)),
                        np.ones((n, 4, 3)), np.ones((n, 4)))
    old = AbsTrajectory(np.tile([0.0, 0.0, 0.3], (n, 1)), np.tile([0.0, 0.0, -np.pi + 0.05], (n, 1)),
                        np.zeros((n, 4, 3)), np.zeros((n, 4)))
    valid = np.ones(n)
    out = blend_switch(new, old, valid, d=15, steps=4)
    x = out.base_pos[:, 0]
    assert np.all(x[:15] == 1.0) and np.all(x[19:] == 1.0)  # before d (not followed) and after the blend
    assert x[15:19] == pytest.approx([0.2, 0.4, 0.6, 0.8])
    # headings blend the short way round (through pi, not through 0)
    yaw = np.mod(out.base_rpy[15:19, 2] + np.pi, 2 * np.pi) - np.pi
    assert np.all(np.abs(np.abs(yaw) - np.pi) <= 0.05 + 1e-9)
    assert out.contact[15:19, 0].tolist() == [0.0, 0.0, 1.0, 1.0]  # the old pattern while its weight is larger
    # the old reference's end stops the blend; steps=0 changes nothing
    short = blend_switch(new, old, np.r_[np.ones(2), np.zeros(n - 2)], d=15, steps=4)
    assert short.base_pos[15:19, 0] == pytest.approx([0.2, 0.4, 1.0, 1.0])
    assert blend_switch(new, old, valid, d=15, steps=0) is new


def test_the_loop_blends_a_new_plan_in_when_asked():
    class ShiftedPlanner(FakePlanner):
        def plan(self, request):
            res, secs, warm = super().plan(request)
            b = res.best_abs
            res.best_abs = b._replace(base_pos=b.base_pos + [0.1, 0.0, 0.0])  # every replan 10 cm ahead
            return res, secs, warm

    for steps, expect in ((0, [0.1] * 3), (3, [0.025, 0.05, 0.075])):
        s = MpcSettings(horizon_steps=T, replan_steps=50, delay=15, blend_steps=steps)
        state, sim, _ = _run(s, 66, planner=ShiftedPlanner())
        ref, first = sim.runner.reference, _plan(0.0).best_abs
        # reference step k = plan step k - 1; the plan is applied at its step 15: plan steps 15.. = ref 16..
        dx = np.asarray(ref.base_pos)[16:19, 0] - first.base_pos[15:18, 0]
        assert dx == pytest.approx(expect, abs=1e-6)


def test_context_clip_bounds_the_decoder_context_but_not_contacts_or_the_measured_state():
    """mpc.context_clip: a replan's decoder context is clipped to the VAE's training mean +- k std (the
    policy's roll and pitch of a few hundredths of a radian are tens of std outside the dataset's); the
    contact columns and the measured absolute state are left as they are; off for k = 0 or without
    context statistics (spline VAE)."""
    from stages.execute.planning import clip_context, context_bounds
    from stages.robot.representation import CONTACT, CTX_DIM
    from stages.vae.api import StartState

    mean, std = np.zeros(CTX_DIM, np.float32), np.full(CTX_DIM, 0.1, np.float32)
    model = SimpleNamespace(norm=SimpleNamespace(mean=mean, std=std))
    assert context_bounds(model, 0.0) is None and context_bounds(SimpleNamespace(), 3.0) is None
    lo, hi = context_bounds(model, 3.0)
    ctx = np.full((2, CTX_DIM), 5.0, np.float32)
    ctx[:, 3] = -2.0  # roll far below
    start = StartState(ctx, np.zeros(22, np.float32), np.ones(3, np.float32), np.full(3, 0.5, np.float32),
                       np.zeros((4, 3), np.float32), np.ones(4, np.float32))
    out = clip_context(start, lo, hi)
    np.testing.assert_allclose(out.context[:, 0], 0.3, rtol=1e-6)
    np.testing.assert_allclose(out.context[:, 3], -0.3, rtol=1e-6)
    assert np.all(out.context[:, CONTACT] == 5.0)  # contacts untouched
    assert np.all(out.base_rpy == 0.5) and np.all(out.base_pos == 1.0)  # the measured state as it was
    assert np.all(start.context[:, 0] == 5.0)  # the input is not modified


def _walking_plan(tag: float, speed: float = 0.01):
    """T steps walking along x at ``speed`` m per control step (standing pose otherwise)."""
    p = _plan(tag)
    a = p.best_abs
    dx = speed * (np.arange(T) + 1)[:, None]
    p.best_abs = a._replace(base_pos=a.base_pos + np.c_[dx, np.zeros((T, 2))],
                            feet_pos=a.feet_pos + np.c_[dx, np.zeros((T, 2))][:, None, :])
    return p


class WalkingPlanner(FakePlanner):
    def plan(self, request):
        self.requests.append(request)
        return _walking_plan(float(len(self.requests))), self.seconds, request.previous is not None


def test_anchor_moves_a_trajectory_rigidly_onto_the_measured_pose():
    from stages.execute.mpc import anchor

    n = 5
    traj = AbsTrajectory(np.c_[np.arange(n) * 0.1, np.zeros(n), np.full(n, 0.3)], np.tile([0.01, 0.02, 0.0], (n, 1)),
                         np.tile([[0.2, 0.1, 0.0]], (n, 4, 1)), np.ones((n, 4)))
    out = anchor(traj, np.array([0.0, 0.0]), 0.0, np.array([1.0, 2.0]), np.pi / 2)
    # base x axis -> world y axis, shifted by (1, 2); heights, roll, pitch and contacts untouched
    np.testing.assert_allclose(out.base_pos[:, :2], np.c_[np.ones(n), 2.0 + np.arange(n) * 0.1], atol=1e-12)
    np.testing.assert_allclose(out.feet_pos[0, 0], [0.9, 2.2, 0.0], atol=1e-12)
    assert np.all(out.base_pos[:, 2] == 0.3) and np.all(out.base_rpy[:, :2] == traj.base_rpy[:, :2])
    np.testing.assert_allclose(out.base_rpy[:, 2], np.pi / 2)
    assert np.all(out.contact == 1.0)
    # the same pose: nothing moves
    same = anchor(traj, np.array([0.3, 0.0]), 0.0, np.array([0.3, 0.0]), 0.0)
    np.testing.assert_allclose(same.base_pos, traj.base_pos, atol=1e-12)


def test_predict_start_plans_from_the_state_expected_at_the_switch_and_applies_it_from_its_start():
    """mpc.predict_start: a replan started at step s with delay d starts from the reference's state at
    ref_t + d, anchored on the measured pose; its plan is applied at s + d from its own step 0, and the
    match-old-reference window is the step after its start."""
    s = MpcSettings(horizon_steps=T, replan_steps=50, delay=15, predict_start=True)
    sim = FakeSim()
    planner = WalkingPlanner()
    first = _walking_plan(0.0)
    sim.runner.set_reference(_reference(first), 0)
    ref0 = np.asarray(sim.runner.reference.base_pos)[:, 0].copy()
    state = MpcState(next_replan=50, last_delay=15, current=first, current_start=0)
    driver = SimulatedDelay(planner, s)
    while not mpc_done(state, 170):
        mpc_step(state, sim, driver, s)
    r0, r1 = planner.requests[:2]
    measured_x = float(standing_history(3).base_pos[-1][0])  # the fake robot never moves
    # request at step 50: ref_t 50; the predicted start is 15 reference steps on, from the measured pose
    assert r0.start.base_pos[0] == pytest.approx(measured_x + ref0[65] - ref0[50], abs=1e-6)
    assert r0.old_mask.sum() == 1 and r0.old_mask[0] == 1.0
    assert [(r.step, r.active_step, r.delay_steps) for r in state.replans] == [(50, 65, 15), (100, 115, 15), (150, 165, 15)]
    # applied at step 65 from its step 0: five steps later the robot is compared with reference step 5
    assert sim.runner.ref_t == 170 - 165
    assert r1.elapsed == 50  # warm-start hand-over: the previous plan's start belongs to step 65, this one's to 115
    assert state.current_start == 165
    # off: the measured start and the delay window as before
    _, _, plain = _run(MpcSettings(horizon_steps=T, replan_steps=50, delay=15), 60, planner=WalkingPlanner())
    assert plain.requests[0].start.base_pos[0] == pytest.approx(measured_x, abs=1e-6)
    assert plain.requests[0].old_mask.sum() == 16


def test_predict_start_with_a_realtime_driver_holds_an_early_plan_and_skips_ahead_for_a_late_one():
    clock = FakeClock()
    s = MpcSettings(horizon_steps=150, replan_steps=50, delay=0, delay_mode="realtime", predict_start=True)
    times = iter([0.5, 0.2, 0.8])  # replan 1 sets the expected delay (25 steps); 2 is early; 3 is late
    planner = WalkingPlanner()
    driver = RealtimeDriver(planner, s, clock=clock, sleep=clock.sleep)

    def start(pending, state):
        value = planner.plan(pending.request)
        pending.handle = SlowFuture(clock, clock.t + next(times), value)

    driver.start = start
    sim = FakeSim()
    first = _walking_plan(0.0)
    sim.runner.set_reference(_reference(first), 0)
    state = MpcState(next_replan=50, last_delay=0, current=first, current_start=0)
    while not mpc_done(state, 200):
        mpc_step(state, sim, driver, s)
    driver.close()
    measured_x = float(standing_history(3).base_pos[-1][0])
    # replan 1: no delay measured yet, so no prediction; applied when ready (0.5 s = 25 steps). Replans 2
    # and 3 start from the state 25 steps ahead (0.01 m per step): 2 is ready after 10 steps and held until
    # its step 125; 3 is ready after 40, 15 steps late, and is followed from its step 15
    assert planner.requests[0].start.base_pos[0] == pytest.approx(measured_x, abs=1e-6)
    assert [r.start.base_pos[0] - measured_x for r in planner.requests[1:]] == pytest.approx([0.25, 0.25], abs=1e-6)
    # the times the plans start at (moving obstacles are placed for them): the predicted step, simulated time
    assert [r.start_step - r.step for r in planner.requests] == [0, 25, 25]
    assert [(r.step, r.active_step) for r in state.replans] == [(50, 75), (100, 125), (150, 190)]
    assert state.current_start == 175 and sim.runner.ref_t == 15 + (200 - 190)


@pytest.mark.parametrize("R,delay", [(10, 7), (25, 15), (50, 15)])
def test_every_replan_rate_keeps_slots_delays_switches_and_predicted_starts_consistent(R, delay):
    """mpc.replan_steps 10, 25 and 50 (0.2, 0.5, 1 s) with a fixed delay below the period and the predicted
    start: an optimisation on every slot, each started from the reference's state ``delay`` steps ahead
    (the step it is applied at, its start_step) and applied there from its own step 0, the match-old-
    reference window the step after the start, no slot missed."""
    s = MpcSettings(horizon_steps=T, replan_steps=R, delay=delay, predict_start=True)
    sim, planner = FakeSim(), WalkingPlanner()
    first = _walking_plan(0.0)
    sim.runner.set_reference(_reference(first), 0)
    state = MpcState(next_replan=R, last_delay=delay, current=first, current_start=0)
    driver = SimulatedDelay(planner, s)
    steps = 4 * R + delay + 3
    while not mpc_done(state, steps):
        mpc_step(state, sim, driver, s)
    slots = list(range(R, steps, R))
    assert [r.step for r in planner.requests] == slots and [r.start_step for r in planner.requests] == [k + delay for k in slots]
    assert [(r.step, r.active_step, r.delay_steps) for r in state.replans] == [(k, k + delay, delay) for k in slots
                                                                                 if k + delay < steps]
    assert state.missed == 0 and sim.runner.ref_t == steps - state.replans[-1].active_step  # followed from its step 0
    assert all(r.old_mask.sum() == 1 and r.old_mask[0] == 1.0 for r in planner.requests)
    # each plan walks 0.01 m a step from its start: the predicted start is the reference `delay` steps on
    xs = [r.start.base_pos[0] for r in planner.requests]
    measured_x = float(standing_history(3).base_pos[-1][0])
    assert xs == pytest.approx([measured_x + 0.01 * delay] * len(xs), abs=1e-6)
    assert [r.elapsed for r in planner.requests[1:]] == [R] * (len(slots) - 1)  # warm starts move on one period


def test_a_fixed_delay_must_be_shorter_than_the_replan_period():
    """Delay 15 at replan 10: the plan of one slot would land after the next slot, so the predicted start,
    the old-reference window and the slots disagree. The execute config refuses it in one line (MPC only);
    MpcSettings refuses it too; --delay auto and --realtime let a slow plan miss slots instead."""
    from stages.errors import UsageError
    from stages.execute import stage
    from stages.plan.scenario import load_scenario

    sc = load_scenario("slalom")
    with pytest.raises(UsageError) as e:
        stage.resolve_config(sc, mode="mpc", sets=["mpc.replan_steps=10"], options={"mpc.delay": 15})
    msg = str(e.value)
    assert "mpc.delay (--delay 15) must be shorter than mpc.replan_steps (10)" in msg and "--delay 9" in msg and "\n" not in msg
    for R, d in ((10, 9), (25, 15), (50, 15)):
        ex = stage.resolve_config(sc, mode="mpc", sets=[f"mpc.replan_steps={R}"], options={"mpc.delay": d})["execute"]
        assert (ex["mpc"]["replan_steps"], ex["mpc"]["delay"]) == (R, d)
    auto = stage.resolve_config(sc, mode="mpc", sets=["mpc.replan_steps=10"], options={"mpc.delay_mode": "auto"})
    assert auto["execute"]["mpc"]["delay_mode"] == "auto"
    assert stage.resolve_config(sc, mode="open_loop", sets=["mpc.replan_steps=10"])["execute"]["mode"] == "open_loop"
    with pytest.raises(ValueError, match="fixed delay"):
        MpcSettings(horizon_steps=T, replan_steps=10, delay=15)


def test_mpc_planner_tasks_see_moving_obstacles_at_the_replans_start_time(monkeypatch):
    """MpcPlanner.task: a moving scene's task carries the plan's start time (request.start_step x 0.02 s);
    a waypoint motion is linearised again at every replan (its segment at that time); a static scene's
    task is the cached one, unchanged."""
    from stages.execute import planning
    from stages.execute.mpc import PlanRequest
    from stages.plan.scenario import parse_scenario
    from stages.plan.stage import default_config

    monkeypatch.setattr(planning, "cached_planner", lambda model, spec: SimpleNamespace(spec=spec, dim=8))
    cfg = {**default_config(), "iterations": 70, "samples": 50, "horizon_s": 2.0}
    model = SimpleNamespace(kind="spline", dt=0.02)
    wp = {"waypoints": [[0.0, 1.0, -1.0], [1.0, 1.0, 1.0], [2.0, 3.0, 1.0]]}
    moving = parse_scenario({"name": "m", "goals": {"end": [2.0, 0.0]},
                             "obstacles": {"circles": [{"radius": 0.2, "motion": wp}]}})
    p = planning.MpcPlanner(model, moving, cfg, key=np.zeros(2, np.uint32), replan_steps=25)
    early, late = p.task((2.0, 0.0), t0=0.5), p.task((2.0, 0.0), t0=1.5)
    assert float(early.t0) == 0.5 and float(late.t0) == 1.5
    np.testing.assert_allclose(early.obstacles.circle_velocity[0], [0.0, 2.0])
    np.testing.assert_allclose(late.obstacles.circle_velocity[0], [2.0, 0.0])
    for task, t0, where in ((early, 0.5, [1.0, 0.0]), (late, 1.5, [2.0, 1.0])):
        o = task.obstacles
        np.testing.assert_allclose(o.circle_center[0] + t0 * o.circle_velocity[0], where, atol=1e-5)
    assert early.goal_field is late.goal_field  # computed once per goal
    # the requests carry the start step: the loop's predicted start (test above), the first plan's 0
    assert PlanRequest(None, None, None, None, 0, None, 0).start_step == 0
    static = parse_scenario({"name": "s", "goals": {"end": [2.0, 0.0]}, "obstacles": {"circles": [
        {"center": [1.0, 0.0], "radius": 0.2}]}})
    ps = planning.MpcPlanner(model, static, cfg, key=np.zeros(2, np.uint32), replan_steps=25)
    assert ps.task((2.0, 0.0), t0=3.0) is ps.task((2.0, 0.0)) and float(ps.task((2.0, 0.0)).t0) == 0.0
