"""Planner reward terms (stages/plan/rewards.py, obstacles.py): values on hand-made trajectories
worked out by hand, and gradients against central finite differences (float64)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stages.plan import rewards as R
from stages.plan.obstacles import (
    inside,
    make_obstacles,
    margin_penalty,
    rect_potential,
    signed_distances,
    smoothstep,
)
from stages.plan.planner import build_task
from stages.plan.scenario import parse_scenario
from stages.robot.representation import AbsTrajectory, abs_to_rel
from stages.vae.api import Decoded, start_state_from_abs

DT = 0.02
STATIC = R.RewardStatic()


def straight(T=10, v=(0.0, 0.0), yaw=0.0, z_feet=0.022, contact=1.0, start_xy=(0.0, 0.0)):
    """A hand-made plan: base moving at constant world velocity v, heading yaw, feet rigidly attached."""
    t = (np.arange(T) + 1) * DT
    base = np.zeros((T, 3))
    base[:, 0] = start_xy[0] + v[0] * t
    base[:, 1] = start_xy[1] + v[1] * t
    base[:, 2] = 0.29
    rpy = np.zeros((T, 3))
    rpy[:, 2] = yaw
    off = np.array([[0.19, 0.14], [0.19, -0.14], [-0.19, 0.14], [-0.19, -0.14]])
    c, s = np.cos(yaw), np.sin(yaw)
    off = off @ np.array([[c, s], [-s, c]])
    feet = np.zeros((T, 4, 3))
    feet[..., :2] = base[:, None, :2] + off[None]
    feet[..., 2] = z_feet
    cont = np.full((T, 4), float(contact))
    traj = AbsTrajectory(base, rpy, feet, cont)
    start_abs = AbsTrajectory(base[:1] - np.array([[v[0] * DT, v[1] * DT, 0]]), rpy[:1], feet[:1] - np.array([v[0] * DT, v[1] * DT, 0]), cont[:1])
    rel = abs_to_rel(AbsTrajectory(*(np.concatenate([a, b]) for a, b in zip(start_abs, traj, strict=True))), DT)[1:]
    return Decoded(rel=jnp.asarray(rel), abs=AbsTrajectory(*map(jnp.asarray, traj)), latents=jnp.zeros((2, 16)), aux={})


def start_of(d: Decoded):
    """A start state one step before the plan's first step."""
    hist = AbsTrajectory(*(np.repeat(np.asarray(a[:1]), 3, axis=0) for a in d.abs))
    s = start_state_from_abs(hist)
    v = np.asarray(d.abs.base_pos[1, :2] - d.abs.base_pos[0, :2])
    return s._replace(base_pos=np.asarray(d.abs.base_pos[0]) - np.r_[v, 0], feet_pos=np.asarray(d.abs.feet_pos[0]) - np.r_[v, 0])


def task_for(yaml_dict=None, **cfg_over):
    from stages.plan.stage import default_config

    sc = parse_scenario({"name": "t", **(yaml_dict or {})})
    cfg = default_config()
    for k, v in cfg_over.items():
        cfg[k].update(v)
    return build_task(sc, cfg, 10)


def term(name, d, task=None, static=STATIC, start=None):
    task = task or task_for()
    return float(R.TERMS[name](d, start if start is not None else start_of(d), task, static))


def test_z_in_range():
    d = straight()._replace(latents=jnp.array([0.0, 2.0, 3.5, -4.0]))
    assert term("z_in_range", d) == pytest.approx(-(0.25 + 1.0) / 4)
    assert term("z_in_range", d, static=R.RewardStatic(kind="spline")) == pytest.approx(-(0.25) / 4)  # z_max 3.5
    g = jax.grad(lambda z: R.r_z_in_range(d._replace(latents=z), None, task_for(), STATIC))(d.latents)
    np.testing.assert_allclose(g, [0.0, 0.0, -0.25, 0.5])


def test_indbias_contact():
    assert term("indbias_contact", straight(contact=1.0)) == 0.0
    assert term("indbias_contact", straight(contact=0.0)) == 0.0
    assert term("indbias_contact", straight(contact=0.5)) == pytest.approx(-(0.25 - 0.01))
    d = straight(contact=0.3)
    g = jax.grad(lambda c: R.r_indbias_contact(d._replace(abs=d.abs._replace(contact=c)), None, task_for(), STATIC))(d.abs.contact)
    np.testing.assert_allclose(g, -(1 - 0.6) / 40, rtol=1e-5)


def test_indbias_slip():
    # feet stuck to a base that moves at 0.1 m/s in x: every foot in contact slips 2 mm per step
    d = straight(v=(0.1, 0.0))
    assert term("indbias_slip", d) == pytest.approx(-((0.002 - 1e-4) - 5e-4), rel=1e-4)
    in_m_per_s = task_for(tolerances={"slip_speed_scale": 50.0})
    assert term("indbias_slip", d, in_m_per_s) == pytest.approx(-((0.1 - 1e-4) - 5e-4), rel=1e-4)
    assert term("indbias_slip", straight(v=(0.1, 0.0), contact=0.0)) == 0.0
    assert term("indbias_slip", straight()) == 0.0  # standing still: no slip


def test_indbias_footz():
    assert term("indbias_footz", straight(z_feet=0.022)) == 0.0
    assert term("indbias_footz", straight(z_feet=0.022 + 0.05)) == pytest.approx(-(0.03 - 1e-6), rel=1e-4)
    assert term("indbias_footz", straight(z_feet=0.2, contact=0.0)) == 0.0  # swing feet may be high


def test_velocity_regularisers():
    assert term("reg_base_angular_z_vel", straight()) == pytest.approx(1.0)
    assert term("reg_base_linear_xy_vel", straight()) == pytest.approx(1.0)
    assert term("reg_base_linear_xy_vel", straight(v=(1.0, 0.0))) == pytest.approx((np.exp(-1) + 1) / 2, rel=1e-5)
    assert term("reg_base_linear_xy_vel", straight(v=(0.0, 1.0), yaw=np.pi / 2)) == pytest.approx((np.exp(-1) + 1) / 2, rel=1e-5)


def test_huber():
    np.testing.assert_allclose(R.huber(jnp.array([0.0, 0.2, -0.2, 0.4, 2.0]), 0.4), [0.0, 0.05, 0.05, 0.2, 1.8], rtol=1e-6)
    g = jax.vmap(jax.grad(lambda a: R.huber(a, 0.4)))(jnp.array([0.2, -3.0, 3.0]))
    np.testing.assert_allclose(g, [0.5, -1.0, 1.0])


def test_goals():
    d = straight(v=(5.0, 0.0))  # base x at step k: 0.1 (k + 1); T = 10: x_end = 1.0, x_mid (index 4) = 0.5
    t = task_for({"goals": {"end": [1.2, 0.0], "mid": [0.5, 0.3], "end_yaw": 0.1}})
    assert term("goal_pos_end", d, t) == pytest.approx(-0.5 * 0.05, rel=1e-5)
    assert term("goal_pos_mid", d, t) == pytest.approx(-0.5 * 0.3**2 / 0.8, rel=1e-5)
    assert term("goal_angle_end", d, t) == pytest.approx(-0.5 * 0.1**2 / 0.8, rel=1e-5)
    # last g_end_steps = 0.2 * 10 = 2 steps, weights 1/2 (x = 0.9) and 1 (x = 1.0)
    assert term("goal_pos_end_steps", d, t) == pytest.approx(-0.5 * (0.5 * 0.3**2 / 0.8 + 0.2**2 / 0.8), rel=1e-5)
    far = task_for({"goals": {"end": [3.0, 0.0]}})
    assert term("goal_pos_end", d, far) == pytest.approx(-0.5 * (2.0 - 0.2), rel=1e-5)
    g = jax.grad(lambda p: R.r_goal_pos_end(d._replace(abs=d.abs._replace(base_pos=p)), None, far, STATIC))(d.abs.base_pos)
    assert float(g[-1, 0]) == pytest.approx(0.5) and float(jnp.abs(g[:-1]).sum()) == 0.0
    wrapped = straight(yaw=2 * np.pi + 0.1)
    assert term("goal_angle_end", wrapped, t) == pytest.approx(-0.5 * 0.0, abs=1e-6)
    none = task_for()
    for name in ("goal_pos_end", "goal_pos_mid", "goal_angle_end", "goal_pos_end_steps"):
        assert term(name, d, none) == 0.0


def test_circle_obstacle_potential():
    t = task_for({"obstacles": {"circles": [{"center": [0.0, 0.0], "radius": 0.5}]}})
    assert term("obs_avoid_base", straight(), t) == pytest.approx(-1.0)  # at the centre: smoothstep(1) = 1
    # 1 - d^2 / (0.5 + 0.1)^2 = 0.5 -> smoothstep(0.5) = 0.5
    d = straight(start_xy=(np.sqrt(0.18), 0.0))
    assert term("obs_avoid_base", d, t) == pytest.approx(-0.5, rel=1e-4)
    assert term("obs_avoid_base", straight(start_xy=(0.61, 0.0)), t) == 0.0
    np.testing.assert_allclose(smoothstep(jnp.array([-1.0, 0.0, 0.25, 1.0, 2.0])), [0, 0, 3 / 16 - 2 / 64, 1, 1])


def test_rectangle_obstacle_potential():
    obs = make_obstacles(rects=[((0.0, 0.0), (1.0, 0.5), 0.0)])
    ells = 0.2 * 0.25 + 0.2 * 0.25**2 + 0.6 * 0.25**3  # point (0.25, 0): a = 2 * 0.25 / 1.0
    expect = float(smoothstep(1 - ells))
    assert float(rect_potential(jnp.array([0.25, 0.0]), obs, 0.0, (2, 4, 6), (1, 1, 3))) == pytest.approx(expect, rel=1e-5)
    rot = make_obstacles(rects=[((1.0, 1.0), (1.0, 0.5), np.pi / 2)])
    assert float(rect_potential(jnp.array([1.0, 1.25]), rot, 0.0, (2, 4, 6), (1, 1, 3))) == pytest.approx(expect, rel=1e-5)
    # the stretch widens the long side more: size (0.6, 1.5), tol 0.25 -> (0.196, 0.304)
    wide = make_obstacles(rects=[((0.0, 0.0), (0.6, 1.5), 0.0)])
    edge_x = (0.6 + 2 * 0.25 * (0.25 + 0.5 * 0.6 / 2.1)) / 2
    assert float(rect_potential(jnp.array([edge_x, 0.0]), wide, 0.25, (2,), (1,))) == pytest.approx(0.0, abs=1e-6)
    assert float(rect_potential(jnp.array([edge_x - 0.01, 0.0]), wide, 0.25, (2,), (1,))) > 0.0
    assert bool(inside(jnp.array([0.29, 0.7]), wide)) and not bool(inside(jnp.array([0.31, 0.0]), wide))


def test_crosswalk_hole_corners():
    """A 1 m x 0.2 m hole (the Crosswalk's, tolerance 0.15): with the step-obstacle degrees (2, 4) of
    Table A.11 a point 1 cm inside the long edge, 3 cm from the end, is barely penalised; the normal
    rectangles' degrees (2, 4, 6) / (1, 1, 3), which examples/scenarios/crosswalk.yaml uses, cover it. The
    centre of the 0.2 m strip between two holes stays free with both."""
    holes = make_obstacles(rects=[((1.0, 0.2), (1.0, 0.2), 0.0), ((1.0, -0.2), (1.0, 0.2), 0.0)])
    near_corner, strip = jnp.array([0.53, 0.11]), jnp.array([1.0, 0.0])
    assert bool(inside(near_corner, holes))
    thesis = float(rect_potential(near_corner, holes, 0.15, (2, 4), (1, 1)))
    sharp = float(rect_potential(near_corner, holes, 0.15, (2, 4, 6), (1, 1, 3)))
    assert thesis < 0.2 and sharp > 0.5
    for expos, weights in (((2, 4), (1, 1)), ((2, 4, 6), (1, 1, 3))):
        assert float(rect_potential(strip, holes, 0.15, expos, weights)) == pytest.approx(0.0, abs=1e-6)


def test_feet_and_additional_points():
    # a circle around the front-left foot only (foot at (0.19, 0.14) when the base is at the origin)
    t = task_for({"obstacles": {"circles": [{"center": [0.19, 0.14], "radius": 0.02}]}})
    assert term("obs_avoid_feet", straight(), t) == pytest.approx(-1.0)
    assert term("obs_avoid_base", straight(), t) == 0.0
    # the 8 box points and 4 knees: base point (0.35, 0.16) and the FL knee (0.19 - 0.175, 0.14)
    t2 = task_for({"obstacles": {"circles": [{"center": [0.35, 0.16], "radius": 0.01},
                                             {"center": [0.015, 0.14], "radius": 0.01}]}},
                  tolerances={"obs_circle_tol": 0.0})
    assert term("obs_avoid_additional", straight(), t2) == pytest.approx(-2.0)
    # rotated by 90 degrees the box point (0.35, 0.16) moves to (-0.16, 0.35)
    t3 = task_for({"obstacles": {"circles": [{"center": [-0.16, 0.35], "radius": 0.01}]}},
                  tolerances={"obs_circle_tol": 0.0})
    assert term("obs_avoid_additional", straight(yaw=np.pi / 2), t3) == pytest.approx(-1.0)


def test_step_obstacles_only_in_contact():
    t = task_for({"step_obstacles": {"rectangles": [{"center": [0.19, 0.14], "size": [0.1, 0.1]}]}},
                 tolerances={"step_obs_rect_tol": 0.0})
    assert term("step_obs_avoid_feet", straight(contact=1.0), t) == pytest.approx(-1.0)
    assert term("step_obs_avoid_feet", straight(contact=0.0), t) == 0.0
    v = R.violations(straight(), t)
    assert int(v["step_obstacle_violation_steps"]) == 10 and int(v["obstacle_violation_steps"]) == 0


def test_signed_distances_are_exact_for_circles_and_rotated_rectangles():
    obs = make_obstacles([((1.0, 0.0), 0.2)], [((0.0, 0.0), (0.4, 0.2), np.pi / 2)], capacity=(2, 2))
    p = jnp.array([[1.5, 0.0], [1.0, 0.1], [0.0, 0.0], [0.0, 0.3], [0.4, 0.5]])
    d = np.asarray(signed_distances(p, obs))
    assert d.shape == (5, 4) and np.all(d[:, [1, 3]] > 1e3)  # the padding is far away
    np.testing.assert_allclose(d[:, 0], [0.3, -0.1, 0.8, np.hypot(1.0, 0.3) - 0.2, np.hypot(0.6, 0.5) - 0.2], atol=1e-6)
    # the 0.4 x 0.2 rectangle turned by 90 degrees spans x in [-0.1, 0.1], y in [-0.2, 0.2]
    np.testing.assert_allclose(d[:, 2], [1.4, 0.9, -0.1, 0.1, np.hypot(0.3, 0.3)], atol=1e-6)


def test_margin_penalty_is_zero_beyond_the_margin_one_at_the_edge_and_grows_inside():
    obs = make_obstacles([], [((0.0, 0.0), (0.2, 1.0), 0.0)])  # a strip spanning x in [-0.1, 0.1]
    x = jnp.array([[0.2, 0.0], [0.16, 0.0], [0.13, 0.0], [0.1, 0.0], [0.05, 0.0], [0.0, 0.0]])
    f = np.asarray(margin_penalty(x, obs, 0.06))
    np.testing.assert_allclose(f, [0.0, 0.0, 0.25, 1.0, (0.11 / 0.06) ** 2, (0.16 / 0.06) ** 2], rtol=1e-5, atol=1e-7)
    # deep inside, right of the centre line: the penalty falls towards the nearest (right) edge, as fast as
    # d/dx ((0.06 + 0.1 - x) / 0.06)^2 = -2 (0.13 / 0.06) / 0.06 at x = 0.03, and not at all along the strip
    g = np.asarray(jax.grad(lambda p: margin_penalty(p, obs, 0.06))(jnp.array([0.03, 0.2])))
    np.testing.assert_allclose(g, [-2 * (0.13 / 0.06) / 0.06, 0.0], rtol=1e-4, atol=1e-6)


def test_step_obstacle_margin_term_counts_feet_in_contact_near_holes():
    # the FL foot at (0.19, 0.14): a hole edge 0.03 m away -> ((0.06 - 0.03) / 0.06)^2 = 0.25 per step
    hole = {"step_obstacles": {"rectangles": [{"center": [0.19, 0.22], "size": [0.5, 0.1]}]}}
    t = task_for(hole, tolerances={"step_obs_margin": 0.06})
    assert term("step_obs_margin_feet", straight(contact=1.0), t) == pytest.approx(-0.25, rel=1e-4)
    assert term("step_obs_margin_feet", straight(contact=0.0), t) == 0.0
    assert term("step_obs_margin_feet", straight(), task_for({}, tolerances={"step_obs_margin": 0.06})) == 0.0


def test_match_old_reference():
    d = straight()
    old = AbsTrajectory(d.abs.base_pos + jnp.array([0.1, 0.0, 0.0]), d.abs.base_rpy,
                        d.abs.feet_pos + jnp.array([0.1, 0.0, 0.0]), d.abs.contact)
    mask = np.zeros(10, np.float32)
    mask[3] = 1.0
    t = task_for().replace(old_ref=old, old_ref_mask=jnp.asarray(mask))
    assert term("match_old_ref_abs", d, t) == pytest.approx(-5 * 0.01 / 21, rel=1e-4)
    assert term("match_old_ref_abs", d, task_for()) == 0.0  # no reference: mask all zero


def test_spline_terms():
    d = straight()
    s = start_of(d)
    sr = np.asarray(s.rel).copy()
    sr[0] += 0.3
    sr[18:22] = [0.0, 1.0, 1.0, 1.0]
    sa = AbsTrajectory(np.asarray(s.base_pos) + [0.1, 0, 0], np.asarray(s.base_rpy) + [0, 0, 2 * np.pi + 0.2],
                       np.asarray(s.feet_pos), np.asarray(s.contact))
    aux = {"start_rel": jnp.asarray(sr), "start_abs": AbsTrajectory(*map(jnp.asarray, sa)),
           "dphase": jnp.array([0.25, 0.25 + 4 * 0.05]), "dphase_mean": 0.25, "dphase_std": 0.05}
    ds = d._replace(aux=aux)
    assert term("spline_start_rel", ds, start=s) == pytest.approx(-(0.3 + 1.0), rel=1e-4)
    assert term("spline_start_abs", ds, start=s) == pytest.approx(-(0.2 + 0.1), rel=1e-4)
    assert term("spline_dphase_in_range", ds, start=s) == pytest.approx(-(0.05**2) / 2, rel=1e-4)
    for name in R.SPLINE_TERMS:  # autoregressive decodes have no such aux outputs
        assert term(name, d) == 0.0


def test_total_is_the_weighted_sum():
    d = straight(v=(0.3, 0.1), contact=0.7)
    t = task_for({"goals": {"end": [1.0, 0.5]}, "obstacles": {"circles": [{"center": [0.0, 0.0], "radius": 0.3}]}})
    s = start_of(d)
    total, weighted = R.total_reward(d, s, t, STATIC)
    raw = R.reward_terms(d, s, t, STATIC)
    assert set(weighted) == set(R.REWARD_NAMES)
    assert float(total) == pytest.approx(sum(R.DEFAULT_WEIGHTS[k] * float(raw[k]) for k in raw), rel=1e-5)


@pytest.mark.parametrize("name", R.REWARD_NAMES)
def test_gradients_match_finite_differences(name):
    """d/d(trajectory) of every term vs central differences along random directions (float64)."""
    with jax.enable_x64(True):
        rng = np.random.default_rng(abs(hash(name)) % 2**32)
        T = 10
        base = straight(v=(0.4, 0.1), contact=0.6, z_feet=0.06)
        noise = lambda *shape: rng.normal(size=shape) * 0.01
        theta = {
            "rel": np.asarray(base.rel, np.float64) + noise(T, 22),
            "base_pos": np.asarray(base.abs.base_pos, np.float64) + noise(T, 3),
            "base_rpy": np.asarray(base.abs.base_rpy, np.float64) + noise(T, 3),
            "feet_pos": np.asarray(base.abs.feet_pos, np.float64) + noise(T, 4, 3),
            "contact": np.clip(np.asarray(base.abs.contact, np.float64) + noise(T, 4) * 10, 0.1, 0.9),
            "latents": rng.normal(size=(2, 16)) * 2.5,
            "start_rel": np.asarray(base.rel[0], np.float64) + noise(22) * 10,
            "dphase": 0.25 + rng.normal(size=12) * 0.2,
        }
        start = start_of(base)
        start = start._replace(**{k: np.asarray(v, np.float64) for k, v in start._asdict().items()})
        sc = {"goals": {"end": [0.3, 0.2], "mid": [0.1, -0.1], "end_yaw": 0.4},
              "obstacles": {"circles": [{"center": [0.05, 0.0], "radius": 0.2}],
                            "rectangles": [{"center": [0.1, 0.2], "size": [0.4, 0.3], "yaw": 0.3}]},
              "step_obstacles": {"rectangles": [{"center": [0.2, 0.1], "size": [0.3, 0.3], "yaw": -0.2}],
                                 "circles": [{"center": [-0.1, -0.1], "radius": 0.15}]}}
        task = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), task_for(sc))
        old = AbsTrajectory(*(jnp.asarray(a) + 0.05 for a in base.abs))
        task = task.replace(old_ref=old, old_ref_mask=jnp.ones(T))

        def f(th):
            sa = AbsTrajectory(th["base_pos"][0], th["base_rpy"][0], th["feet_pos"][0], th["contact"][0])
            aux = {"start_rel": th["start_rel"], "start_abs": sa, "dphase": th["dphase"],
                   "dphase_mean": 0.25, "dphase_std": 0.05}
            d = Decoded(th["rel"], AbsTrajectory(th["base_pos"], th["base_rpy"], th["feet_pos"], th["contact"]),
                        th["latents"], aux)
            return R.TERMS[name](d, start, task, R.RewardStatic(kind="spline"))

        th = jax.tree.map(jnp.asarray, theta)
        g = jax.grad(f)(th)
        assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(g))
        h = 1e-6
        for _ in range(3):
            u = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), th)
            fd = (f(jax.tree.map(lambda a, b: a + h * b, th, u)) - f(jax.tree.map(lambda a, b: a - h * b, th, u))) / (2 * h)
            an = sum(jnp.sum(a * b) for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(u), strict=True))
            assert float(an) == pytest.approx(float(fd), rel=1e-4, abs=1e-7)


# ----------------------------------------------------------------------------------------------
# moving obstacles: each plan step against the obstacles where they are at its time
# ----------------------------------------------------------------------------------------------


def moving_task(obstacles, T, t0=0.0):
    from stages.plan.stage import default_config

    return build_task(parse_scenario({"name": "t", "obstacles": obstacles}), default_config(), T, t0=t0)


def test_a_moving_circles_potential_at_a_step_is_the_static_one_at_its_centre_then():
    T, t0, v = 10, 0.5, (3.0, 0.0)
    d = straight(T)  # the base stands at the origin
    moving = moving_task({"circles": [{"center": [-1.8, 0.0], "radius": 0.1, "motion": {"velocity": list(v)}}]}, T, t0)
    per_step = []
    for k in range(T):  # step k is at t0 + (k + 1) dt: the centre is at -1.8 + 3 (0.5 + 0.02 (k + 1)), -0.24 .. 0.3
        c = -1.8 + v[0] * (t0 + (k + 1) * DT)
        per_step.append(term("obs_avoid_base", d, task_for({"obstacles": {"circles": [{"center": [c, 0.0], "radius": 0.1}]}})))
    assert term("obs_avoid_base", d, moving) == pytest.approx(np.mean(per_step), rel=1e-5)
    assert min(per_step) < -0.1 and max(per_step) == 0.0  # it passes through the tolerance during the plan
    from stages.plan.obstacles import potential

    pot = potential(d.abs.base_pos[:, None, :2], R.obstacles_at_steps(moving, T), 0.1, 0.25, (2, 4, 6), (1, 1, 3))[:, 0]
    np.testing.assert_allclose(-np.asarray(pot), per_step, atol=1e-5)  # float32 centres


def test_a_plan_pays_for_a_moving_obstacle_where_it_will_be_not_where_it_is():
    """A 2 s plan walking along x at 1 m/s passes x = 1 at t = 1 s. A circle at (1, 0) that moves away
    sideways at 2 m/s is gone by then (no cost, no violation) where the same circle standing still blocks
    it; one that starts 2 m to the side and arrives at (1, 0) at t = 1 s costs as the blocking one does,
    unless the plan starts 1 s later (t0), when it has passed."""
    T = 100
    d = straight(T, v=(1.0, 0.0))
    names = ("obs_avoid_base", "obs_avoid_feet", "obs_avoid_additional")
    cost = lambda task: sum(term(n, d, task) for n in names)  # noqa: E731
    viol = lambda task: int(R.violations(d, task)["obstacle_violation_steps"])  # noqa: E731
    circle = lambda c, v=None, t0=0.0: moving_task({"circles": [{"center": c, "radius": 0.2} | (  # noqa: E731
        {"motion": {"velocity": v}} if v else {})]}, T, t0)
    blocking, leaving = circle([1.0, 0.0]), circle([1.0, 0.0], [0.0, 2.0])
    assert cost(blocking) < -0.1 and viol(blocking) > 10
    assert cost(leaving) == 0.0 and viol(leaving) == 0
    side, arriving = circle([1.0, -2.0]), circle([1.0, -2.0], [0.0, 2.0])
    assert cost(side) == 0.0 and viol(side) == 0
    assert cost(arriving) < -0.05 and viol(arriving) > 0
    late = circle([1.0, -2.0], [0.0, 2.0], t0=1.0)  # a plan that starts 1 s later: it has passed
    assert cost(late) == 0.0 and viol(late) == 0
