"""Planar obstacles as fixed-size padded arrays, their potential functions (thesis 3.4.3, Eqs. 37-41)
and exact inside tests (for violation counts). Pure JAX (works on numpy input too, via jnp).

An :class:`Obstacles` set holds circles (centre [C, 2] m, radius [C] m) and rectangles (centre [R, 2]
m, size [R, 2] m along the rectangle's own x/y axes, yaw [R] rad), each with a mask (1 real, 0 padding).
Padding entries sit far away with unit size, so they are finite and contribute exactly 0.

Moving obstacles: each shape also has a velocity (m/s, [C, 2] / [R, 2]; 0 for static shapes and padding),
and its centre at time t is centre + velocity * t (:func:`at_times`: the set at the times of a plan's
steps, centres [T, 1, C, 2] that broadcast against points [T, P, 2] in every function below). A static
set is the same at every time, so scenes with and without motion share one compiled planner.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
from flax import struct

PAD_CENTER = 1.0e4


@struct.dataclass
class Obstacles:
    circle_center: Any  # [C, 2]
    circle_radius: Any  # [C]
    circle_mask: Any  # [C]
    rect_center: Any  # [R, 2]
    rect_size: Any  # [R, 2]
    rect_yaw: Any  # [R]
    rect_mask: Any  # [R]
    circle_velocity: Any  # [C, 2] m/s
    rect_velocity: Any  # [R, 2] m/s

    @property
    def capacity(self) -> tuple[int, int]:
        return int(self.circle_radius.shape[0]), int(self.rect_yaw.shape[0])


#: the plan config's default ``capacity``: least padded sizes of the obstacle arrays (see stages.plan.stage)
DEFAULT_CAPACITY: dict[str, int] = {"circles": 8, "rectangles": 8, "step_circles": 8, "step_rectangles": 16}


def capacity_for(n: int, minimum: int = 0) -> int:
    """Padded size for n obstacles: 0 for none, else the next power of two >= max(n, minimum)."""
    n = max(int(n), int(minimum))
    return 0 if n == 0 else 1 << (n - 1).bit_length()


def make_obstacles(circles: Sequence[tuple[Sequence[float], float]] = (),
                   rects: Sequence[tuple[Sequence[float], Sequence[float], float]] = (),
                   capacity: tuple[int, int] | None = None, *, circle_velocity: Sequence | None = None,
                   rect_velocity: Sequence | None = None) -> Obstacles:
    """circles: [(centre xy, radius)], rects: [(centre xy, size xy, yaw)] -> padded float32 arrays.
    ``circle_velocity`` / ``rect_velocity``: (vx, vy) m/s per shape (default 0: static); the centres are
    those at t = 0."""
    C, R = capacity if capacity is not None else (capacity_for(len(circles)), capacity_for(len(rects)))
    if len(circles) > C or len(rects) > R:
        raise ValueError(f"{len(circles)} circles / {len(rects)} rectangles exceed the capacity {C} / {R}")
    cc = np.full((C, 2), PAD_CENTER, np.float32)
    cr = np.ones(C, np.float32)
    cm = np.zeros(C, np.float32)
    for i, (c, r) in enumerate(circles):
        cc[i], cr[i], cm[i] = c, r, 1.0
    rc = np.full((R, 2), PAD_CENTER, np.float32)
    rs = np.ones((R, 2), np.float32)
    ry = np.zeros(R, np.float32)
    rm = np.zeros(R, np.float32)
    for i, (c, s, y) in enumerate(rects):
        rc[i], rs[i], ry[i], rm[i] = c, s, y, 1.0
    cv, rv = np.zeros((C, 2), np.float32), np.zeros((R, 2), np.float32)
    for v, given in ((cv, circle_velocity), (rv, rect_velocity)):
        if given is not None and len(given):
            v[:len(given)] = np.asarray(given, np.float32).reshape(-1, 2)
    return Obstacles(cc, cr, cm, rc, rs, ry, rm, cv, rv)


def at_times(obs: Obstacles, t: Any) -> Obstacles:
    """The set at times t [T] (s): centres [T, 1, C, 2] / [T, 1, R, 2] = centre + velocity * t, for points
    [T, P, 2] (point p of row k is compared with the shapes where they are at t[k])."""
    t = jnp.asarray(t)[:, None, None, None]
    return obs.replace(circle_center=obs.circle_center + t * obs.circle_velocity,
                       rect_center=obs.rect_center + t * obs.rect_velocity)


def smoothstep(a: Any) -> Any:
    """Eq. 37: 0 for a <= 0, 1 for a >= 1, 3a^2 - 2a^3 between."""
    a = jnp.clip(a, 0.0, 1.0)
    return a * a * (3.0 - 2.0 * a)


def circle_potential(p: Any, obs: Obstacles, tol: Any) -> Any:
    """Eq. 38 summed over circles: p [..., 2] -> [...]."""
    d2 = jnp.sum((p[..., None, :] - obs.circle_center) ** 2, -1)
    f = smoothstep(1.0 - d2 / (obs.circle_radius + tol) ** 2)
    return jnp.sum(f * obs.circle_mask, -1)


def _local(p: Any, obs: Obstacles) -> Any:
    """Points in each rectangle's frame: p [..., 2] -> [..., R, 2] (R_z(yaw)^T (p - centre)); elementwise
    (a batched 2 x 2 matmul is slow on XLA's CPU backend, and more so under vmap and its gradient)."""
    d = p[..., None, :] - obs.rect_center
    c, s = jnp.cos(obs.rect_yaw), jnp.sin(obs.rect_yaw)
    return jnp.stack([c * d[..., 0] + s * d[..., 1], c * d[..., 1] - s * d[..., 0]], -1)


def rect_potential(p: Any, obs: Obstacles, tol: Any, expos: Sequence[int], weights: Sequence[float]) -> Any:
    """Eq. 39 summed over rectangles (multi-ellipsoid with stretch): p [..., 2] -> [...].

    expos are even integers (static); weights are normalised to sum 1.
    """
    local = _local(p, obs)
    size = obs.rect_size
    stretch = 2.0 * tol * (0.25 + 0.5 * size / jnp.sum(size, -1, keepdims=True))
    a2 = (2.0 * local / (size + stretch)) ** 2  # [..., R, 2]
    wsum = float(sum(weights))
    ells = 0.0
    for e, w in zip(expos, weights, strict=True):
        if int(e) != e or int(e) % 2:
            raise ValueError(f"ellipsoid exponents must be even integers, got {e}")
        ells = ells + (w / wsum) * jnp.sum(a2 ** (int(e) // 2), -1)
    return jnp.sum(smoothstep(1.0 - ells) * obs.rect_mask, -1)


def potential(p: Any, obs: Obstacles, circle_tol: Any, rect_tol: Any, expos: Sequence[int],
              weights: Sequence[float]) -> Any:
    """Sum of all obstacle potentials at p [..., 2] -> [...]."""
    return circle_potential(p, obs, circle_tol) + rect_potential(p, obs, rect_tol, expos, weights)


def signed_distances(p: Any, obs: Obstacles) -> Any:
    """Exact signed distance (m) from p [..., 2] to every shape's boundary -> [..., C + R]: > 0 outside,
    < 0 inside (circles first, then rectangles); padding entries are about 1e4 m away."""
    dc = jnp.sqrt(jnp.sum((p[..., None, :] - obs.circle_center) ** 2, -1) + 1e-12) - obs.circle_radius
    q = jnp.abs(_local(p, obs)) - 0.5 * obs.rect_size  # [..., R, 2]
    out = jnp.sqrt(jnp.sum(jnp.maximum(q, 0.0) ** 2, -1) + 1e-12)
    dr = jnp.where(jnp.max(q, -1) > 0.0, out, jnp.max(q, -1))
    return jnp.concatenate([dc, dr], -1)


def margin_penalty(p: Any, obs: Obstacles, margin: Any) -> Any:
    """Sum over real shapes of ((margin - signed distance)+ / margin)^2 at p [..., 2] -> [...]: 0 from
    ``margin`` (m) away, 1 on the boundary, growing with the depth inside (a slope everywhere inside,
    unlike the bounded potentials above, so a point deep in a hole is still pushed out)."""
    mask = jnp.concatenate([obs.circle_mask, obs.rect_mask], -1)
    m = jnp.maximum(margin, 1e-6)
    return jnp.sum(mask * (jnp.maximum(m - signed_distances(p, obs), 0.0) / m) ** 2, -1)


def inside(p: Any, obs: Obstacles, margin: float = 0.0) -> Any:
    """Exact geometry (no tolerance unless ``margin`` grows every shape by it, m): is p [..., 2] inside
    any real obstacle? -> bool [...]."""
    d2 = jnp.sum((p[..., None, :] - obs.circle_center) ** 2, -1)
    in_c = (d2 < (obs.circle_radius + margin) ** 2) & (obs.circle_mask > 0)
    local = _local(p, obs)
    in_r = jnp.all(jnp.abs(local) < 0.5 * obs.rect_size + margin, -1) & (obs.rect_mask > 0)
    return jnp.any(in_c, -1) | jnp.any(in_r, -1)
