"""Planar geometry shared by the layers: distances to circles and rotated rectangles (the scenario's goal
sampling in :mod:`stages.plan.scenario` keeps goals clear of obstacles with them), and for the generated
scenes of :mod:`stages.eval.families` hole gaps and the free-corridor test (is there a path of a disc of
radius r from the start through every goal?).

Shapes use the scenario tuples of :class:`stages.plan.scenario.Scenario`: circles ``((x, y), r)``,
rectangles ``((x, y), (sx, sy), yaw)`` (full side lengths, m; yaw rad). Everything is numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import ndimage

#: Grid cell of the corridor test (m). A path through cell centres keeps at least the tested clearance
#: minus CELL / sqrt(2) between centres, so the test adds that much to the clearance it asks for.
CELL = 0.04


def circle_distance(xy: np.ndarray, center: Sequence[float], radius: float) -> np.ndarray:
    """Signed distance (m, negative inside) of points xy [..., 2] to a circle's edge."""
    return np.linalg.norm(np.asarray(xy, float) - np.asarray(center, float), axis=-1) - float(radius)


def rect_distance(xy: np.ndarray, center: Sequence[float], size: Sequence[float], yaw: float) -> np.ndarray:
    """Signed distance (m, negative inside) of points xy [..., 2] to a rotated rectangle's edge."""
    d = np.asarray(xy, float) - np.asarray(center, float)
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)
    q = np.abs(local) - np.asarray(size, float) / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    return outside + np.minimum(np.max(q, axis=-1), 0.0)


def shapes_distance(xy: np.ndarray, circles: Sequence = (), rects: Sequence = ()) -> np.ndarray:
    """Distance of points xy [..., 2] to the nearest of the shapes (inf without shapes)."""
    xy = np.asarray(xy, float)
    out = np.full(xy.shape[:-1], np.inf)
    for c, r in circles:
        out = np.minimum(out, circle_distance(xy, c, r))
    for c, s, yaw in rects:
        out = np.minimum(out, rect_distance(xy, c, s, yaw))
    return out


def _distance(kind: str, g: tuple, xy: np.ndarray) -> np.ndarray:
    return circle_distance(xy, *g) if kind == "circle" else rect_distance(xy, *g)


def rect_corners(center: Sequence[float], size: Sequence[float], yaw: float) -> np.ndarray:
    """The 4 corners [4, 2] of a rotated rectangle."""
    c, s = np.cos(yaw), np.sin(yaw)
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * np.asarray(size, float) / 2
    return np.asarray(center, float) + half @ np.array([[c, s], [-s, c]])


def _rects_overlap(a: tuple, b: tuple) -> bool:
    """Separating-axis test of two rotated rectangles."""
    ca, cb = rect_corners(*a), rect_corners(*b)
    for yaw in (a[2], b[2]):
        for axis in (np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])):
            pa, pb = ca @ axis, cb @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def shape_gap(a: tuple, b: tuple) -> float:
    """Edge-to-edge distance (m) of two shapes, 0 if they touch or overlap. A shape is ``("circle", (c, r))``
    or ``("rect", (c, size, yaw))``."""
    (ka, ga), (kb, gb) = a, b
    if ka == "circle" and kb == "circle":
        return max(0.0, float(np.linalg.norm(np.subtract(ga[0], gb[0]))) - ga[1] - gb[1])
    if ka == "circle" or kb == "circle":
        (c, r), rect = (ga, gb) if ka == "circle" else (gb, ga)
        return max(0.0, float(rect_distance(np.asarray(c, float), *rect)) - r)
    if _rects_overlap(ga, gb):
        return 0.0
    # disjoint convex polygons: the closest pair of points includes a corner of one of them
    da = rect_distance(rect_corners(*ga), *gb).min()
    db = rect_distance(rect_corners(*gb), *ga).min()
    return max(0.0, float(min(da, db)))


def apart(a: tuple, b: tuple, gap: float) -> bool:
    """shape_gap(a, b) >= gap, answered from the bounding circles where they are far enough apart."""
    if math.dist(a[1][0], b[1][0]) - bound_radius(a) - bound_radius(b) >= gap:
        return True
    return shape_gap(a, b) >= gap


def bound_radius(shape: tuple) -> float:
    """Radius of the shape's bounding circle about its centre (m)."""
    kind, g = shape
    return float(g[1]) if kind == "circle" else 0.5 * math.hypot(*g[1])


def tagged(circles: Sequence = (), rects: Sequence = ()) -> list[tuple]:
    """Scenario shape tuples -> [("circle", ...), ("rect", ...)] for :func:`shape_gap`."""
    return [("circle", c) for c in circles] + [("rect", r) for r in rects]


def min_width(shape: tuple) -> float:
    """The narrow side of a shape (m): a circle's diameter, a rectangle's smaller side."""
    kind, g = shape
    return 2.0 * g[1] if kind == "circle" else float(min(g[1]))


def corridor_connected(points: Sequence[Sequence[float]], clearance: float, circles: Sequence = (),
                       rects: Sequence = (), margin: float = 1.5, extra: Sequence[tuple[tuple, float]] = ()) -> bool:
    """Whether a disc of radius ``clearance`` (m) fits at every point and can move between all of them
    without touching a shape, staying within ``margin`` (m) of the points' bounding box: a free corridor
    at least 2 * clearance wide joins them there. ``extra`` adds tagged shapes (see :func:`tagged`) with
    their own clearance: [(shape, clearance m)].

    Tested on a CELL grid, 8-connected, asking every cell on the path for its clearance + CELL / sqrt(2)
    (so the continuous path between cell centres keeps the clearance).
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    blockers = [(s, clearance) for s in tagged(circles, rects)] + list(extra)
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    n = np.ceil((hi - lo) / CELL).astype(int) + 1
    gx, gy = lo[0] + CELL * np.arange(n[0]), lo[1] + CELL * np.arange(n[1])
    free = np.ones(n, bool)
    for (kind, g), c in blockers:
        if _distance(kind, g, pts).min() < c:
            return False
        reach = (g[1] if kind == "circle" else 0.5 * math.hypot(*g[1])) + c + CELL
        i0, j0 = np.maximum(np.floor((np.asarray(g[0]) - reach - lo) / CELL).astype(int), 0)
        i1, j1 = np.minimum(np.ceil((np.asarray(g[0]) + reach - lo) / CELL).astype(int) + 1, n)
        if i0 >= i1 or j0 >= j1:
            continue  # the shape is outside the grid
        win = np.stack(np.meshgrid(gx[i0:i1], gy[j0:j1], indexing="ij"), -1)
        free[i0:i1, j0:j1] &= _distance(kind, g, win) >= c + CELL / np.sqrt(2)
    labels, _ = ndimage.label(free, structure=np.ones((3, 3), int))
    idx = np.rint((pts - lo) / CELL).astype(int)
    lab = labels[idx[:, 0], idx[:, 1]]
    return bool(lab[0] != 0 and np.all(lab == lab[0]))
