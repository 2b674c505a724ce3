"""Generated scene families for ``gmmloco eval --scenario FAMILY``: procedural scenario generators with
a seed and a validated parameter schema (``--family-set key=value``).

- ``random_obstacles``: a start and one goal 1.5-2.5 m away, 3-8 circles and rotated rectangles between them.
- ``random_holes``: no-step zones between start and goal: narrow rotated strips (0.08-0.2 m wide) laid
  across the way and wider patches.
- ``random_mixed``: both, with a goal sequence of 2-4 goals (MPC visits them in turn; open loop plans
  for the first).
- ``random_crossing``: a start and one goal 2-3 m away (a goal sequence of one, for MPC), and 1-4
  obstacles (circles r 0.15-0.3 m, boxes of 0.2-0.5 m) crossing the straight path at 0.2-0.8 m/s at
  constant velocity, each passing its crossing point shortly before or after a nominal 0.3 m/s walk
  would (:func:`_draw_crossing`, :func:`crossing_problems`); ``frozen=true``: the same obstacles standing
  still where they are at t = 0 (the baseline). Replans every 25 steps (``replan_steps``).

A family's draw for a seed is a scenario mapping in the schema of :mod:`stages.plan.scenario` (start,
goals, obstacles, step_obstacles, horizon, MPC duration), so it can be written out as a normal scenario
file and replayed with ``gmmloco plan/execute --scenario FILE``. The planner settings are not the
family's: in MPC mode a scene carries those of the built-in ``crosswalk`` scenario (the thesis's 4.4
MPC overrides, Table A.14, with the hole terms measured for crossing holes: ``step_obs_avoid_feet``
2.5e4 and the (2, 4, 6) hole potential; the same as ``two_goal_mpc``'s apart from those, which act only
where a scene has holes), in open loop none (the plan defaults of Tables A.10-A.13). With
``two_goal_mpc``'s (8000, (2, 4)) random_holes MPC succeeded in 0 of 8 tuning seeds 0-7 (291 foot-in-hole
steps) and 0 of 4 held-out seeds 100-103; with Crosswalk's in 2 of 8 (63 steps; 2 runs missed the goal)
and 2 of 4 (2-core CPU, 2026-12-17).

Every scene is feasible by construction: the generator draws until :func:`check` passes (at most
``MAX_DRAWS`` draws, deterministic for a seed):

- a free corridor of width ``corridor`` (>= 0.8 m) joins the start and every goal around the obstacles
  and the holes too wide to step over (grown by ``hole_clearance``);
- every hole is either at most ``step_width`` wide (can be stepped over) or has such a way round;
- holes are at least ``hole_gap`` apart and from obstacles (room for a foot between them);
- the start and goals are ``stance_clearance`` away from holes (the standing feet are not in one);
- ``random_obstacles`` / ``random_mixed``: at least one obstacle lies in the straight corridor (the
  scene is not solved by walking straight);
- ``random_crossing``: the obstacles where they are at t = 0 pass the corridor test, and the moving
  scene passes :func:`crossing_problems` (a way through exists in time and space), in both variants.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import zlib
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from stages import geometry as G
from stages.errors import UsageError
from stages.plan.obstacles import DEFAULT_CAPACITY

MAX_DRAWS = 500
#: built-in scenario whose planner sections (weights, tolerances, collision, iterations, mpc) MPC scenes use
MPC_BASE = "crosswalk"
_PLANNER_SECTIONS = ("vae", "iterations", "weights", "tolerances", "goal_distance", "collision", "algorithm")
_DIGITS = 4  # coordinates are rounded to 0.1 mm so a written scene replays exactly


@dataclasses.dataclass(frozen=True)
class Param:
    default: float
    lo: float
    hi: float
    doc: str
    integer: bool = False
    boolean: bool = False  # true | false (also 1 | 0)

    def parse(self, family: str, key: str, value: Any) -> float | int | bool:
        if self.boolean:
            text = str(value).strip().lower()
            if value is True or text in ("true", "1"):
                return True
            if value is False or text in ("false", "0"):
                return False
            raise UsageError(f"{family}: {key} must be true or false, got {value!r}")
        what = "an integer" if self.integer else "a number"
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise UsageError(f"{family}: {key} must be {what} in [{self.lo:g}, {self.hi:g}], got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise UsageError(f"{family}: {key} must be {what} in [{self.lo:g}, {self.hi:g}], got {value!r}")
        if self.integer and value != int(value):
            raise UsageError(f"{family}: {key} must be an integer in [{self.lo:g}, {self.hi:g}], got {value!r}")
        if not self.lo <= value <= self.hi:
            raise UsageError(f"{family}: {key} must be in [{self.lo:g}, {self.hi:g}], got {value:g}")
        return int(value) if self.integer else float(value)


def _common(goal_params: dict[str, Param]) -> dict[str, Param]:
    return {
        **goal_params,
        "yaw_spread": Param(0.5, 0.0, math.pi, "start heading: goal direction +- this (rad)"),
        "corridor": Param(0.8, 0.8, 2.0, "width of the free corridor that joins start and goals (m)"),
        "reach_tolerance": Param(0.15, 0.05, 0.5, "goals.reach_tolerance (m); open-loop success radius"),
        "horizon_s": Param(6.0, 1.0, 20.0, "open-loop plan horizon (s)"),
        "seconds_per_m": Param(6.0, 1.0, 60.0, "MPC duration: 5 s + this per m of the straight path through the goals"),
    }


_OBSTACLES = {
    "obstacles_min": Param(3, 0, 16, "fewest obstacles", True),
    "obstacles_max": Param(8, 0, 16, "most obstacles", True),
    "circle_fraction": Param(0.5, 0.0, 1.0, "probability that an obstacle is a circle (else a rectangle)"),
    "radius_min": Param(0.1, 0.05, 1.0, "circle radius range (m)"),
    "radius_max": Param(0.3, 0.05, 1.0, "circle radius range (m)"),
    "side_min": Param(0.2, 0.05, 2.0, "rectangle side range (m)"),
    "side_max": Param(0.6, 0.05, 2.0, "rectangle side range (m)"),
    "spread": Param(0.6, 0.0, 2.0, "obstacle centres within this lateral distance of the start-goal line (m)"),
    "blocking_min": Param(1, 0, 16, "obstacles that must lie in the straight corridor", True),
}
_HOLES = {
    "strips_min": Param(1, 0, 8, "fewest narrow strips", True),
    "strips_max": Param(4, 0, 8, "most narrow strips", True),
    "strip_width_min": Param(0.08, 0.02, 0.5, "strip width range (m)"),
    "strip_width_max": Param(0.2, 0.02, 0.5, "strip width range (m)"),
    "strip_length_min": Param(0.6, 0.1, 3.0, "strip length range (m)"),
    "strip_length_max": Param(2.0, 0.1, 3.0, "strip length range (m)"),
    "strip_yaw_spread": Param(0.6, 0.0, math.pi / 2, "strips lie across the way +- this (rad)"),
    "patches_min": Param(0, 0, 4, "fewest patches (circles and squares)", True),
    "patches_max": Param(2, 0, 4, "most patches", True),
    "patch_size_min": Param(0.3, 0.05, 1.0, "patch diameter / side range (m)"),
    "patch_size_max": Param(0.6, 0.05, 1.0, "patch diameter / side range (m)"),
    "step_width": Param(0.1, 0.05, 0.4, "holes at most this wide can be stepped over (m); wider ones need a way round"),
    "hole_clearance": Param(0.3, 0.15, 1.0, "half width of the way round a wide hole (m)"),
    "hole_gap": Param(0.25, 0.1, 1.0, "least distance between holes, and from holes to obstacles (m)"),
    "stance_clearance": Param(0.35, 0.25, 1.0, "least distance of the start and goals to a hole (m)"),
}
_ONE_GOAL = {
    "distance_min": Param(1.5, 0.5, 6.0, "start-goal distance range (m)"),
    "distance_max": Param(2.5, 0.5, 6.0, "start-goal distance range (m)"),
}
_SEQUENCE = {
    "goals_min": Param(2, 1, 8, "fewest goals in the sequence", True),
    "goals_max": Param(4, 1, 8, "most goals in the sequence", True),
    "leg_min": Param(1.0, 0.5, 4.0, "distance range between consecutive goals (m)"),
    "leg_max": Param(2.0, 0.5, 4.0, "distance range between consecutive goals (m)"),
    "turn_max": Param(2.0, 0.0, math.pi, "heading change between legs at most this (rad)"),
}


def _mixed_params() -> dict[str, Param]:
    p = {**_common(_SEQUENCE), **_OBSTACLES, **_HOLES}
    p.update(obstacles_min=Param(2, 0, 16, "fewest obstacles", True), obstacles_max=Param(5, 0, 16, "most obstacles", True),
             strips_max=Param(3, 0, 8, "most narrow strips", True), patches_max=Param(1, 0, 4, "most patches", True))
    return p


@dataclasses.dataclass
class Draft:
    """One draw of a scene (world frame, m / rad)."""

    start: tuple[float, float]
    yaw: float
    goals: list[tuple[float, float]]
    circles: list = dataclasses.field(default_factory=list)
    rects: list = dataclasses.field(default_factory=list)
    hole_circles: list = dataclasses.field(default_factory=list)
    hole_rects: list = dataclasses.field(default_factory=list)
    # random_crossing: a velocity (vx, vy) per circle / rectangle (centres at t = 0); one goal as a sequence
    circle_velocity: list = dataclasses.field(default_factory=list)
    rect_velocity: list = dataclasses.field(default_factory=list)
    sequence: bool = False


@dataclasses.dataclass(frozen=True)
class Family:
    name: str
    description: str
    params: dict[str, Param]
    draw: Callable[[np.random.Generator, dict], Draft]
    obstacles: bool
    holes: bool
    # more feasibility rules (scenario, parameters) -> problems, after :func:`check`
    check: Callable[[Any, Mapping[str, Any]], list[str]] | None = None


# ----------------------------------------------------------------------------------------------
# drawing
# ----------------------------------------------------------------------------------------------


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def _n(rng: np.random.Generator, lo: int, hi: int) -> int:
    return int(rng.integers(lo, hi + 1))


def _along(a, b, t: float, v: float) -> tuple[np.ndarray, float]:
    """The point at fraction t of segment a->b, shifted v to its left; and the segment heading."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    th = math.atan2(d[1], d[0])
    return a + t * d + v * np.array([-math.sin(th), math.cos(th)]), th


def _path(start, goals) -> list[tuple[np.ndarray, np.ndarray]]:
    pts = [np.asarray(start, float)] + [np.asarray(g, float) for g in goals]
    return list(zip(pts[:-1], pts[1:], strict=True))


class _Infeasible(Exception):
    """A draw that cannot be completed (an element found no place); the generator draws again."""


def _place(rng, make: Callable[[], tuple], ok: Callable[[tuple], bool], tries: int = 30) -> tuple:
    for _ in range(tries):
        shape = make()
        if ok(shape):
            return shape
    raise _Infeasible


def _gap_ok(shape: tuple, others: list[tuple], gap: float) -> bool:
    return all(G.apart(shape, o, gap) for o in others)


def _points_clear(shape: tuple, points: np.ndarray, clearance: float) -> bool:
    kind, g = shape
    if np.min(np.linalg.norm(points - np.asarray(g[0]), axis=1)) - G.bound_radius(shape) >= clearance:
        return True
    d = G.circle_distance(points, *g) if kind == "circle" else G.rect_distance(points, *g)
    return bool(np.all(d >= clearance))


def _add_obstacles(rng, p, d: Draft) -> None:
    """Obstacles near the legs, each clear of the start and goals by half the corridor."""
    legs = _path(d.start, d.goals)
    points = np.asarray([d.start, *d.goals], float)

    def make() -> tuple:
        a, b = legs[int(rng.integers(len(legs)))]
        c, _ = _along(a, b, _u(rng, 0.1, 0.9), _u(rng, -p["spread"], p["spread"]))
        if rng.uniform() < p["circle_fraction"]:
            return "circle", (tuple(c), _u(rng, p["radius_min"], p["radius_max"]))
        side = (_u(rng, p["side_min"], p["side_max"]), _u(rng, p["side_min"], p["side_max"]))
        return "rect", (tuple(c), side, _u(rng, -math.pi / 2, math.pi / 2))

    for _ in range(_n(rng, p["obstacles_min"], p["obstacles_max"])):
        kind, g = _place(rng, make, lambda s: _points_clear(s, points, p["corridor"] / 2 + G.CELL))
        (d.circles if kind == "circle" else d.rects).append(g)


def _add_holes(rng, p, d: Draft) -> None:
    """Strips across the legs and patches near them, each hole_gap from the others and the obstacles and
    stance_clearance from the start and goals."""
    legs = _path(d.start, d.goals)
    points = np.asarray([d.start, *d.goals], float)
    placed = G.tagged(d.circles, d.rects)

    def strip() -> tuple:
        a, b = legs[int(rng.integers(len(legs)))]
        c, th = _along(a, b, _u(rng, 0.25, 0.75), _u(rng, -0.3, 0.3))
        size = (_u(rng, p["strip_width_min"], p["strip_width_max"]), _u(rng, p["strip_length_min"], p["strip_length_max"]))
        return "rect", (tuple(c), size, th + _u(rng, -p["strip_yaw_spread"], p["strip_yaw_spread"]))

    def patch() -> tuple:
        a, b = legs[int(rng.integers(len(legs)))]
        c, _ = _along(a, b, _u(rng, 0.2, 0.8), _u(rng, -0.5, 0.5))
        size = _u(rng, p["patch_size_min"], p["patch_size_max"])
        if rng.uniform() < 0.5:
            return "circle", (tuple(c), size / 2)
        return "rect", (tuple(c), (size, size), _u(rng, -math.pi / 2, math.pi / 2))

    def ok(shape: tuple) -> bool:
        return _points_clear(shape, points, p["stance_clearance"]) and _gap_ok(shape, placed, p["hole_gap"])

    counts = (_n(rng, p["strips_min"], p["strips_max"]), _n(rng, p["patches_min"], p["patches_max"]))
    for make, count in zip((strip, patch), counts, strict=True):
        for _ in range(count):
            kind, g = _place(rng, make, ok)
            placed.append((kind, g))
            (d.hole_circles if kind == "circle" else d.hole_rects).append(g)


def _one_goal(rng, p) -> Draft:
    th = _u(rng, -math.pi, math.pi)
    dist = _u(rng, p["distance_min"], p["distance_max"])
    return Draft((0.0, 0.0), th + _u(rng, -p["yaw_spread"], p["yaw_spread"]), [(dist * math.cos(th), dist * math.sin(th))])


def _sequence(rng, p) -> Draft:
    th = _u(rng, -math.pi, math.pi)
    yaw = th + _u(rng, -p["yaw_spread"], p["yaw_spread"])
    pos, goals = np.zeros(2), []
    for _ in range(_n(rng, p["goals_min"], p["goals_max"])):
        pos = pos + _u(rng, p["leg_min"], p["leg_max"]) * np.array([math.cos(th), math.sin(th)])
        goals.append(tuple(pos))
        th += _u(rng, -p["turn_max"], p["turn_max"])
    return Draft((0.0, 0.0), yaw, goals)


def _draw_obstacles(rng, p) -> Draft:
    d = _one_goal(rng, p)
    _add_obstacles(rng, p, d)
    return d


def _draw_holes(rng, p) -> Draft:
    d = _one_goal(rng, p)
    _add_holes(rng, p, d)
    return d


def _draw_mixed(rng, p) -> Draft:
    d = _sequence(rng, p)
    _add_obstacles(rng, p, d)
    _add_holes(rng, p, d)
    return d


_CROSSING = {
    "distance_min": Param(2.0, 1.0, 6.0, "start-goal distance range (m)"),
    "distance_max": Param(3.0, 1.0, 6.0, "start-goal distance range (m)"),
    "crossers_min": Param(1, 1, 8, "fewest moving obstacles", True),
    "crossers_max": Param(4, 1, 8, "most moving obstacles", True),
    "speed_min": Param(0.2, 0.05, 3.0, "obstacle speed range (m/s)"),
    "speed_max": Param(0.8, 0.05, 3.0, "obstacle speed range (m/s)"),
    "circle_fraction": Param(0.5, 0.0, 1.0, "probability that an obstacle is a circle (else a box)"),
    "radius_min": Param(0.15, 0.05, 1.0, "circle radius range (m)"),
    "radius_max": Param(0.3, 0.05, 1.0, "circle radius range (m)"),
    "side_min": Param(0.2, 0.05, 1.0, "box side range (m)"),
    "side_max": Param(0.5, 0.05, 1.0, "box side range (m)"),
    "cross_angle": Param(0.5, 0.0, 1.2, "an obstacle moves across the path at 90 deg +- this (rad)"),
    "cross_min": Param(0.3, 0.1, 0.9, "crossing points along the path, fraction of its length"),
    "cross_max": Param(0.8, 0.1, 0.9, "crossing points along the path, fraction of its length"),
    "walk_speed": Param(0.3, 0.1, 1.0, "the nominal walk the crossing times are set against (m/s)"),
    "clearance": Param(0.5, 0.3, 1.5, "the nominal walk's base centre keeps this from every obstacle at every time (m)"),
    "gap_min": Param(0.3, 0.0, 5.0, "an obstacle passes its crossing point this long (s) before or after the nominal walk's window"),
    "gap_max": Param(2.0, 0.0, 10.0, "an obstacle passes its crossing point this long (s) before or after the nominal walk's window"),
    "replan_steps": Param(25, 10, 50, "mpc.replan_steps of the scene (control steps between replans)", True),
    "frozen": Param(False, 0, 1, "the same obstacles standing still where they are at t = 0 (the baseline)", boolean=True),
}


#: s between the times at which the crossing checks look at the scene
CROSSING_DT = 0.05


def _duration(p: Mapping[str, Any], length: float) -> float:
    """The MPC duration of a scene whose straight path through the goals is ``length`` m long (s)."""
    return float(round(5.0 + p["seconds_per_m"] * length))


def _nominal_walk(a: np.ndarray, b: np.ndarray, p: Mapping[str, Any], duration: float) -> tuple[np.ndarray, np.ndarray]:
    """(times [N], base xy [N, 2]) of the nominal walk: straight from a to b at walk_speed from t = 0, then
    standing at b, every CROSSING_DT over the run."""
    t = np.arange(0.0, duration + 1e-9, CROSSING_DT)
    L = max(float(np.linalg.norm(b - a)), 1e-9)
    return t, a + np.minimum(p["walk_speed"] * t / L, 1.0)[:, None] * (b - a)


def _crosser_problem(kind: str, g: tuple, track: np.ndarray, moving: bool, walk: np.ndarray, t: np.ndarray,
                     path: np.ndarray, p: Mapping[str, Any]) -> str | None:
    """Why one obstacle (its centre ``track`` [N, 2] at times t) breaks the crossing rules, None if it does not."""
    rel = walk - track  # the walk relative to the shape's centre
    d = G.circle_distance(rel, (0.0, 0.0), g[1]) if kind == "circle" else G.rect_distance(rel, (0.0, 0.0), *g[1:])
    if np.min(d) < p["clearance"]:
        return (f"the nominal walk at {p['walk_speed']:g} m/s comes within {max(float(np.min(d)), 0.0):.2f} m of an "
                f"obstacle (at t = {t[int(np.argmin(d))]:.1f} s), less than the clearance {p['clearance']:g} m")
    if moving and np.min(np.linalg.norm(track[:, None] - path[None], axis=-1)) > G.bound_radius((kind, g)):
        return "an obstacle does not cross the straight path during the run"
    return None


def _meet(a: np.ndarray, ra: float, b: np.ndarray, rb: float) -> bool:
    """Whether two obstacles' bounding circles (radii ra, rb about the tracks a, b [N, 2]) overlap at some time."""
    return bool(np.min(np.linalg.norm(a - b, axis=1)) < ra + rb)


def _draw_crossing(rng, p) -> Draft:
    """One goal, and obstacles whose straight lines cross the straight path: obstacle i crosses the path at
    fraction s_i of its length at time tc_i = (s_i L / walk_speed) +- (W_i + g_i), where the first term is
    when the nominal walk (walk_speed from t = 0) passes there, W_i = (clearance + the obstacle's bounding
    radius) / speed is how long the obstacle takes to pass a robot standing there, and g_i is drawn from
    [gap_min, gap_max] s (before when that leaves tc_i >= 0.5 s and a coin says so, else after). Its centre
    at t = 0 is the crossing point minus velocity x tc_i. Each obstacle is drawn again (up to 30 times)
    until it passes :func:`_crosser_problem` and meets none of the ones before."""
    d = _one_goal(rng, p)
    d.sequence = True
    a, b = np.zeros(2), np.asarray(d.goals[0], float)
    L = float(np.linalg.norm(b - a))
    th = math.atan2(b[1] - a[1], b[0] - a[0])
    t, walk = _nominal_walk(a, b, p, _duration(p, L))
    path = np.linspace(a, b, 200)
    placed: list[tuple[np.ndarray, float]] = []  # (track, bounding radius)

    def make() -> tuple:
        s = _u(rng, p["cross_min"], p["cross_max"])
        heading = math.remainder(th + float(rng.choice([-1.0, 1.0])) * math.pi / 2
                                 + _u(rng, -p["cross_angle"], p["cross_angle"]), 2 * math.pi)
        u = _u(rng, p["speed_min"], p["speed_max"])
        v = u * np.array([math.cos(heading), math.sin(heading)])
        if rng.uniform() < p["circle_fraction"]:
            kind, size = "circle", _u(rng, p["radius_min"], p["radius_max"])
            bound = size
        else:
            kind, size = "rect", (_u(rng, p["side_min"], p["side_max"]), _u(rng, p["side_min"], p["side_max"]))
            bound = 0.5 * math.hypot(*size)
        t_walk = s * L / p["walk_speed"]
        offset = (p["clearance"] + bound) / u + _u(rng, p["gap_min"], p["gap_max"])
        before = t_walk - offset >= 0.5 and rng.uniform() < 0.5
        c0 = tuple(float(x) for x in a + s * (b - a) - v * (t_walk - offset if before else t_walk + offset))
        g = (c0, size) if kind == "circle" else (c0, size, heading)
        return kind, g, tuple(map(float, v)), c0 + t[:, None] * v, bound

    def ok(c: tuple) -> bool:
        kind, g, _, track, bound = c
        return (_crosser_problem(kind, g, track, True, walk, t, path, p) is None
                and not any(_meet(track, bound, other, r) for other, r in placed))

    for _ in range(_n(rng, p["crossers_min"], p["crossers_max"])):
        kind, g, v, track, bound = _place(rng, make, ok)
        placed.append((track, bound))
        if kind == "circle":
            d.circles.append(g)
            d.circle_velocity.append(v)
        else:
            d.rects.append(g)
            d.rect_velocity.append(v)
    return d


def crossing_problems(sc: Any, p: Mapping[str, Any]) -> list[str]:
    """Why a random_crossing scene (a Scenario with moving obstacles; frozen: none) is not feasible by
    construction, [] if it is: over the MPC run (``mpc.duration_s``), at every ``CROSSING_DT``,

    - the nominal walk (straight from the start at ``walk_speed``, then standing at the goal) keeps its
      base centre ``clearance`` from every obstacle where it is then: a way through exists in time and
      space (the robot passes each crossing point while the obstacle is elsewhere);
    - every moving obstacle crosses the straight start-goal path during the run;
    - no two obstacles overlap (their bounding circles), so no obstacle passes through another."""
    if not sc.moving:
        return []
    a, b = np.asarray(sc.start_xy, float), np.asarray(sc.goal_points[0], float)
    t, walk = _nominal_walk(a, b, p, float(sc.mpc["duration_s"]))
    path = np.linspace(a, b, 200)
    shapes = G.tagged(sc.circles, sc.rectangles)
    motions = [*sc.motions[0], *sc.motions[1]]
    tracks = [np.broadcast_to(np.asarray(g[0], float), (len(t), 2)) if m is None else m.position(g[0], t)
              for (_, g), m in zip(shapes, motions, strict=True)]
    for (kind, g), m, track in zip(shapes, motions, tracks, strict=True):
        if (why := _crosser_problem(kind, g, track, m is not None, walk, t, path, p)) is not None:
            return [why]
    radii = [G.bound_radius(sh) for sh in shapes]
    for i in range(len(shapes)):
        for j in range(i + 1, len(shapes)):
            if _meet(tracks[i], radii[i], tracks[j], radii[j]):
                return ["two obstacles meet during the run"]
    return []


FAMILIES: dict[str, Family] = {
    "random_obstacles": Family("random_obstacles", "start, one goal 1.5-2.5 m away, 3-8 circles and rotated rectangles between them",
                               {**_common(_ONE_GOAL), **_OBSTACLES}, _draw_obstacles, True, False),
    "random_holes": Family("random_holes", "start, one goal 1.5-2.5 m away, narrow rotated strips (0.08-0.2 m) and patches between them",
                           {**_common(_ONE_GOAL), **_HOLES}, _draw_holes, False, True),
    "random_mixed": Family("random_mixed", "a sequence of 2-4 goals with obstacles and holes along the way",
                           _mixed_params(), _draw_mixed, True, True),
    "random_crossing": Family("random_crossing", "start, one goal 2-3 m away, 1-4 obstacles crossing the way at 0.2-0.8 m/s",
                              {**_common({}), **_CROSSING}, _draw_crossing, True, False, crossing_problems),
}


# ----------------------------------------------------------------------------------------------
# parameters, feasibility, the scenario mapping
# ----------------------------------------------------------------------------------------------


def get_family(name: str) -> Family:
    if name not in FAMILIES:
        raise UsageError(f"unknown family {name!r}; families: {', '.join(FAMILIES)}")
    return FAMILIES[name]


def resolve_params(name: str, given: Mapping[str, Any] | None = None) -> dict[str, float | int]:
    """The family's defaults with ``given`` overrides, each checked against its range, min <= max checked."""
    fam = get_family(name)
    out = {k: p.default for k, p in fam.params.items()}
    for k, v in (given or {}).items():
        if k not in fam.params:
            raise UsageError(f"{name}: unknown parameter {k!r}; parameters: {', '.join(fam.params)}")
        out[k] = fam.params[k].parse(name, k, v)
    for k in fam.params:
        if k.endswith("_min") and k[:-4] + "_max" in out and out[k] > out[k[:-4] + "_max"]:
            raise UsageError(f"{name}: {k} ({out[k]:g}) must not exceed {k[:-4]}_max ({out[k[:-4] + '_max']:g})")
    kind = lambda p: bool if p.boolean else int if p.integer else float  # noqa: E731
    return {k: kind(fam.params[k])(v) for k, v in out.items()}


def parse_family_sets(pairs: list[str] | None) -> dict[str, str]:
    out = {}
    for pair in pairs or []:
        if "=" not in pair or not pair.split("=", 1)[0].strip():
            raise UsageError(f"--family-set takes KEY=VALUE (e.g. obstacles_max=5), got {pair!r}")
        k, v = pair.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def check(sc: Any, p: Mapping[str, Any], *, obstacles: bool = True, holes: bool = True) -> list[str]:
    """Why a scene (a :class:`stages.plan.scenario.Scenario`) is not feasible under the family parameters
    ``p`` (corridor, step_width, hole_clearance, hole_gap, stance_clearance, blocking_min); [] if it is."""
    why = []
    points = [sc.start_xy, *sc.goal_points]
    holes_t = G.tagged(sc.step_circles, sc.step_rectangles)
    obst_t = G.tagged(sc.circles, sc.rectangles)
    if holes and holes_t:
        wide = [h for h in holes_t if G.min_width(h) > p["step_width"]]
        for i, a in enumerate(holes_t):
            if not all(G.apart(a, b, p["hole_gap"]) for b in [*holes_t[i + 1:], *obst_t]):
                why.append(f"a hole is closer than {p['hole_gap']:g} m to another hole or an obstacle")
                break
        near = G.shapes_distance(np.asarray(points, float), sc.step_circles, sc.step_rectangles)
        if np.any(near < p["stance_clearance"]):
            why.append(f"the start or a goal is within {p['stance_clearance']:g} m of a hole")
        if wide and not G.corridor_connected(points, p["corridor"] / 2, sc.circles, sc.rectangles,
                                             extra=[(h, p["hole_clearance"]) for h in wide]):
            why.append(f"no way round the holes wider than {p['step_width']:g} m")
    if obstacles and obst_t:
        if not G.corridor_connected(points, p["corridor"] / 2, sc.circles, sc.rectangles):
            why.append(f"no free corridor {p['corridor']:g} m wide joins the start and the goals")
        if p.get("blocking_min", 0) > 0:
            blocking = 0
            for a, b in zip(points[:-1], points[1:], strict=True):
                seg = np.linspace(a, b, 200)
                d = np.stack([G.shapes_distance(seg, [c], []) for c in sc.circles]
                             + [G.shapes_distance(seg, [], [r]) for r in sc.rectangles], 0)
                blocking += int(np.sum(d.min(1) < p["corridor"] / 2))
            if blocking < p["blocking_min"]:
                why.append(f"fewer than {p['blocking_min']} obstacles lie in the straight corridor")
    return why


def _round(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return round(float(v), _DIGITS) + 0.0
    if isinstance(v, list | tuple | np.ndarray):
        return [_round(x) for x in v]
    return v


def _raw(name: str, seed: int, p: Mapping[str, Any], d: Draft) -> dict[str, Any]:
    length = sum(float(np.linalg.norm(b - a)) for a, b in _path(d.start, d.goals))
    raw: dict[str, Any] = {
        "name": f"{name} {seed}",
        "description": f"generated: family {name}, seed {seed}" + (", obstacles frozen" if p.get("frozen") else ""),
        "horizon_s": float(p["horizon_s"]),
        "start": {"pose": "standing", "xy": _round(d.start), "yaw": _round(d.yaw)},
        "goals": ({"end": _round(d.goals[0])} if len(d.goals) == 1 and not d.sequence else {"sequence": _round(d.goals)})
        | {"reach_tolerance": float(p["reach_tolerance"])},
    }
    moves = not p.get("frozen", False)  # frozen: the same obstacles without their motion, where they are at t = 0

    def motion(velocities: list, i: int) -> dict:
        return {"motion": {"velocity": _round(velocities[i])}} if moves and i < len(velocities) else {}

    if d.circles or d.rects:
        raw["obstacles"] = {k: v for k, v in (
            ("circles", [{"center": _round(c), "radius": _round(r)} | motion(d.circle_velocity, i)
                         for i, (c, r) in enumerate(d.circles)]),
            ("rectangles", [{"center": _round(c), "size": _round(s), "yaw": _round(y)} | motion(d.rect_velocity, i)
                            for i, (c, s, y) in enumerate(d.rects)])) if v}
    if d.hole_circles or d.hole_rects:
        raw["step_obstacles"] = {k: v for k, v in (
            ("circles", [{"center": _round(c), "radius": _round(r)} for c, r in d.hole_circles]),
            ("rectangles", [{"center": _round(c), "size": _round(s), "yaw": _round(y)} for c, s, y in d.hole_rects])) if v}
    raw["mpc"] = {"duration_s": _duration(p, length)}
    if "replan_steps" in p:
        raw["mpc"]["replan_steps"] = int(p["replan_steps"])
    caps = capacities(p)
    if caps:
        raw["algorithm"] = {"capacity": caps}
    return raw


def capacities(p: Mapping[str, Any]) -> dict[str, int]:
    """The obstacle array sizes that fit every scene of these parameters, where they exceed the plan
    config's default capacities (which every scene within them shares): all seeds of a family then
    share one compiled planner (plan config ``capacity``). Empty for the default family parameters."""
    obs = int(p.get("obstacles_max", 0))
    strips, patches = int(p.get("strips_max", 0)), int(p.get("patches_max", 0))
    need = {"circles": obs, "rectangles": obs, "step_circles": patches, "step_rectangles": strips + patches}
    return {k: v for k, v in need.items() if v > DEFAULT_CAPACITY[k]}


@functools.cache
def _mpc_sections() -> dict[str, Any]:
    from stages.plan.scenario import load_scenario

    base = load_scenario(MPC_BASE).raw
    out = {k: base[k] for k in _PLANNER_SECTIONS if k in base}
    out["mpc"] = dict(base.get("mpc", {}))
    return out


def with_planner_sections(raw: dict[str, Any], mode: str) -> dict[str, Any]:
    """MPC: the planner sections of MPC_BASE (the scene keeps its own MPC duration); open loop: as is."""
    if mode != "mpc":
        return raw
    sec = copy.deepcopy(_mpc_sections())
    mpc = {**sec.pop("mpc"), **raw["mpc"]}
    out = {**raw, **sec, "mpc": mpc}
    out["algorithm"] = {**sec.get("algorithm", {}), **raw.get("algorithm", {})}
    out["description"] = raw["description"] + f", MPC settings of {MPC_BASE}"
    return out


def generate(name: str, seed: int, params: Mapping[str, Any] | None = None, *, mode: str = "open_loop") -> dict[str, Any]:
    """The scenario mapping of ``name`` for ``seed`` (deterministic); UsageError if no feasible draw.

    ``mode`` (open_loop | mpc) only selects the planner sections (see the module docstring); the
    geometry of a seed is the same in both."""
    from stages.plan.scenario import parse_scenario

    fam = get_family(name)
    p = resolve_params(name, params)
    rng = np.random.default_rng([int(seed), zlib.crc32(name.encode())])
    last: list[str] = []
    for _ in range(MAX_DRAWS):
        try:
            draft = fam.draw(rng, p)
        except _Infeasible:
            last = ["an obstacle or hole found no place clear of the start, the goals and the other holes"]
            continue
        raw = _raw(name, seed, p, draft)
        sc = parse_scenario(raw, f"{name} seed {seed}")
        last = check(sc, p, obstacles=fam.obstacles, holes=fam.holes)
        if not last and fam.check is not None:  # frozen scenes pass the moving scene's rules too (same seeds)
            last = fam.check(sc if not p.get("frozen") else parse_scenario(_raw(name, seed, {**p, "frozen": False}, draft)), p)
        if not last:
            return with_planner_sections(raw, mode)
    raise UsageError(f"{name} seed {seed}: no feasible scene in {MAX_DRAWS} draws with these parameters "
                     f"(last: {last[0]}); ask for fewer or smaller obstacles/holes or longer distances")
