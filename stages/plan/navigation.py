"""Path distance to a goal around obstacles (a navigation function), for the goal rewards.

The thesis's goal rewards (Eq. 36) use the straight-line distance of the planned base position to
the goal. With a short MPC horizon that has a local minimum in front of an obstacle that lies on the
straight line (the Slalom's first goal is right behind the middle box): every plan that heads for a
gap first ends farther from the goal than standing still. Replacing the straight-line distance with
the shortest-path distance around the (inflated) obstacles removes that minimum: it decreases along
every path that makes progress through a gap. Our addition, not the thesis's; the scenario (or
``--set goal_distance.metric=geodesic``) switches it on.

The distance is computed once per goal on a fixed grid (Dijkstra on a 16-connected lattice, within
~3 % of the Euclidean length in free space; ``scipy.sparse.csgraph``) and looked up in the reward by
bilinear interpolation. Grid cells inside an obstacle grown by ``inflate`` are not forbidden but cost
``blocked_cost`` times their length, so the field is finite everywhere and still slopes out of an
obstacle. Outside the grid the distance is that of the nearest grid point plus the straight line to it.

Step obstacles (holes) are different: the base may pass over one as long as the feet can cross it. A
hole costs ``blocked_cost`` (grown by ``hole_inflate``) only along the lattice moves in which it is both
longer than ``step_over`` (a swing cannot carry a foot over it) and wider than ``straddle`` (it does not
fit between the left and right feet): a 0.15 m strip across the way is gone round at its end, a
Crosswalk strip is walked along (the base above it, the feet either side), a 0.15 m checkerboard cell
never blocks. ``metric: auto`` uses the field when the scene has obstacles, or holes that make a leg of
the walk at least ``detour`` longer than without them.

The end-goal reward looks at the plan's last step only, so a plan can end on the far side of a region
the path goes round (a blocking hole, an obstacle's grown margin) with its feet stepping over or its
base grazing it: its end is nearer the goal than that of the plan that goes round. ``rise_gain`` closes
that shortcut: the end's path distance grows by rise_gain x (the largest path distance along the plan -
the one at its first step - ``rise_slack``)+, so a plan gains nothing by climbing the field on its way.
``rise_slack`` leaves the small climbs of plans that pass an obstacle's margin or overshoot a goal.
"""

from __future__ import annotations

import functools
from typing import Any

import jax.numpy as jnp
import numpy as np
from flax import struct

from stages.plan.obstacles import inside, make_obstacles

#: plan-config section ``goal_distance`` (defaults).
DEFAULT_GOAL_DISTANCE: dict[str, Any] = {
    "metric": "auto",  # euclidean (thesis Eq. 36) | geodesic (path length around obstacles) | auto (geodesic
                       # when the scene has obstacles, or holes that lengthen the way; else euclidean)
    "inflate": 0.25,  # m the obstacles grow by for the path (about the Go2's half width + margin)
    "cells": 128,  # grid cells per side (static: a change recompiles the planner)
    "margin": 1.5,  # m around the start, goals and obstacles that the grid covers
    "blocked_cost": 10.0,  # cost per metre inside an inflated obstacle, relative to free space
    # step obstacles (holes) block the path only in the directions in which the robot cannot cross them:
    "step_over": 0.1,  # m: a hole at most this long in the direction of travel is stepped over (a dataset
                       # swing moves a foot 0.12 m at the median, 0.18 m at the 90th percentile)
    "straddle": 0.22,  # m: a hole at most this wide across the direction of travel passes between the left
                       # and right feet (stance width about 0.28 m between the feet centres)
    "hole_inflate": 0.3,  # m a blocking hole grows by (the feet reach about 0.19 m ahead of the base; 0.3
                          # chosen over 0.2 on the families' tuning seeds 0-7, docs/history.md)
    "detour": 0.05,  # auto: holes alone switch the path distance on when they make a leg this much longer
    # a plan must not climb the path distance on its way (e.g. step over a hole the path goes round): the
    # end-goal distance grows by rise_gain x (max over the plan - at its first step - rise_slack)+
    "rise_gain": 0.0,  # 0: the end only (open-loop plans); MPC plans take execute's mpc.rise_gain (5)
    "rise_slack": 0.2,  # m a plan may climb without cost (passing an obstacle's inflated margin, a goal overshot)
}
METRICS = ("euclidean", "geodesic", "auto")


def _hole_blocks(size: Any, yaw: float, theta: float, step_over: float, straddle: float) -> bool:
    """Whether a rectangular hole (sides ``size`` along its own axes, ``yaw``) blocks travel in direction
    ``theta``: too long along it to step over and too wide across it to pass between the feet."""
    a, b = abs(np.cos(theta - yaw)), abs(np.sin(theta - yaw))
    along, across = a * size[0] + b * size[1], b * size[0] + a * size[1]
    return along > step_over and across > straddle


def _blocking_holes(scenario: Any, settings: dict) -> tuple[tuple, tuple]:
    """The step obstacles that block some direction of travel: (circles, rectangles)."""
    return _blocking(tuple(scenario.step_circles), tuple(scenario.step_rectangles),
                     float(settings["step_over"]), float(settings["straddle"]))


@functools.lru_cache(maxsize=64)
def _blocking(circles: tuple, rects: tuple, step_over: float, straddle: float) -> tuple[tuple, tuple]:
    thetas = np.linspace(0.0, np.pi, 16, endpoint=False)
    return (tuple(c for c in circles if 2 * c[1] > max(step_over, straddle)),
            tuple(r for r in rects if any(_hole_blocks(r[1], r[2], t, step_over, straddle) for t in thetas)))


def _legs(scenario: Any) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """(from, to) of every leg the robot walks: start -> mid -> end, or start -> the goal sequence (and back
    to its first goal, as MPC wraps around)."""
    pts = [tuple(map(float, scenario.start_xy)), *(tuple(map(float, g)) for g in scenario.goal_points)]
    legs = list(zip(pts[:-1], pts[1:], strict=True))
    if len(scenario.goal_sequence) > 1:
        legs.append((pts[-1], pts[1]))
    return legs


def uses_geodesic(settings: dict, scenario: Any) -> bool:
    """Whether the end-goal rewards use the path distance for this scene. ``auto``: when it has obstacles,
    or holes that make some leg (start -> goals) at least ``detour`` longer than without them."""
    m = settings["metric"]
    if m != "auto":
        return m == "geodesic"
    if scenario.circles or scenario.rectangles:
        return True
    hc, hr = _blocking_holes(scenario, settings)
    if not (hc or hr):
        return False
    return _holes_lengthen(tuple(_legs(scenario)), hc, hr, _grid_settings(settings))


def _grid_settings(settings: dict) -> tuple:
    keys = ("cells", "margin", "inflate", "blocked_cost", "step_over", "straddle", "hole_inflate", "detour")
    return tuple((k, float(settings[k])) for k in keys)


@functools.lru_cache(maxsize=64)
def _holes_lengthen(legs: tuple, hole_circles: tuple, hole_rects: tuple, grid: tuple) -> bool:
    s = dict(grid)
    n = int(s["cells"])
    points = [p for leg in legs for p in leg]
    lo, side = grid_bounds(points, hole_circles, hole_rects, s["margin"])
    holes = (hole_circles, hole_rects, s["step_over"], s["straddle"], s["hole_inflate"])
    for a, b in legs:
        with_holes, free = (_field(_cached(b, (), (), tuple(lo), side, n, s["inflate"], s["blocked_cost"], h), lo, side)
                            for h in (holes, None))
        at = np.asarray(a, np.float32)
        if float(field_distance(with_holes, at)) > (1.0 + s["detour"]) * float(field_distance(free, at)) + 1e-3:
            return True
    return False


def _field(values: np.ndarray, lo: np.ndarray, side: float, rise_gain: float = 0.0, rise_slack: float = 0.0) -> GoalField:
    """An active field of grid values [n, n] over the square of side ``side`` from ``lo``."""
    f = np.float32
    return GoalField(values, np.asarray(lo, f), f(side / (values.shape[0] - 1)), f(1.0), f(rise_gain), f(rise_slack))


@struct.dataclass
class GoalField:
    """Path distance [N, N] m to one goal on a grid (index [i, j] = (x0 + i h, y0 + j h)); active 0/1."""

    values: Any
    origin: Any  # [2]
    cell: Any  # []
    active: Any  # []
    rise_gain: Any = np.float32(0.0)  # [] see DEFAULT_GOAL_DISTANCE
    rise_slack: Any = np.float32(0.0)  # [] m


def inactive_field(cells: int = 2) -> GoalField:
    """No path distance (the straight line): zeros on a grid of the active field's shape, so that scenes
    with and without the path distance share one compiled planner."""
    f = np.float32
    return GoalField(np.zeros((cells, cells), f), np.zeros(2, f), f(1.0), f(0.0))


_MOVES = [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]


def path_distance(goal, circles, rects, lo: np.ndarray, cell: float, n: int, inflate: float,
                  blocked_cost: float, holes: tuple | None = None) -> np.ndarray:
    """Dijkstra from the goal's grid cell over a 16-connected n x n lattice -> [n, n] m.

    ``holes`` = (circles, rectangles, step_over, straddle, hole_inflate): step obstacles that cost
    ``blocked_cost`` only along the lattice moves in which they cannot be crossed (see ``_hole_blocks``)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    xs, ys = lo[0] + cell * np.arange(n), lo[1] + cell * np.arange(n)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)
    blocked = np.asarray(inside(grid, make_obstacles(circles, rects), margin=inflate))
    cost = np.where(blocked, float(blocked_cost), 1.0)
    hole_masks: list[tuple[Any, Any]] = []  # (inside mask, rectangle or None for a circle)
    if holes is not None:
        h_circles, h_rects, step_over, straddle, h_inflate = holes
        for c in h_circles:
            hole_masks.append((np.asarray(inside(grid, make_obstacles([c], []), margin=h_inflate)), None))
        for r in h_rects:
            hole_masks.append((np.asarray(inside(grid, make_obstacles([], [r]), margin=h_inflate)), r))
    idx = np.arange(n * n).reshape(n, n)
    rows, cols, w = [], [], []
    for di, dj in _MOVES:
        move_blocked = blocked
        for mask, r in hole_masks:
            if r is None or _hole_blocks(r[1], r[2], float(np.arctan2(dj, di)), step_over, straddle):
                move_blocked = move_blocked | mask
        flat = np.where(move_blocked, float(blocked_cost), 1.0).ravel()
        i0, i1, j0, j1 = max(0, -di), n - max(0, di), max(0, -dj), n - max(0, dj)
        a = idx[i0:i1, j0:j1].ravel()
        b = idx[i0 + di:i1 + di, j0 + dj:j1 + dj].ravel()
        rows.append(a)
        cols.append(b)
        w.append(0.5 * (flat[a] + flat[b]) * cell * float(np.hypot(di, dj)))
    # a virtual source node (index n*n) joined to the 4 grid nodes around the goal by straight lines
    g = (np.asarray(goal, float) - lo) / cell
    g0 = np.clip(np.floor(g).astype(int), 0, n - 2)
    for di in (0, 1):
        for dj in (0, 1):
            node = g0 + (di, dj)
            rows.append(np.array([n * n]))
            cols.append(np.array([idx[node[0], node[1]]]))
            w.append(np.array([cell * float(np.hypot(*(node - g))) * cost[node[0], node[1]] + 1e-9]))
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    N = n * n + 1
    graph = coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(N, N))
    dist = dijkstra(graph.tocsr(), indices=n * n)
    return dist[:-1].reshape(n, n).astype(np.float32)


def grid_bounds(points, circles, rects, margin: float) -> tuple[np.ndarray, float]:
    """Lower corner and side length of the square grid covering points and obstacles (+ margin)."""
    pts = [np.asarray(p, float) for p in points]
    for (cx, cy), r in circles:
        pts += [np.array([cx - r, cy - r]), np.array([cx + r, cy + r])]
    for (cx, cy), (sx, sy), _ in rects:
        h = 0.5 * float(np.hypot(sx, sy))
        pts += [np.array([cx - h, cy - h]), np.array([cx + h, cy + h])]
    P = np.stack(pts)
    lo, hi = P.min(0) - margin, P.max(0) + margin
    side = float(np.max(hi - lo))
    return lo, side


@functools.lru_cache(maxsize=64)
def _cached(goal, circles, rects, lo, side, n, inflate, blocked_cost, holes=None) -> np.ndarray:
    return path_distance(goal, circles, rects, np.asarray(lo), side / (n - 1), n, inflate, blocked_cost, holes)


def goal_field(goal, scenario: Any, settings: dict) -> GoalField:
    """The field for ``goal`` in a scenario's obstacles; the grid covers the scenario's start, all its
    goals and obstacles, so every goal of an MPC sequence gets the same grid (cached per goal)."""
    n = int(settings["cells"])
    if goal is None or not uses_geodesic(settings, scenario):
        return inactive_field(n)
    circles, rects = tuple(scenario.circles), tuple(scenario.rectangles)
    hc, hr = _blocking_holes(scenario, settings)
    holes = (hc, hr, float(settings["step_over"]), float(settings["straddle"]), float(settings["hole_inflate"]))
    points = [scenario.start_xy, goal, *scenario.goal_sequence, *(g for g in (scenario.goal_mid,) if g is not None)]
    lo, side = grid_bounds(points, circles + hc, rects + hr, float(settings["margin"]))
    values = _cached(tuple(map(float, goal)), circles, rects, tuple(map(float, lo)), side, n,
                     float(settings["inflate"]), float(settings["blocked_cost"]), holes if (hc or hr) else None)
    return _field(values, lo, side, float(settings.get("rise_gain", 0.0)), float(settings.get("rise_slack", 0.0)))


def field_distance(field: GoalField, xy: Any) -> Any:
    """Bilinear lookup of the path distance at xy [..., 2] (jnp); off the grid: nearest edge + line."""
    n = field.values.shape[0]
    u = (xy - field.origin) / field.cell
    uc = jnp.clip(u, 0.0, n - 1.0)
    outside = jnp.sqrt(jnp.sum(((u - uc) * field.cell) ** 2, -1) + 1e-12) - 1e-6
    i0 = jnp.clip(jnp.floor(uc).astype(jnp.int32), 0, n - 2)
    t = uc - i0
    v = field.values
    a = v[i0[..., 0], i0[..., 1]]
    b = v[i0[..., 0] + 1, i0[..., 1]]
    c = v[i0[..., 0], i0[..., 1] + 1]
    d = v[i0[..., 0] + 1, i0[..., 1] + 1]
    tx, ty = t[..., 0], t[..., 1]
    inner = (1 - tx) * (1 - ty) * a + tx * (1 - ty) * b + (1 - tx) * ty * c + tx * ty * d
    return inner + outside
