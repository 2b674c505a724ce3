"""Planning scenarios: a YAML (or JSON) file schema, its validation, the built-ins, and sampling.

Schema (every key optional unless marked; unknown keys are errors; lengths m, angles rad)::

    name: Step Checkerboard            # required, a string
    description: ...                   # free text
    thesis: "4.3"                      # where the scenario comes from
    horizon_s: 6.0                     # planning horizon (> 0)
    iterations: 200                    # or {autoregressive: 600, spline: 150}
    vae: autoregressive                # the VAE the scenario was made for (autoregressive | spline)
    start:
      pose: standing                   # standing | dataset (dataset needs `--start dataset:NAME:STEP`)
      xy: [0.0, 0.0]                   # where the current base is placed
      yaw: 3.14159                     # its heading (dataset states are rotated to it)
      sample: {x: [-0.2, 0.2], y: [-0.5, 0.5], yaw: [a, b]}   # --eval ranges (each optional)
    goals:
      end: [-1.5, 0.0]                 # end goal xy (optional)
      mid: [-0.8, 0.3]                 # mid goal xy (optional)
      end_yaw: 3.14159                 # end heading (optional)
      sequence: [[2.0, 0.0], [0.0, 0.0]]   # MPC goal list (a single plan heads for the first)
      reach_tolerance: 0.15            # MPC: distance at which the next goal becomes active
      sample:                          # --eval goal sampling (one of the forms)
        end: {x: [-2.0, -1.0], y: [-1.5, 1.5]}
        mid: {x: [..], y: [..]}
        two_goals: {max_total: 2.0, min_leg: 0.2}    # mid and end, path length and leg limits
    obstacles:                         # normal obstacles (nothing of the robot may enter)
      circles: [{center: [x, y], radius: r}]
      rectangles: [{center: [x, y], size: [sx, sy], yaw: 0.0}]
      # either may move (see "Moving obstacles" below):
      #   motion: {velocity: [vx, vy]}                        m/s, from `center` at t = 0
      #   motion: {waypoints: [[t, x, y], ...], loop: false}  no `center` then (it is the t = 0 position)
    step_obstacles:                    # holes (static): no foot contact inside; same shapes, plus
      checkerboard: {center: [x, y], cell: 0.15, rows: 8, cols: 15, yaw: 0.0, phase: 0}
    weights: {goal_pos_end: 13000}     # reward-weight overrides (names: stages.plan.rewards)
    tolerances: {step_obs_rect_tol: 0.05}
    goal_distance: {metric: geodesic}  # end-goal distance around obstacles (stages.plan.navigation)
    collision: {knee_offset: [-0.2, 0.0]}
    algorithm: {components: 5, samples: 50}          # planner settings (config keys of `plan`, incl. capacity)
    mpc: {duration_s: 45.0, replan_steps: 50}   # execute --mpc: run length, control steps between replans

Moving obstacles (:mod:`stages.motion`): ``velocity`` moves the centre at a constant velocity from
``center`` at t = 0 (t: the run's simulated time, s); ``waypoints`` are [t, x, y] rows with times >= 0
and increasing, linear between them, holding still before the first and after the last; ``loop: true``
repeats them with the period of the last time and needs a closed path (the last waypoint at the first's
position). Speeds at most ``stages.motion.MAX_SPEED`` (3 m/s), at most 1000 waypoints. The start must be
clear of every obstacle where it is at t = 0; goals are checked against the static obstacles only (a
moving one may pass over a goal). Holes do not move.

A checkerboard of ``rows`` x ``cols`` cells (rows along the board's x axis) makes every second cell
a hole, starting with the corner cell when ``phase`` is 0. Built-in scenarios live in
``examples/scenarios``; refer to them by file stem (``step_checkerboard``) or by name.

Bounds (:mod:`stages.limits`, ``docs/limits.md``): coordinates, sizes and sampling ranges lie within the
workspace (+-100 m), at most 1000 obstacles and holes (a checkerboard at most 2000 cells), at most 32
goals, horizon_s <= 60 s, iterations <= 100 000, mpc.duration_s <= 3600 s; a value outside is an error
naming the key. :func:`check_scene` then checks the scene itself (at least one goal; the start, its
standing feet and the goals clear of the obstacles; the start and its feet clear of the holes; no goal
where a hole covers the whole stance): every scene a command runs, sampled ones after each draw, passes
it before anything is compiled.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from stages import limits
from stages.config import read_mapping_file
from stages.errors import UsageError, clip
from stages.paths import what_is
from stages.robot import constants as robot_constants
from stages.robot.kinematics import feet_in_base
from stages.vae.kinds import NAMES as KIND_NAMES

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "examples" / "scenarios"
VAE_KINDS = KIND_NAMES

_TOP = {"name", "description", "thesis", "horizon_s", "iterations", "vae", "start", "goals", "obstacles",
        "step_obstacles", "weights", "tolerances", "goal_distance", "collision", "algorithm", "mpc"}
_START = {"pose", "xy", "yaw", "sample"}
_GOALS = {"end", "mid", "end_yaw", "sequence", "reach_tolerance", "sample"}
_GOAL_SAMPLE = {"end", "mid", "two_goals", "sequence"}
_RANGE_KEYS = {"x", "y", "yaw"}
_OBS = {"circles", "rectangles"}
_STEP_OBS = {"circles", "rectangles", "checkerboard"}
_CIRCLE = {"center", "radius"}
_RECT = {"center", "size", "yaw"}
_MOTION = {"velocity", "waypoints", "loop"}
_BOARD = {"center", "cell", "rows", "cols", "yaw", "phase"}
_COLLISION = {"base_points", "knee_offset", "obs_rect_ells_expos", "obs_rect_ells_weights",
              "step_obs_rect_ells_expos", "step_obs_rect_ells_weights"}
_ALGORITHM = {"components", "samples", "gmmvi", "capacity", "polish"}
_MPC = {"duration_s", "replan_steps"}  # both read by stages.execute.stage.resolve_config
#: mpc.replan_steps at most: the control steps (50 Hz) of the longest run
MAX_REPLAN_STEPS = int(limits.MAX_DURATION_S * 50)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated scenario. Shapes are plain tuples (world frame, m / rad)."""

    name: str
    source: str
    description: str = ""
    thesis: str = ""
    horizon_s: float | None = None
    iterations: dict | None = None  # {kind: int}
    vae: str | None = None
    start_pose: str = "standing"
    start_xy: tuple[float, float] = (0.0, 0.0)
    start_yaw: float = 0.0
    start_sample: dict | None = None
    goal_end: tuple[float, float] | None = None
    goal_mid: tuple[float, float] | None = None
    goal_end_yaw: float | None = None
    goal_sequence: tuple[tuple[float, float], ...] = ()
    reach_tolerance: float = 0.15
    goal_sample: dict | None = None
    circles: tuple = ()  # ((x, y), r); a moving one where it is at t = 0
    rectangles: tuple = ()  # ((x, y), (sx, sy), yaw)
    # stages.motion.Motion or None per circle / rectangle (shorter tuples: the rest are static)
    circle_motion: tuple = ()
    rect_motion: tuple = ()
    step_circles: tuple = ()
    step_rectangles: tuple = ()
    weights: dict = dataclasses.field(default_factory=dict)
    tolerances: dict = dataclasses.field(default_factory=dict)
    goal_distance: dict = dataclasses.field(default_factory=dict)
    collision: dict = dataclasses.field(default_factory=dict)
    algorithm: dict = dataclasses.field(default_factory=dict)
    mpc: dict = dataclasses.field(default_factory=dict)
    raw: dict = dataclasses.field(default_factory=dict)

    def iterations_for(self, kind: str) -> int | None:
        return None if self.iterations is None else self.iterations.get(kind)

    def with_goals(self, end=None, mid=None, end_yaw=None) -> Scenario:
        return dataclasses.replace(self, goal_end=None if end is None else tuple(map(float, end)),
                                   goal_mid=None if mid is None else tuple(map(float, mid)),
                                   goal_end_yaw=end_yaw)

    def with_start(self, xy=None, yaw=None) -> Scenario:
        return dataclasses.replace(self, start_xy=self.start_xy if xy is None else tuple(map(float, xy)),
                                   start_yaw=self.start_yaw if yaw is None else float(yaw))

    @property
    def motions(self) -> tuple[tuple, tuple]:
        """(circle motions, rectangle motions): a Motion or None for every circle and rectangle."""
        pad = lambda m, n: tuple(m[:n]) + (None,) * (n - len(m[:n]))
        return pad(self.circle_motion, len(self.circles)), pad(self.rect_motion, len(self.rectangles))

    @property
    def moving(self) -> bool:
        """Whether an obstacle of the scene moves."""
        return any(m is not None for ms in self.motions for m in ms)

    def static_only(self) -> Scenario:
        """The scene without its moving obstacles (what the path-distance goal field is computed on)."""
        cm, rm = self.motions
        return dataclasses.replace(self, circles=tuple(c for c, m in zip(self.circles, cm, strict=True) if m is None),
                                   rectangles=tuple(r for r, m in zip(self.rectangles, rm, strict=True) if m is None),
                                   circle_motion=(), rect_motion=())

    @property
    def goal_points(self) -> list[tuple[float, float]]:
        """The goals in walking order: the sequence, else mid then end (those that are set)."""
        return list(self.goal_sequence) or [g for g in (self.goal_mid, self.goal_end) if g is not None]

    @property
    def goals_before_end(self) -> int:
        """How many of :attr:`goal_points` one plan to :attr:`active_end_goal` passes first: 1 for a mid
        goal; 0 for a goal sequence (one plan goes to its first goal) or a single goal."""
        end = self.active_end_goal
        return self.goal_points.index(end) if end is not None else 0

    @property
    def active_end_goal(self) -> tuple[float, float] | None:
        if self.goal_end is not None:
            return self.goal_end
        return self.goal_sequence[0] if self.goal_sequence else None


# ----------------------------------------------------------------------------------------------
# validation helpers: every message names the field and says what is allowed
# ----------------------------------------------------------------------------------------------


class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, msg: str) -> None:
        raise UsageError(f"scenario {self.source}: '{field}' {msg}")

    def keys(self, d: Any, field: str, allowed: set[str]) -> dict:
        if not isinstance(d, Mapping):
            self.fail(field, f"must be a mapping with keys from {sorted(allowed)}, got {clip(d)}")
        for k in d:
            if k not in allowed:
                name = str(k) if len(str(k)) <= 60 else str(k)[:57] + "..."
                where = f"{field}.{name}" if field else name
                self.fail(where, f"is not a known key; allowed here: {', '.join(sorted(allowed))}")
        return dict(d)

    def number(self, v: Any, field: str, *, positive: bool = False, nonneg: bool = False,
               bound: float | None = None) -> float:
        """A finite number; ``bound``: its magnitude at most this (coordinates: the workspace)."""
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            self.fail(field, f"must be a finite number, got {clip(v)}")
        if positive and v <= 0:
            self.fail(field, f"must be > 0, got {clip(v)}")
        if nonneg and v < 0:
            self.fail(field, f"must be >= 0, got {clip(v)}")
        if bound is not None and abs(v) > bound:
            lo = "0" if positive or nonneg else f"{-bound:g}"
            self.fail(field, f"must be in [{lo}, {bound:g}] (docs/limits.md), got {clip(v)}")
        return float(v)

    def integer(self, v: Any, field: str, minimum: int = 1, maximum: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            self.fail(field, f"must be an integer >= {minimum}, got {clip(v)}")
        if maximum is not None and v > maximum:
            self.fail(field, f"must be an integer in [{minimum}, {maximum}] (docs/limits.md), got {clip(v)}")
        return int(v)

    def vec(self, v: Any, field: str, n: int = 2, *, positive: bool = False,
            bound: float | None = limits.WORKSPACE_M) -> tuple[float, ...]:
        """``n`` numbers (coordinates by default: within the workspace)."""
        what = f"a list of {n} {'positive ' if positive else ''}numbers"
        if not isinstance(v, list | tuple) or len(v) != n:
            self.fail(field, f"must be {what}, got {clip(v)}")
        return tuple(self.number(x, f"{field}[{i}]", positive=positive, bound=bound) for i, x in enumerate(v))

    def interval(self, v: Any, field: str, bound: float | None = limits.WORKSPACE_M) -> tuple[float, float]:
        lo, hi = self.vec(v, field, bound=bound)
        return (min(lo, hi), max(lo, hi))

    def string(self, v: Any, field: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(v, str) or (choices and v not in choices):
            allowed = f"one of {', '.join(choices)}" if choices else "a string"
            self.fail(field, f"must be {allowed}, got {clip(v)}")
        return v


def _shapes(ctx: _Ctx, d: Any, field: str, allowed: set[str], moving: bool = False) -> tuple[list, list, list, list]:
    """(circles, rectangles, circle motions, rectangle motions) of an obstacles section; ``moving``: shapes
    may have a ``motion`` (the obstacles; holes are static)."""
    d = ctx.keys(d if d is not None else {}, field, allowed)
    circles, rects, cmot, rmot = [], [], [], []
    for i, c in enumerate(_as_list(ctx, d.get("circles", []), f"{field}.circles")):
        f = f"{field}.circles[{i}]"
        _static_holes(ctx, c, f, moving)
        c = ctx.keys(c, f, _CIRCLE | ({"motion"} if moving else set()))
        motion, center = _motion_of(ctx, c, f, "needs 'center' [x, y] and 'radius' (> 0)", "radius" in c)
        circles.append((center, ctx.number(c["radius"], f + ".radius", positive=True, bound=limits.WORKSPACE_M)))
        cmot.append(motion)
    for i, r in enumerate(_as_list(ctx, d.get("rectangles", []), f"{field}.rectangles")):
        f = f"{field}.rectangles[{i}]"
        _static_holes(ctx, r, f, moving)
        r = ctx.keys(r, f, _RECT | ({"motion"} if moving else set()))
        motion, center = _motion_of(ctx, r, f, "needs 'center' [x, y] and 'size' [sx, sy] (> 0); 'yaw' is optional",
                                    "size" in r)
        rects.append((center, ctx.vec(r["size"], f + ".size", positive=True, bound=2 * limits.WORKSPACE_M),
                      ctx.number(r.get("yaw", 0.0), f + ".yaw")))
        rmot.append(motion)
    if "checkerboard" in d:
        rects += _checkerboard(ctx, d["checkerboard"], f"{field}.checkerboard")
    if len(circles) + len(rects) > limits.MAX_SHAPES:
        ctx.fail(field, f"holds {len(circles) + len(rects)} shapes, more than {limits.MAX_SHAPES} (docs/limits.md)")
    if not any(m is not None for m in cmot + rmot):
        cmot, rmot = [], []
    return circles, rects, cmot, rmot


def _static_holes(ctx: _Ctx, shape: Any, field: str, moving: bool) -> None:
    """Holes do not move: a ``motion`` there is an error saying so (rather than "not a known key")."""
    if not moving and isinstance(shape, Mapping) and "motion" in shape:
        ctx.fail(f"{field}.motion", "is not allowed: holes (step_obstacles) do not move; only obstacles "
                                    "(the obstacles section) can have a motion")


def _motion_of(ctx: _Ctx, shape: dict, field: str, needs: str, has_size: bool) -> tuple[Any, tuple[float, float]]:
    """(the shape's Motion or None, its centre at t = 0): waypoint motion gives the centre, else 'center'."""
    motion = _motion(ctx, shape["motion"], field + ".motion") if "motion" in shape else None
    if motion is not None and motion.waypoints:
        if "center" in shape:
            ctx.fail(field + ".center", "is given by motion.waypoints (the position at t = 0): drop 'center'")
        if not has_size:
            ctx.fail(field, needs.replace("'center' [x, y] and ", ""))
        return motion, tuple(float(v) for v in motion.position(None, 0.0))
    if "center" not in shape or not has_size:
        ctx.fail(field, needs)
    return motion, ctx.vec(shape["center"], field + ".center")


def _motion(ctx: _Ctx, m: Any, field: str) -> Any:
    """A validated ``motion`` mapping -> :class:`stages.motion.Motion`."""
    from stages import motion as M

    m = ctx.keys(m, field, _MOTION)
    if ("velocity" in m) == ("waypoints" in m):
        ctx.fail(field, "needs exactly one of 'velocity' [vx, vy] (m/s) or 'waypoints' [[t, x, y], ...] (s, m)")
    if "velocity" in m:
        if "loop" in m:
            ctx.fail(field + ".loop", "applies to waypoints only (a constant velocity never comes back)")
        v = ctx.vec(m["velocity"], field + ".velocity", bound=M.MAX_SPEED)
        if math.hypot(*v) > M.MAX_SPEED:
            ctx.fail(field + ".velocity", f"is {math.hypot(*v):g} m/s, faster than {M.MAX_SPEED:g} m/s (docs/limits.md)")
        return M.Motion(velocity=v)
    wps = _as_list(ctx, m["waypoints"], field + ".waypoints")
    if not 2 <= len(wps) <= M.MAX_WAYPOINTS:
        ctx.fail(field + ".waypoints", f"needs 2 to {M.MAX_WAYPOINTS} waypoints [t, x, y], got {len(wps)}")
    rows = []
    for i, w in enumerate(wps):
        f = f"{field}.waypoints[{i}]"
        if not isinstance(w, list | tuple) or len(w) != 3:
            ctx.fail(f, f"must be [t, x, y] (s, m, m), got {clip(w)}")
        t = ctx.number(w[0], f + "[0]", nonneg=True, bound=limits.MAX_DURATION_S)
        x, y = (ctx.number(v, f"{f}[{k + 1}]", bound=limits.WORKSPACE_M) for k, v in enumerate(w[1:]))
        if rows:
            t_prev, x_prev, y_prev = rows[-1]
            if t <= t_prev:
                ctx.fail(f, f"has time {t:g} s, not after the previous waypoint's {t_prev:g} s (times must increase)")
            speed = math.hypot(x - x_prev, y - y_prev) / (t - t_prev)
            if speed > M.MAX_SPEED:
                ctx.fail(f, f"is reached at {speed:.3g} m/s from the previous waypoint, faster than "
                            f"{M.MAX_SPEED:g} m/s (docs/limits.md)")
        rows.append((t, x, y))
    loop = m.get("loop", False)
    if not isinstance(loop, bool):
        ctx.fail(field + ".loop", f"must be true or false, got {clip(loop)}")
    if loop and math.hypot(rows[-1][1] - rows[0][1], rows[-1][2] - rows[0][2]) > 1e-6:
        ctx.fail(field + ".loop", "needs a closed path: the last waypoint at the first one's position "
                                  f"({rows[0][1]:g}, {rows[0][2]:g}), got ({rows[-1][1]:g}, {rows[-1][2]:g})")
    return M.Motion(waypoints=tuple(rows), loop=loop)


def _as_list(ctx: _Ctx, v: Any, field: str) -> list:
    if not isinstance(v, list):
        ctx.fail(field, f"must be a list, got {clip(v)}")
    return v


def _checkerboard(ctx: _Ctx, b: Any, field: str) -> list:
    b = ctx.keys(b, field, _BOARD)
    for k in ("center", "cell", "rows", "cols"):
        if k not in b:
            ctx.fail(field, "needs 'center', 'cell', 'rows' and 'cols' ('yaw', 'phase' optional)")
    cx, cy = ctx.vec(b["center"], field + ".center")
    cell = ctx.number(b["cell"], field + ".cell", positive=True, bound=limits.WORKSPACE_M)
    rows, cols = ctx.integer(b["rows"], field + ".rows"), ctx.integer(b["cols"], field + ".cols")
    if rows * cols > limits.MAX_CHECKER_CELLS:  # before a single cell is made
        ctx.fail(field, f"has {rows} x {cols} = {rows * cols:,} cells, more than {limits.MAX_CHECKER_CELLS} "
                        "(docs/limits.md)")
    if max(rows, cols) * cell > 2 * limits.WORKSPACE_M:
        ctx.fail(field, f"is {max(rows, cols) * cell:g} m long, larger than the workspace (docs/limits.md)")
    yaw = ctx.number(b.get("yaw", 0.0), field + ".yaw")
    phase = ctx.integer(b.get("phase", 0), field + ".phase", minimum=0) % 2
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for i in range(rows):
        for j in range(cols):
            if (i + j) % 2 != phase:
                continue
            lx, ly = (i - (rows - 1) / 2) * cell, (j - (cols - 1) / 2) * cell
            out.append(((cx + c * lx - s * ly, cy + s * lx + c * ly), (cell, cell), yaw))
    return out


def _xy_ranges(ctx: _Ctx, d: Any, field: str) -> dict:
    d = ctx.keys(d, field, _RANGE_KEYS)
    return {k: ctx.interval(v, f"{field}.{k}", bound=None if k == "yaw" else limits.WORKSPACE_M) for k, v in d.items()}


def _goal_sample(ctx: _Ctx, d: Any, field: str) -> dict:
    d = ctx.keys(d, field, _GOAL_SAMPLE)
    out: dict[str, Any] = {}
    for k in ("end", "mid"):
        if k in d:
            out[k] = _xy_ranges(ctx, d[k], f"{field}.{k}")
            if set(out[k]) - {"x", "y"} or len(out[k]) != 2:
                ctx.fail(f"{field}.{k}", "needs exactly 'x' and 'y' ranges")
    for k in ("two_goals", "sequence"):
        if k in d:
            allowed = {"max_total", "min_leg"} | ({"count"} if k == "sequence" else set())
            s = ctx.keys(d[k], f"{field}.{k}", allowed)
            out[k] = {"max_total": ctx.number(s.get("max_total", 2.0), f"{field}.{k}.max_total", positive=True,
                                              bound=limits.WORKSPACE_M),
                      "min_leg": ctx.number(s.get("min_leg", 0.2), f"{field}.{k}.min_leg", nonneg=True,
                                            bound=limits.WORKSPACE_M)}
            if k == "sequence":
                out[k]["count"] = ctx.integer(s.get("count", 2), f"{field}.{k}.count", maximum=limits.MAX_GOALS)
    return out


def parse_scenario(data: Any, source: str = "<dict>") -> Scenario:
    """Validate a scenario mapping (as loaded from YAML/JSON). UsageError naming the field otherwise."""
    ctx = _Ctx(source)
    d = ctx.keys(data, "", _TOP)
    if "name" not in d:
        ctx.fail("name", "is required (a string)")
    kw: dict[str, Any] = {"name": ctx.string(d["name"], "name"), "source": source, "raw": json.loads(json.dumps(d))}
    for k in ("description", "thesis"):
        if k in d:
            kw[k] = ctx.string(str(d[k]) if isinstance(d[k], int | float) else d[k], k)
    if "horizon_s" in d:
        kw["horizon_s"] = ctx.number(d["horizon_s"], "horizon_s", positive=True, bound=limits.MAX_HORIZON_S)
    if "iterations" in d:
        it = d["iterations"]
        if isinstance(it, Mapping):
            it = ctx.keys(it, "iterations", set(VAE_KINDS))
            kw["iterations"] = {k: ctx.integer(v, f"iterations.{k}", maximum=limits.MAX_ITERATIONS) for k, v in it.items()}
        else:
            n = ctx.integer(it, "iterations", maximum=limits.MAX_ITERATIONS)
            kw["iterations"] = {k: n for k in VAE_KINDS}
    if "vae" in d:
        kw["vae"] = ctx.string(d["vae"], "vae", VAE_KINDS)

    s = ctx.keys(d.get("start", {}), "start", _START)
    if "pose" in s:
        kw["start_pose"] = ctx.string(s["pose"], "start.pose", ("standing", "dataset"))
    if "xy" in s:
        kw["start_xy"] = ctx.vec(s["xy"], "start.xy")
    if "yaw" in s:
        kw["start_yaw"] = ctx.number(s["yaw"], "start.yaw")
    if "sample" in s:
        kw["start_sample"] = _xy_ranges(ctx, s["sample"], "start.sample")

    g = ctx.keys(d.get("goals", {}), "goals", _GOALS)
    for k, name in (("end", "goal_end"), ("mid", "goal_mid")):
        if g.get(k) is not None:
            kw[name] = ctx.vec(g[k], f"goals.{k}")
    if g.get("end_yaw") is not None:
        kw["goal_end_yaw"] = ctx.number(g["end_yaw"], "goals.end_yaw")
    if "sequence" in g:
        seq = _as_list(ctx, g["sequence"], "goals.sequence")
        if len(seq) > limits.MAX_GOALS:
            ctx.fail("goals.sequence", f"holds {len(seq)} goals, more than {limits.MAX_GOALS} (docs/limits.md)")
        kw["goal_sequence"] = tuple(ctx.vec(p, f"goals.sequence[{i}]") for i, p in enumerate(seq))
    if "reach_tolerance" in g:
        kw["reach_tolerance"] = ctx.number(g["reach_tolerance"], "goals.reach_tolerance", positive=True,
                                           bound=limits.WORKSPACE_M)
    if "sample" in g:
        kw["goal_sample"] = _goal_sample(ctx, g["sample"], "goals.sample")

    kw["circles"], kw["rectangles"], kw["circle_motion"], kw["rect_motion"] = map(
        tuple, _shapes(ctx, d.get("obstacles"), "obstacles", _OBS, moving=True))
    kw["step_circles"], kw["step_rectangles"] = map(tuple, _shapes(ctx, d.get("step_obstacles"), "step_obstacles", _STEP_OBS)[:2])

    from stages.plan.rewards import DEFAULT_TOLERANCES, DEFAULT_WEIGHTS

    for key, allowed in (("weights", DEFAULT_WEIGHTS), ("tolerances", DEFAULT_TOLERANCES)):
        sec = ctx.keys(d.get(key, {}), key, set(allowed))
        kw[key] = {k: ctx.number(v, f"{key}.{k}") for k, v in sec.items()}
    # values are type-checked against the plan config when it is resolved (stage.resolve_config)
    from stages.plan.navigation import DEFAULT_GOAL_DISTANCE

    kw["goal_distance"] = ctx.keys(d.get("goal_distance") or {}, "goal_distance", set(DEFAULT_GOAL_DISTANCE))
    kw["collision"] = ctx.keys(d.get("collision") or {}, "collision", _COLLISION)
    kw["algorithm"] = ctx.keys(d.get("algorithm") or {}, "algorithm", _ALGORITHM)
    m = ctx.keys(d.get("mpc", {}) or {}, "mpc", _MPC)
    if "duration_s" in m:
        ctx.number(m["duration_s"], "mpc.duration_s", positive=True, bound=limits.MAX_DURATION_S)
    if "replan_steps" in m:
        ctx.integer(m["replan_steps"], "mpc.replan_steps", maximum=MAX_REPLAN_STEPS)
    kw["mpc"] = m
    return Scenario(**kw)


# ----------------------------------------------------------------------------------------------
# the scene itself: goals, and the start and goals clear of the obstacles and holes
# ----------------------------------------------------------------------------------------------

#: xy of the standing Go2's feet in its base frame (the default joint pose), m
STANDING_FEET_XY = feet_in_base(robot_constants.DEFAULT_JOINT_POS)[:, :2]
#: m from the base to the nearest standing foot: a goal where a hole reaches this far all round cannot be
#: stood on in any heading (a goal over a narrower hole can: the feet stand around it)
STANCE_REACH = float(np.linalg.norm(STANDING_FEET_XY, axis=1).min())


def _shape_names(sc: Scenario, holes: bool, static: bool = False) -> list[tuple[str, str, tuple]]:
    """(field name, kind, shape) of the obstacles (or holes) of ``sc``, as the file names them (moving
    obstacles where they are at t = 0; ``static``: without the moving ones)."""
    pre = "step_obstacles" if holes else "obstacles"
    circles, rects = (sc.step_circles, sc.step_rectangles) if holes else (sc.circles, sc.rectangles)
    cm, rm = ((None,) * len(circles), (None,) * len(rects)) if holes else sc.motions
    listed = len(((sc.raw.get(pre) or {}).get("rectangles")) or [])
    out = [(f"{pre}.circles[{i}]", "circle", c) for i, (c, m) in enumerate(zip(circles, cm, strict=True))
           if not (static and m is not None)]
    out += [(f"{pre}.rectangles[{i}]" if i < listed else f"a {pre}.checkerboard hole", "rect", r)
            for i, (r, m) in enumerate(zip(rects, rm, strict=True)) if not (static and m is not None)]
    return out


def _first_inside(points: np.ndarray, shapes: list[tuple[str, str, tuple]], depth: float = 0.0) -> str | None:
    """The name of the first shape that one of ``points`` [N, 2] lies inside by more than ``depth`` m."""
    from stages.geometry import (  # numpy + scipy: only for scenes with shapes
        circle_distance,
        rect_distance,
    )

    for name, kind, shape in shapes:
        d = circle_distance(points, *shape) if kind == "circle" else rect_distance(points, *shape)
        if np.any(d < -depth) or (depth == 0.0 and np.any(d <= 0.0)):
            return name
    return None


def _goals_given(sc: Scenario) -> bool:
    gs = sc.goal_sample or {}
    return sc.goal_end is not None or bool(sc.goal_sequence) or bool({"end", "two_goals", "sequence"} & set(gs))


def scene_problems(sc: Scenario) -> list[str]:
    """What makes ``sc`` a scene no plan can succeed in, one sentence each naming the field ([] if none):
    no goal; the start inside an obstacle or a hole, or its standing feet in one; a goal inside an
    obstacle, or where a hole covers the whole stance (:data:`STANCE_REACH` all round)."""
    out = []
    if not _goals_given(sc):
        seq = (sc.raw.get("goals") or {}).get("sequence")
        out.append("'goals.sequence' is empty; give at least one goal [x, y]" if seq == [] else
                   "'goals' has no goal: give goals.end [x, y], a goals.sequence or a goals.sample"
                   + (" (goals.mid is a goal on the way to goals.end)" if sc.goal_mid is not None else ""))
    obstacles, holes = _shape_names(sc, False), _shape_names(sc, True)
    static = _shape_names(sc, False, static=True)  # a moving obstacle may pass over a goal
    start = np.asarray([sc.start_xy], float)
    c, s = math.cos(sc.start_yaw), math.sin(sc.start_yaw)
    feet = start + STANDING_FEET_XY @ np.array([[c, s], [-s, c]])
    where = f"'start.xy' ({sc.start_xy[0]:g}, {sc.start_xy[1]:g})"
    for shapes, what in ((obstacles, "an obstacle"), (holes, "a hole")):
        if (name := _first_inside(start, shapes)) is not None:
            out.append(f"{where} lies inside {name} ({what}); the robot cannot start there: move the start out of it")
        elif sc.start_pose == "standing" and (name := _first_inside(feet, shapes)) is not None:
            out.append(f"{where}: the standing robot's feet (up to {np.linalg.norm(STANDING_FEET_XY, axis=1).max():.2f}"
                       f" m from the base) reach into {name} ({what}); move the start away from it")
    goals = [("goals.end", sc.goal_end), ("goals.mid", sc.goal_mid)]
    goals += [(f"goals.sequence[{i}]", g) for i, g in enumerate(sc.goal_sequence)]
    for field, xy in goals:
        if xy is None:
            continue
        at = f"'{field}' ({xy[0]:g}, {xy[1]:g})"
        point = np.asarray([xy], float)
        if (name := _first_inside(point, static)) is not None:
            out.append(f"{at} lies inside {name} (an obstacle); the plan cannot reach it: move the goal out of it")
        elif (name := _first_inside(point, holes, STANCE_REACH)) is not None:
            out.append(f"{at} lies more than {STANCE_REACH:.2f} m inside {name} (a hole): no stance keeps the "
                       "feet out of it; move the goal")
    return out


def check_scene(sc: Scenario) -> Scenario:
    """``sc`` if :func:`scene_problems` finds nothing, else UsageError with the first problem (every scene
    a command runs passes this before anything is compiled; sampled scenes after each draw)."""
    problems = scene_problems(sc)
    if problems:
        more = f" (and {len(problems) - 1} more problem{'s' if len(problems) > 2 else ''})" if len(problems) > 1 else ""
        raise UsageError(f"scenario {sc.source}: {problems[0]}{more}")
    return sc


def scene_fingerprint(sc: Scenario) -> str:
    """sha256 (16 hex) of a scene's geometry: start, goals, obstacles (and their motions) and holes (to 0.1 mm), so a plan can be
    checked against the scenario it is executed in."""
    import hashlib

    def r(v: Any) -> Any:
        if isinstance(v, tuple | list):
            return [r(x) for x in v]
        return round(float(v), 4) + 0.0 if isinstance(v, int | float) else v

    doc = {k: r(getattr(sc, k)) for k in ("start_xy", "goal_end", "goal_mid", "goal_sequence", "circles", "rectangles",
                                          "step_circles", "step_rectangles")}
    doc["start_yaw"] = r(sc.start_yaw)
    if sc.moving:  # static scenes keep the fingerprint they had before motions existed
        doc["motion"] = [[None if m is None else m.raw() for m in ms] for ms in sc.motions]
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def load_scenario_file(path: str | Path) -> Scenario:
    """A scenario file, parsed and its scene checked (:func:`check_scene`)."""
    p = Path(path)
    if what_is(p) == "does not exist":
        raise UsageError(f"scenario file {p} does not exist; `gmmloco plan --list-scenarios` shows the built-ins")
    data = read_mapping_file(p, "scenario")
    if data is None:
        raise UsageError(f"scenario {p} is empty; it needs at least a 'name'")
    return check_scene(parse_scenario(data, str(p)))


def builtin_paths() -> dict[str, Path]:
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.yaml"))}


def list_scenarios() -> list[Scenario]:
    return [load_scenario_file(p) for p in builtin_paths().values()]


def _slug(s: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in s.strip().lower()).strip("_")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by file stem or name (case and spaces ignored), or a scenario file path."""
    text = str(name_or_path)
    p = Path(text)
    if p.suffix in (".yaml", ".yml", ".json") or os.path.lexists(p):  # a dangling link or a loop is a file too
        return load_scenario_file(p)
    paths = builtin_paths()
    key = _slug(text)
    if key in paths:
        return load_scenario_file(paths[key])
    for sc in list_scenarios():
        if _slug(sc.name) == key:
            return sc
    known = ", ".join(paths) or "(none found in examples/scenarios)"
    raise UsageError(f"unknown scenario {text!r}; built-ins: {known}; or give a scenario file path")


# ----------------------------------------------------------------------------------------------
# sampling for --eval (numpy Generator)
# ----------------------------------------------------------------------------------------------


def _uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _goal_chain(rng, start_xy, count: int, max_total: float, min_leg: float) -> list[tuple[float, float]]:
    below = np.tril_indices(count + 1, -1)
    for _ in range(10000):
        pts = [np.asarray(start_xy, float)]
        for _ in range(count):
            pts.append(pts[0] + rng.uniform(-max_total, max_total, size=2))
        p = np.asarray(pts)
        legs = np.linalg.norm(p[1:] - p[:-1], axis=1)  # numpy for the checks: count <= limits.MAX_GOALS
        sep = np.linalg.norm(p[:, None] - p[None], axis=-1)[below].min()
        if sum(legs) <= max_total and sep >= min_leg:
            return [tuple(map(float, q)) for q in pts[1:]]
    raise UsageError(f"cannot sample {count} goals with total length <= {max_total} m and legs >= {min_leg} m")


def sample_start(sc: Scenario, rng: np.random.Generator) -> Scenario:
    """Draw the start xy/yaw from ``start.sample`` (ranges absent there keep the scenario's values)."""
    if not sc.start_sample:
        return sc
    xy = list(sc.start_xy)
    for i, k in enumerate("xy"):
        if k in sc.start_sample:
            xy[i] = _uniform(rng, sc.start_sample[k])
    yaw = _uniform(rng, sc.start_sample["yaw"]) if "yaw" in sc.start_sample else sc.start_yaw
    return check_scene(sc.with_start(xy, yaw))


#: m a sampled goal keeps from every obstacle's edge: the Go2 cannot stand nearer in any heading (base
#: box and feet reach 0.16 m to the side), + 4 cm. Wall Gap goals 0.12-0.13 m behind a wall (seeds 4,
#: 116) were unreachable without a collision.
GOAL_CLEARANCE = 0.2
MAX_GOAL_DRAWS = 1000


def goal_clearance_ok(sc: Scenario, points: Any, clearance: float = GOAL_CLEARANCE) -> bool:
    """Whether every goal xy in ``points`` is at least ``clearance`` m from every (normal) obstacle."""
    from stages.geometry import shapes_distance  # numpy + scipy: only when sampling

    return not len(points) or bool(np.all(shapes_distance(np.asarray(points, float), sc.circles, sc.rectangles) >= clearance))


def sample_goals(sc: Scenario, rng: np.random.Generator) -> Scenario:
    """Draw goals from ``goals.sample`` (keeps the file's goals when it has no sample section), redrawn
    until they are :data:`GOAL_CLEARANCE` m clear of the obstacles (a draw that is clear at once uses
    the generator exactly as before)."""
    if not sc.goal_sample:
        return sc
    for _ in range(MAX_GOAL_DRAWS):
        out = _draw_goals(sc, rng)
        if goal_clearance_ok(sc, out.goal_points):
            return check_scene(out)
    raise UsageError(f"scenario {sc.source}: no goals.sample draw in {MAX_GOAL_DRAWS} is {GOAL_CLEARANCE} m clear of "
                     "the obstacles; widen the goal ranges or move the obstacles")


def _draw_goals(sc: Scenario, rng: np.random.Generator) -> Scenario:
    gs = sc.goal_sample
    if "two_goals" in gs:
        mid, end = _goal_chain(rng, sc.start_xy, 2, **gs["two_goals"])
        return sc.with_goals(end=end, mid=mid, end_yaw=sc.goal_end_yaw)
    if "sequence" in gs:
        s = gs["sequence"]
        seq = _goal_chain(rng, sc.start_xy, s["count"], s["max_total"], s["min_leg"])
        return dataclasses.replace(sc, goal_sequence=tuple(seq), goal_end=None)
    end, mid = sc.goal_end, sc.goal_mid
    if "end" in gs:
        end = (_uniform(rng, gs["end"]["x"]), _uniform(rng, gs["end"]["y"]))
    if "mid" in gs:
        mid = (_uniform(rng, gs["mid"]["x"]), _uniform(rng, gs["mid"]["y"]))
    return sc.with_goals(end=end, mid=mid, end_yaw=sc.goal_end_yaw)
