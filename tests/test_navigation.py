"""Path distance to the goal around obstacles (stages/plan/navigation.py) and its use in the end-goal
rewards: accuracy in free space, the detour around a box, the grid lookup, and config validation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stages.errors import UsageError
from stages.plan import rewards as R
from stages.plan.navigation import (
    DEFAULT_GOAL_DISTANCE,
    GoalField,
    field_distance,
    path_distance,
    uses_geodesic,
)
from stages.plan.planner import build_task
from stages.plan.scenario import load_scenario, parse_scenario
from stages.plan.stage import resolve_config

BOX = (((0.0, 0.0), (0.5, 0.5), 0.0),)  # the Slalom's middle box
GOAL = (0.0, 0.7)  # its first goal, straight behind the box


def field(goal=GOAL, rects=BOX, n=96, inflate=0.25):
    lo, side = np.array([-2.0, -2.0]), 4.0
    vals = path_distance(goal, (), rects, lo, side / (n - 1), n, inflate, 10.0)
    return GoalField(vals, lo.astype(np.float32), np.float32(side / (n - 1)), np.float32(1.0))


def dist(f, p):
    return float(field_distance(f, jnp.asarray(p, jnp.float32)))


def test_free_space_is_close_to_the_straight_line():
    f = field(goal=(0.3, -0.2), rects=())
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.9, 1.9, size=(200, 2))
    true = np.linalg.norm(pts - np.array([0.3, -0.2]), axis=1)
    got = np.array([dist(f, p) for p in pts])
    far = true > 0.5
    # 16-connected lattice: ~3 % of the length, plus up to about a cell near the goal
    assert np.all(np.abs(got[far] - true[far]) < 0.035 * true[far] + 0.03)
    assert np.all(got >= true - 0.02)
    assert dist(f, (0.3, -0.2)) < 0.03  # bilinear between the nodes around the goal (cell 4.2 cm)


def test_the_box_is_a_detour_and_the_minimum_in_front_of_it_is_gone():
    f = field()
    front, back_left = (0.0, -0.55), (-0.6, -0.9)
    # straight line: standing in front of the box looks better than stepping back towards the gap ...
    assert np.hypot(*np.subtract(front, GOAL)) < np.hypot(*np.subtract(back_left, GOAL))
    # ... the path distance says the opposite, and it is longer than the straight line through the box
    assert dist(f, back_left) < dist(f, front)
    assert dist(f, front) > np.hypot(*np.subtract(front, GOAL)) + 0.5
    # along the way up the left gap it decreases monotonically
    path = [(-0.6, y) for y in np.linspace(-1.0, 0.4, 8)]
    vals = [dist(f, p) for p in path]
    assert all(b < a for a, b in zip(vals, vals[1:], strict=False))
    # it is finite inside the (grown) box and slopes out of it
    assert np.isfinite(dist(f, (0.0, 0.0))) and dist(f, (0.0, 0.0)) > dist(f, (0.0, 0.5))


def test_lookup_is_bilinear_on_the_grid_and_linear_off_it():
    vals = np.arange(16, dtype=np.float32).reshape(4, 4)  # value = 4 i + j
    f = GoalField(vals, np.zeros(2, np.float32), np.float32(0.5), np.float32(1.0))
    assert dist(f, (0.5, 1.0)) == pytest.approx(4 * 1 + 2)
    assert dist(f, (0.25, 0.25)) == pytest.approx(0.5 * 4 + 0.5)
    assert dist(f, (1.5 + 0.3, 0.0)) == pytest.approx(12 + 0.3, abs=1e-4)  # beyond the last row
    g = jax.grad(lambda p: field_distance(f, p))(jnp.array([0.6, 0.6]))
    assert np.allclose(g, [4 / 0.5, 1 / 0.5], atol=1e-4)


def _decoded_at(xy, T=10):
    from tests.test_rewards import straight

    return straight(T=T, start_xy=xy)


def test_end_goal_rewards_use_the_path_distance_when_switched_on():
    sc = parse_scenario({"name": "t", "goals": {"end": list(GOAL)},
                         "obstacles": {"rectangles": [{"center": [0, 0], "size": [0.5, 0.5]}]}})
    straight_cfg = resolve_config(sc, "autoregressive", sets=["goal_distance.metric=euclidean"])
    path_cfg = resolve_config(sc, "autoregressive", sets=["goal_distance.metric=geodesic"])
    t_line, t_path = build_task(sc, straight_cfg, 10), build_task(sc, path_cfg, 10)
    assert float(t_line.goal_field.active) == 0.0 and float(t_path.goal_field.active) == 1.0
    # the default (auto) takes the path distance in a scene with an obstacle, the straight line without
    assert float(build_task(sc, resolve_config(sc, "autoregressive"), 10).goal_field.active) == 1.0
    free = parse_scenario({"name": "t", "goals": {"end": list(GOAL)}})
    assert float(build_task(free, resolve_config(free, "autoregressive"), 10).goal_field.active) == 0.0
    d = _decoded_at((0.0, -0.55))
    line = float(R.r_goal_pos_end(d, None, t_line, R.RewardStatic()))
    path = float(R.r_goal_pos_end(d, None, t_path, R.RewardStatic()))
    delta = R.DEFAULT_TOLERANCES["delta_lin"]
    assert line == pytest.approx(-0.5 * (1.25 - delta / 2), rel=1e-4)
    assert path < line - 0.2  # the detour costs more
    assert float(R.r_goal_pos_end_steps(d, None, t_path, R.RewardStatic())) < float(
        R.r_goal_pos_end_steps(d, None, t_line, R.RewardStatic()))


def test_slalom_uses_it_and_bad_settings_are_refused():
    sc = load_scenario("slalom")
    cfg = resolve_config(sc, "autoregressive")
    assert cfg["goal_distance"]["metric"] == "geodesic"
    task = build_task(sc, cfg, 100)
    assert task.goal_field.values.shape == (cfg["goal_distance"]["cells"],) * 2
    for bad, msg in (("goal_distance.metric=manhattan", "goal_distance.metric must be one of euclidean, geodesic, auto"),
                     ("goal_distance.cells=3", "goal_distance.cells must be an integer in"),
                     ("goal_distance.blocked_cost=0.5", "blocked_cost >= 1")):
        with pytest.raises(UsageError, match=msg):
            resolve_config(sc, "autoregressive", sets=[bad])
    with pytest.raises(UsageError, match="'goal_distance.metrc' is not a known key"):
        parse_scenario({"name": "x", "goal_distance": {"metrc": "geodesic"}}, "bad.yaml")


HOLE_SETTINGS = (DEFAULT_GOAL_DISTANCE["step_over"], DEFAULT_GOAL_DISTANCE["straddle"], DEFAULT_GOAL_DISTANCE["hole_inflate"])


def hole_field(goal, rects, n=96):
    lo, side = np.array([-2.0, -2.0]), 4.0
    vals = path_distance(goal, (), (), lo, side / (n - 1), n, 0.25, 10.0, ((), tuple(rects), *HOLE_SETTINGS))
    return GoalField(vals, lo.astype(np.float32), np.float32(side / (n - 1)), np.float32(1.0))


def test_holes_block_only_where_the_feet_cannot_cross_them():
    goal = (1.0, 0.0)
    # a 0.15 m strip across the way, 1.6 m long: too long to step over, too wide to pass between the feet
    across = hole_field(goal, [((0.0, 0.0), (0.15, 1.6), 0.0)])
    start = (-1.0, 0.0)
    assert dist(across, start) > 2.0 + 0.4  # the way round its end
    # going round: the field falls towards the strip's end, where a point in front of its middle is worse
    assert dist(across, (-0.3, -1.0)) < dist(across, (-0.3, 0.0))
    # the same strip turned along the way (a Crosswalk lane): the base walks along it, feet either side
    along = hole_field(goal, [((0.0, 0.0), (1.6, 0.15), 0.0)])
    assert dist(along, start) == pytest.approx(2.0, rel=0.04)
    # a strip narrow enough to step over does not block, whatever its length
    narrow = hole_field(goal, [((0.0, 0.0), (0.08, 1.6), 0.0)])
    assert dist(narrow, start) == pytest.approx(2.0, rel=0.04)


def test_auto_takes_the_path_distance_only_when_holes_lengthen_the_way():
    cfg = dict(DEFAULT_GOAL_DISTANCE)
    strip = {"center": [0.0, 0.0], "size": [0.15, 1.6]}
    wall = parse_scenario({"name": "t", "start": {"xy": [-1.0, 0.0]}, "goals": {"end": [1.0, 0.0]},
                           "step_obstacles": {"rectangles": [strip]}})
    assert uses_geodesic(cfg, wall)
    lane = parse_scenario({"name": "t", "start": {"xy": [-1.0, 0.0]}, "goals": {"end": [1.0, 0.0]},
                           "step_obstacles": {"rectangles": [{"center": [0.0, 0.3], "size": [1.6, 0.15]}]}})
    assert not uses_geodesic(cfg, lane)  # beside the way: the straight line stays
    assert not uses_geodesic(cfg, load_scenario("crosswalk"))  # walked along its strips
    assert not uses_geodesic(cfg, load_scenario("step_checkerboard"))  # 0.15 m cells never block
    assert not uses_geodesic({**cfg, "metric": "euclidean"}, wall)
    with pytest.raises(UsageError, match="step_over, straddle, hole_inflate and detour must be >= 0"):
        resolve_config(wall, "autoregressive", sets=["goal_distance.straddle=-1"])


def test_a_plan_that_climbs_the_path_distance_gains_nothing_by_it():
    """goal_distance.rise_gain: a plan straight through the box (its grown region) ends nearer the goal,
    but how far it climbed the path distance above its start is added to the end distance; a plan up the
    gap (the field falls all the way) is unchanged."""
    sc = parse_scenario({"name": "t", "start": {"xy": [0.0, -0.6]}, "goals": {"end": list(GOAL)},
                         "obstacles": {"rectangles": [{"center": [0, 0], "size": [0.5, 0.5]}]}})
    tasks = {g: build_task(sc, resolve_config(sc, "autoregressive", sets=[f"goal_distance.rise_gain={g}",
                                                                          "goal_distance.rise_slack=0.2"]), 25)
             for g in (0, 5)}
    assert float(tasks[5].goal_field.active) == 1.0 and float(tasks[5].goal_field.rise_gain) == 5.0
    f = tasks[0].goal_field

    def plan(x, y):
        d = _decoded_at((0.0, 0.0), T=25)
        return d._replace(abs=d.abs._replace(base_pos=d.abs.base_pos.at[:, 0].set(x).at[:, 1].set(y)))

    def reward(d, g):
        return float(R.r_goal_pos_end(d, None, tasks[g], R.RewardStatic()))

    through = plan(0.0, jnp.linspace(-0.6, 0.6, 25))
    vals = np.asarray(field_distance(f, through.abs.base_pos[:, :2]))
    assert vals.max() - vals[0] > 1.0  # the way through climbs the field
    assert reward(through, 5) < reward(through, 0) - 1.0
    up_the_gap = plan(-0.6, jnp.linspace(-1.0, 0.4, 25))
    gv = np.asarray(field_distance(f, up_the_gap.abs.base_pos[:, :2]))
    assert gv.max() - gv[0] < 0.2
    assert reward(up_the_gap, 5) == pytest.approx(reward(up_the_gap, 0), rel=1e-6)
    with pytest.raises(UsageError, match="rise_gain and rise_slack must be >= 0"):
        resolve_config(sc, "autoregressive", sets=["goal_distance.rise_gain=-1"])
