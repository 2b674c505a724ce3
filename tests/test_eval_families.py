"""eval families: geometry known answers, the feasibility check, and every family over many seeds."""

import math

import numpy as np
import pytest

from stages import geometry as G
from stages.errors import UsageError
from stages.eval import families as F
from stages.plan.scenario import load_scenario, parse_scenario

SEEDS = range(40)


def test_distances_known_values():
    np.testing.assert_allclose(G.circle_distance(np.array([[3.0, 4.0], [0.0, 0.5]]), (0, 0), 1.0), [4.0, -0.5])
    rect = ((1.0, 0.0), (2.0, 1.0), math.pi / 2)  # 1 m wide in x, 2 m long in y after the rotation
    np.testing.assert_allclose(G.rect_distance(np.array([[2.0, 0.0], [1.0, 2.0], [1.0, 0.0], [2.5, 2.0]]), *rect),
                               [0.5, 1.0, -0.5, math.hypot(1.0, 1.0)], atol=1e-12)
    # shape gaps: circles 1 m apart; a circle beside a rectangle; rotated rectangles apart / crossing
    assert G.shape_gap(("circle", ((0, 0), 0.5)), ("circle", ((2, 0), 0.5))) == pytest.approx(1.0)
    assert G.shape_gap(("circle", ((3.0, 0), 0.5)), ("rect", rect)) == pytest.approx(1.0)
    a = ("rect", ((0.0, 0.0), (0.2, 2.0), 0.0))
    assert G.shape_gap(a, ("rect", ((0.5, 0.0), (0.2, 2.0), 0.0))) == pytest.approx(0.3)
    assert G.shape_gap(a, ("rect", ((0.0, 0.0), (0.2, 2.0), math.pi / 2))) == 0.0  # a "+": no corner inside
    diamond = ("rect", ((1.0, 0.0), (math.sqrt(0.5), math.sqrt(0.5)), math.pi / 4))  # corner at x = 0.5
    assert G.shape_gap(a, diamond) == pytest.approx(0.4)
    assert G.min_width(a) == pytest.approx(0.2) and G.min_width(("circle", ((0, 0), 0.3))) == pytest.approx(0.6)


def test_corridor_connected():
    pts = [(0.0, 0.0), (3.0, 0.0)]
    wall = ((1.5, 0.0), (0.2, 10.0), 0.0)  # a 10 m wall across the way: the way round it is outside the margin
    assert not G.corridor_connected(pts, 0.4, rects=[wall], margin=1.5)
    assert G.corridor_connected(pts, 0.4, rects=[wall], margin=6.0)
    assert G.corridor_connected(pts, 0.4, rects=[((1.5, 0.0), (0.2, 2.0), 0.0)])  # round a 2 m wall
    # a gap of 0.9 m between two walls: a 0.8 m corridor passes, a 1.0 m one does not
    walls = [((1.5, 2.45), (0.2, 4.0), 0.0), ((1.5, -2.45), (0.2, 4.0), 0.0)]
    assert G.corridor_connected(pts, 0.4, rects=walls, margin=0.5)
    assert not G.corridor_connected(pts, 0.5, rects=walls, margin=0.5)
    assert not G.corridor_connected([(1.5, 0.5), (3.0, 0.0)], 0.4, circles=[((1.5, 0.0), 0.2)])  # point too close
    # extra shapes carry their own clearance
    hole = ("circle", ((1.5, 0.0), 0.3))
    assert G.corridor_connected(pts, 0.4, rects=walls, margin=0.5, extra=[(hole, 0.0)]) is False  # the hole fills the gap
    assert G.corridor_connected(pts, 0.4, extra=[(hole, 0.3)])


def _plain(**kw):
    raw = {"name": "t", "start": {"xy": [0.0, 0.0]}, "goals": {"end": [3.0, 0.0]}} | kw
    return parse_scenario(raw)


P = {"corridor": 0.8, "step_width": 0.2, "hole_clearance": 0.3, "hole_gap": 0.25, "stance_clearance": 0.35,
     "blocking_min": 1}


def test_check_rejects_infeasible_scenes():
    blocked = _plain(obstacles={"rectangles": [{"center": [1.5, 0.0], "size": [0.3, 6.0]}]})
    assert any("corridor" in w for w in F.check(blocked, P | {"corridor": 0.8}))
    clear_path = _plain(obstacles={"circles": [{"center": [1.5, 2.0], "radius": 0.2}]})
    assert any("straight corridor" in w for w in F.check(clear_path, P))  # nothing in the way
    assert F.check(_plain(obstacles={"circles": [{"center": [1.5, 0.5], "radius": 0.2}]}), P) == []
    strip = {"center": [1.5, 0.0], "size": [0.15, 3.0]}
    assert F.check(_plain(step_obstacles={"rectangles": [strip]}), P, obstacles=False) == []  # step over it
    wide = _plain(step_obstacles={"rectangles": [strip | {"size": [0.5, 6.0]}]})
    assert any("no way round" in w for w in F.check(wide, P, obstacles=False))
    close = _plain(step_obstacles={"rectangles": [strip, strip | {"center": [1.8, 0.0]}]})
    assert any("closer than" in w for w in F.check(close, P, obstacles=False))  # 0.15 m between the strips
    at_start = _plain(step_obstacles={"circles": [{"center": [0.3, 0.0], "radius": 0.05}]})
    assert any("start or a goal" in w for w in F.check(at_start, P, obstacles=False))


@pytest.mark.parametrize("name", list(F.FAMILIES))
def test_every_family_is_feasible_over_many_seeds(name):
    fam = F.FAMILIES[name]
    p = F.resolve_params(name)
    for seed in SEEDS:
        raw = F.generate(name, seed)
        sc = parse_scenario(raw, f"{name} {seed}")
        assert F.check(sc, p, obstacles=fam.obstacles, holes=fam.holes) == [], (name, seed)
        assert fam.check is None or fam.check(sc, p) == [], (name, seed)
        goals = list(sc.goal_sequence) or [sc.goal_end]
        legs = np.diff(np.asarray([sc.start_xy, *goals]), axis=0)
        n_obs = len(sc.circles) + len(sc.rectangles)
        if name == "random_mixed":
            assert p["goals_min"] <= len(goals) <= p["goals_max"] and sc.goal_end is None
            assert np.all(np.linalg.norm(legs, axis=1) >= p["leg_min"] - 1e-3)
            assert np.all(np.linalg.norm(legs, axis=1) <= p["leg_max"] + 1e-3)
        else:
            assert p["distance_min"] - 1e-3 <= np.linalg.norm(legs[0]) <= p["distance_max"] + 1e-3
        if fam.obstacles:
            count = "crossers" if name == "random_crossing" else "obstacles"
            assert p[f"{count}_min"] <= n_obs <= p[f"{count}_max"]
            assert all(p["radius_min"] - 1e-3 <= r <= p["radius_max"] + 1e-3 for _, r in sc.circles)
        else:
            assert n_obs == 0
        if fam.holes:
            strips = [s for _, s, _ in sc.step_rectangles if max(s) > p["patch_size_max"] + 1e-3 or min(s) < p["patch_size_min"]]
            assert p["strips_min"] <= len(strips) <= p["strips_max"]
            assert all(p["strip_width_min"] - 1e-3 <= min(s) <= p["strip_width_max"] + 1e-3 for s in strips)
        else:
            assert not sc.step_circles and not sc.step_rectangles
        assert sc.mpc["duration_s"] >= 5 and sc.start_pose == "standing"


def test_generation_is_deterministic_and_mode_only_changes_planner_sections():
    a, b = F.generate("random_mixed", 7), F.generate("random_mixed", 7)
    assert a == b and a != F.generate("random_mixed", 8)
    m = F.generate("random_mixed", 7, mode="mpc")
    for k in ("start", "goals", "obstacles", "step_obstacles"):
        assert m.get(k) == a.get(k)
    base = load_scenario(F.MPC_BASE)
    assert m["weights"] == base.raw["weights"] and m["mpc"]["replan_steps"] == base.mpc["replan_steps"]
    assert m["mpc"]["duration_s"] == a["mpc"]["duration_s"] and "weights" not in a


def test_parameters_are_validated(monkeypatch):
    p = F.resolve_params("random_obstacles", {"obstacles_max": "5", "corridor": 1.0})
    assert p["obstacles_max"] == 5 and isinstance(p["obstacles_max"], int) and p["corridor"] == 1.0
    for given, msg in (({"obstacles_max": 99}, "obstacles_max must be in [0, 16], got 99"),
                       ({"corridor": 0.5}, "corridor must be in [0.8, 2]"),
                       ({"obstacles_max": 2.5}, "must be an integer"),
                       ({"radius_min": "big"}, "radius_min must be a number"),
                       ({"obstacles_min": 6, "obstacles_max": 4}, "must not exceed obstacles_max"),
                       ({"strips_max": 2}, "unknown parameter 'strips_max'")):
        with pytest.raises(UsageError, match=msg.replace("[", r"\[").replace("]", r"\]")):
            F.resolve_params("random_obstacles", given)
    with pytest.raises(UsageError, match="unknown family"):
        F.resolve_params("random_forest")
    monkeypatch.setattr(F, "MAX_DRAWS", 20)
    with pytest.raises(UsageError, match="no feasible scene in 20 draws"):  # 16 big boxes within 0.1 m of a 0.5 m path
        F.generate("random_obstacles", 0, {"obstacles_min": 16, "obstacles_max": 16, "side_min": 2.0, "side_max": 2.0,
                                           "distance_min": 0.5, "distance_max": 0.5, "spread": 0.0})
