"""Foothold adaptation (ours): move planned footholds away from the edges of step obstacles (holes).

The planner keeps the *planned* feet out of the holes, but often only 1-3 cm from an edge, and the
policy places a foot within about 2.3 cm (one standard deviation, sideways, measured at touchdown in
Crosswalk runs) of its reference: a foot planned next to a hole lands in it now and then. Legged-robot
controllers adapt footholds on terrain maps for this reason. Here, before a plan becomes the policy's
reference, each planned stance (a run of steps with planned contact) whose foothold is closer than
``clearance`` to a hole is moved, by at most ``max_shift``, to the nearest point with that clearance
(else to the point of largest clearance within reach). The swing before and after a moved stance is
blended linearly between the neighbouring shifts; a stance that begins before the plan becomes the
reference (the foot may be down already: at the start, or during an MPC optimisation delay) is never
moved. Footholds are not moved into obstacles. Scenes without step obstacles are
left untouched.

``clearance`` is the distance from the foot centre to the nearest hole edge (the contact metric counts
a foot centre inside a hole). Config (execute keys)::

    footholds:
      clearance: 0.05   # m; 0 switches the adaptation off
      max_shift: 0.03   # m; the largest move of one foothold

Measured (2-core CPU, Crosswalk MPC, delay 15, tuning seeds 0-3, with the replan fallback): success 2 of 4
and 0, 11, 2, 0 foot-in-hole steps with these settings, 1 of 4 and 1, 8, 0, 10 without. Larger moves
hurt: with clearance 0.07 / max_shift 0.06 (and stances in the delay window moved too) seed 0 went from 0
to 62 steps, because the policy tracks a foot target several cm off its usual stance width poorly
(sideways touchdown error 3.5 cm instead of 2.3 cm, one standard deviation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.execute.scene import Circle, Rect, rect_local

DEFAULTS = {"clearance": 0.05, "max_shift": 0.03}
_GRID = 0.005  # m: candidate spacing


def signed_distance(shape: Circle | Rect, xy: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points xy [..., 2] to the shape's boundary: > 0 outside, < 0 inside."""
    xy = np.asarray(xy, float)
    if isinstance(shape, Circle):
        return np.linalg.norm(xy - [shape.x, shape.y], axis=-1) - shape.radius
    q = np.abs(rect_local(shape, xy)) - np.array([shape.size_x, shape.size_y]) / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    return outside + np.minimum(np.max(q, axis=-1), 0.0)


def clearance_of(shapes: tuple, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from xy [..., 2] to the nearest shape (negative inside one); +inf without shapes."""
    out = np.full(np.shape(xy)[:-1], np.inf)
    for sh in shapes:
        out = np.minimum(out, signed_distance(sh, xy))
    return out


def _offsets(max_shift: float) -> np.ndarray:
    r = np.arange(-max_shift, max_shift + 1e-9, _GRID)
    g = np.stack(np.meshgrid(r, r, indexing="ij"), -1).reshape(-1, 2)
    g = g[np.linalg.norm(g, axis=-1) <= max_shift + 1e-9]
    return g[np.argsort(np.linalg.norm(g, axis=-1), kind="stable")]  # nearest first


def best_shift(holes: tuple, obstacles: tuple, p: np.ndarray, clearance: float, offsets: np.ndarray,
               foot_radius: float = 0.022) -> np.ndarray:
    """The shift [2] that moves foothold p [2] to clearance >= ``clearance`` from the holes with the
    smallest move (zero if p has it already), or, if none within reach does, to the largest clearance
    reachable; candidates inside an obstacle (grown by the foot radius) are never taken."""
    c0 = float(clearance_of(holes, p))
    if c0 >= clearance:
        return np.zeros(2)
    cand = p + offsets
    c = clearance_of(holes, cand)
    free = clearance_of(obstacles, cand) > foot_radius if obstacles else np.ones(len(cand), bool)
    ok = free & (c >= clearance)
    if ok.any():
        return offsets[int(np.argmax(ok))]  # offsets are sorted nearest first
    c = np.where(free, c, -np.inf)
    k = int(np.argmax(c))  # first maximum: the nearest of the best
    return offsets[k] if c[k] > c0 else np.zeros(2)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a 1-D bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0], strict=True))


def adapt(feet_pos: np.ndarray, contact: np.ndarray, holes: tuple, obstacles: tuple = (), *,
          clearance: float = DEFAULTS["clearance"], max_shift: float = DEFAULTS["max_shift"],
          fixed_until: int = 1) -> tuple[np.ndarray, dict[str, Any]]:
    """Planned feet [T, 4, 3] (world) and contact [T, 4] (probability or 0/1) -> (adapted feet [T, 4, 3],
    stats {"moved": stances moved, "stances": stances near holes, "max_shift_m"}). A stance that begins
    before step ``fixed_until`` keeps its place: the foot may be down already (at the plan's start, or,
    in MPC, during the optimisation delay, when the robot still followed the previous reference)."""
    feet = np.array(feet_pos, float, copy=True)
    stats = {"moved": 0, "stances": 0, "max_shift_m": 0.0}
    if not holes or clearance <= 0 or max_shift <= 0 or feet.shape[0] == 0:
        return feet, stats
    T = feet.shape[0]
    offsets = _offsets(float(max_shift))
    for f in range(feet.shape[1]):
        runs = _runs(np.asarray(contact)[:, f] > 0.5)
        if not runs:
            continue
        shifts = []
        for a, b in runs:
            p = np.median(feet[a:b, f, :2], axis=0)
            fixed = a < fixed_until
            d = np.zeros(2) if fixed else best_shift(holes, obstacles, p, float(clearance), offsets)
            if float(clearance_of(holes, p)) < clearance + max_shift:
                stats["stances"] += 1
            if np.any(d != 0):
                stats["moved"] += 1
                stats["max_shift_m"] = max(stats["max_shift_m"], float(np.linalg.norm(d)))
            shifts.append(d)
        if not any(np.any(d != 0) for d in shifts):
            continue
        # per-step shift: constant over a stance, linear over the swing between two stances; before the
        # first stance from 0 at step 0 (the foot is in the air there and starts where it is), after the
        # last one constant
        knots_t, knots_d = [], []
        if runs[0][0] > 0:
            knots_t.append(0)
            knots_d.append(np.zeros(2))
        for (a, b), d in zip(runs, shifts, strict=True):
            knots_t += [a, b - 1]
            knots_d += [d, d]
        t = np.arange(T)
        kt = np.asarray(knots_t, float)
        kd = np.asarray(knots_d)
        feet[:, f, 0] += np.interp(t, kt, kd[:, 0])
        feet[:, f, 1] += np.interp(t, kt, kd[:, 1])
    return feet, stats
