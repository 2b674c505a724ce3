"""Scenario files (stages/plan/scenario.py): the built-ins load with the thesis geometry and overrides,
malformed files get messages that name the field and what is allowed, sampling follows the ranges."""

from __future__ import annotations

import numpy as np
import pytest

from stages.errors import UsageError
from stages.plan import scenario as S
from stages.plan.stage import resolve_config

BUILTINS = ("step_checkerboard", "step_crosswalk", "wall_gap", "two_goal", "slalom", "crosswalk", "two_goal_mpc")


def test_all_builtins_load_and_resolve():
    paths = S.builtin_paths()
    assert set(BUILTINS) <= set(paths)
    for stem in BUILTINS:
        sc = S.load_scenario(stem)
        for kind in ("autoregressive", "spline"):
            cfg = resolve_config(sc, kind)
            assert cfg["horizon_s"] == sc.horizon_s
        assert S.load_scenario(sc.name).name == sc.name  # by display name too


def test_thesis_geometry_and_overrides():
    cb = S.load_scenario("step_checkerboard")
    assert len(cb.step_rectangles) == 60  # 8 x 15 cells, every second one a hole
    sizes = {tuple(r[1]) for r in cb.step_rectangles}
    assert sizes == {(0.15, 0.15)}
    xs = [r[0][0] for r in cb.step_rectangles]
    assert min(xs) - 0.075 == pytest.approx(-1.5) and max(xs) + 0.075 == pytest.approx(-0.3)
    cfg = resolve_config(cb, "autoregressive")
    assert cfg["weights"]["goal_pos_end"] == 1.3e4 and cfg["tolerances"]["step_obs_rect_tol"] == 0.05
    assert cfg["iterations"] == 600 and resolve_config(cb, "spline")["iterations"] == 150
    cw = S.load_scenario("step_crosswalk")
    assert len(cw.step_rectangles) == 6
    assert resolve_config(cw, "autoregressive")["weights"]["step_obs_avoid_feet"] == 2.5e4
    wg = S.load_scenario("wall_gap")
    (c1, s1, _), (c2, s2, _) = wg.rectangles
    assert s1 == s2 == (0.6, 1.5)
    assert abs(c1[1] - c2[1]) - 1.5 == pytest.approx(0.75)  # the gap
    sl = S.load_scenario("slalom")
    assert len(sl.goal_sequence) == 6 and [r[1] for r in sl.rectangles] == [(0.5, 0.5), (0.5, 0.5), (0.4, 0.4)]
    names = ("obs_avoid_additional", "step_obs_avoid_feet", "indbias_slip", "goal_pos_end", "goal_pos_mid",
             "goal_pos_end_steps")
    mpc = resolve_config(S.load_scenario("two_goal_mpc"), "autoregressive")  # Table A.14 and the 4.4 changes
    assert tuple(mpc["weights"][k] for k in names) == (1e4, 8e3, 7.2e6, 9.6e3, 0.0, 1.2e3)
    cfg = resolve_config(sl, "autoregressive")  # the same, but two weights of ours (see slalom.yaml)
    assert tuple(cfg["weights"][k] for k in names) == (4e4, 8e3, 7.2e6, 4e4, 0.0, 1.2e3)
    assert cfg["goal_distance"]["metric"] == "geodesic" and mpc["goal_distance"]["metric"] == "auto"
    for c in (cfg, mpc):
        assert c["collision"]["knee_offset"] == [-0.2, 0.0] and c["tolerances"]["obs_rect_tol"] == 0.2
        assert c["horizon_s"] == 2.0 and c["iterations"] == 70
    cross = S.load_scenario("crosswalk")
    assert cross.goal_sequence == ((2.0, 0.0), (0.0, 0.0))
    ccfg = resolve_config(cross, "autoregressive")
    assert ccfg["weights"]["step_obs_avoid_feet"] == 2.5e4  # ours, see the file
    assert ccfg["collision"]["step_obs_rect_ells_expos"] == [2, 4, 6]  # ours: sharper hole corners
    assert ccfg["collision"]["step_obs_rect_ells_weights"] == [1.0, 1.0, 3.0]
    step = resolve_config(S.load_scenario("step_crosswalk"), "autoregressive")["collision"]  # 4.3 keeps A.11
    assert step["step_obs_rect_ells_expos"] == [2, 4]


@pytest.mark.parametrize("doc, field, allowed", [
    ({}, "'name'", "required"),
    ({"name": "x", "obstacle": {}}, "'obstacle'", "allowed here"),
    ({"name": "x", "horizon_s": -1}, "'horizon_s'", "> 0"),
    ({"name": "x", "horizon_s": "long"}, "'horizon_s'", "finite number"),
    ({"name": "x", "iterations": {"autoregressive": 0}}, "'iterations.autoregressive'", "integer >= 1"),
    ({"name": "x", "iterations": {"vq": 5}}, "'iterations.vq'", "autoregressive, spline"),
    ({"name": "x", "vae": "diffusion"}, "'vae'", "one of autoregressive, spline"),
    ({"name": "x", "start": {"pose": "sitting"}}, "'start.pose'", "standing, dataset"),
    ({"name": "x", "start": {"xy": [1.0]}}, "'start.xy'", "list of 2 numbers"),
    ({"name": "x", "goals": {"end": [1.0, "a"]}}, "'goals.end[1]'", "finite number"),
    ({"name": "x", "obstacles": {"circles": [{"center": [0, 0]}]}}, "'obstacles.circles[0]'", "'radius'"),
    ({"name": "x", "obstacles": {"circles": [{"center": [0, 0], "radius": 0}]}}, "'obstacles.circles[0].radius'", "> 0"),
    ({"name": "x", "obstacles": {"rectangles": [{"center": [0, 0], "size": [1, -1]}]}},
     "'obstacles.rectangles[0].size[1]'", "> 0"),
    ({"name": "x", "obstacles": {"rectangles": [{"center": [0, 0], "size": [1, 1], "angle": 1}]}},
     "'obstacles.rectangles[0].angle'", "center, motion, size, yaw"),
    ({"name": "x", "obstacles": {"checkerboard": {}}}, "'obstacles.checkerboard'", "circles, rectangles"),
    ({"name": "x", "step_obstacles": {"checkerboard": {"center": [0, 0], "cell": 0.1, "rows": 2}}},
     "'step_obstacles.checkerboard'", "'cols'"),
    ({"name": "x", "weights": {"goal_pos_ends": 1.0}}, "'weights.goal_pos_ends'", "goal_pos_end"),
    ({"name": "x", "tolerances": {"delta_lin": "big"}}, "'tolerances.delta_lin'", "finite number"),
    ({"name": "x", "goals": {"sample": {"end": {"x": [0, 1]}}}}, "'goals.sample.end'", "'x' and 'y'"),
    ({"name": "x", "mpc": {"replan_steps": 0}}, "'mpc.replan_steps'", "integer >= 1"),
    ({"name": "x", "mpc": {"delays": [0, 7]}}, "mpc", "delays"),
    ({"name": "x", "algorithm": {"sample": 3}}, "'algorithm.sample'", "components"),
])
def test_validation_messages_name_the_field(doc, field, allowed):
    with pytest.raises(UsageError) as e:
        S.parse_scenario(doc, "bad.yaml")
    msg = str(e.value)
    assert msg.startswith("scenario bad.yaml: ") and field in msg and allowed in msg, msg


def test_bad_values_in_sections_checked_by_the_config(tmp_path):
    sc = S.parse_scenario({"name": "x", "algorithm": {"components": "five"}}, "a.yaml")
    with pytest.raises(UsageError, match="scenario a.yaml: config key 'components' must be an integer"):
        resolve_config(sc, "autoregressive")
    sc = S.parse_scenario({"name": "x", "algorithm": {"gmmvi": {"eta_search": "golden"}}}, "b.yaml")
    with pytest.raises(UsageError, match="gmmvi.eta_search must be one of auto, while, unrolled, parallel"):
        resolve_config(sc, "autoregressive")


def test_files_and_lookup(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(UsageError, match="is not valid YAML"):
        S.load_scenario(bad)
    with pytest.raises(UsageError, match="does not exist"):
        S.load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(UsageError, match="unknown scenario 'nowhere'; built-ins: "):
        S.load_scenario("nowhere")
    good = tmp_path / "mine.json"
    good.write_text('{"name": "Mine", "goals": {"end": [1, 2]}, "obstacles": {"circles": [{"center": [0.5, 1], "radius": 0.2}]}}')
    sc = S.load_scenario(good)
    assert sc.goal_end == (1.0, 2.0) and sc.circles == (((0.5, 1.0), 0.2),)


def test_sampling_respects_ranges_and_constraints():
    rng = np.random.default_rng(0)
    wg = S.load_scenario("wall_gap")
    for _ in range(20):
        s = S.sample_goals(S.sample_start(wg, rng), rng)
        assert -0.2 <= s.start_xy[0] <= 0.2 and -0.5 <= s.start_xy[1] <= 0.5
        assert -2.1 <= s.goal_end[0] <= -1.3 and -0.5 <= s.goal_end[1] <= 0.5
    tg = S.load_scenario("two_goal")
    for _ in range(20):
        s = S.sample_goals(tg, rng)
        p = [np.array(tg.start_xy), np.array(s.goal_mid), np.array(s.goal_end)]
        assert np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[1]) <= 2.0
        assert min(np.linalg.norm(p[i] - p[j]) for i in range(3) for j in range(i)) >= 0.2
    mpc = S.sample_goals(S.load_scenario("two_goal_mpc"), rng)
    assert len(mpc.goal_sequence) == 2 and mpc.active_end_goal == mpc.goal_sequence[0]


def test_sampled_goals_keep_clear_of_obstacles():
    """Wall Gap's goal range reaches 0.1 m behind the walls, where the Go2 cannot stand in any heading:
    such draws are redrawn (seed 4's goal was 0.12 m behind a wall); a draw that is clear at once is the
    plain draw, so every other seed keeps its scene; a range with no clear goal is a one-line error."""
    wg = S.load_scenario("wall_gap")

    def plain(seed):  # the draw without the clearance rule
        rng = np.random.default_rng(seed)
        return S._draw_goals(S.sample_start(wg, rng), rng).goal_end

    assert not S.goal_clearance_ok(wg, [plain(4)])  # (-1.32, -0.42): 0.12 m behind the lower wall
    assert S.goal_clearance_ok(wg, [(-1.45, 0.0)]) and not S.goal_clearance_ok(wg, [(-1.35, 0.6)])
    assert not S.goal_clearance_ok(wg, [(-0.9, 0.0)], 0.4)  # circles and rectangles alike, grown
    circ = S.parse_scenario({"name": "c", "obstacles": {"circles": [{"center": [1.0, 0.0], "radius": 0.3}]}})
    assert not S.goal_clearance_ok(circ, [(1.45, 0.0)]) and S.goal_clearance_ok(circ, [(1.55, 0.0)])
    for seed in range(20):
        rng = np.random.default_rng(seed)
        s = S.sample_goals(S.sample_start(wg, rng), rng)
        assert S.goal_clearance_ok(wg, [s.goal_end])
        if S.goal_clearance_ok(wg, [plain(seed)]):
            assert s.goal_end == plain(seed)
    blocked = S.parse_scenario({"name": "b", "goals": {"end": [0, 0], "sample": {"end": {"x": [-0.1, 0.1], "y": [-0.1, 0.1]}}},
                                "obstacles": {"circles": [{"center": [0.0, 0.0], "radius": 0.5}]}})
    with pytest.raises(UsageError, match="clear of the obstacles"):
        S.sample_goals(blocked, np.random.default_rng(0))
