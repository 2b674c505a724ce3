"""Moving obstacles: an obstacle's motion in the plane over time (numpy; shared by the layers).

A scenario obstacle (circle or rectangle, ``obstacles:`` section) may carry a ``motion`` (schema and
validation: :mod:`stages.plan.scenario`)::

    motion: {velocity: [vx, vy]}                       # constant velocity (m/s) from its centre at t = 0
    motion: {waypoints: [[t, x, y], ...], loop: false} # piecewise linear in time (s, m)

Waypoint motion holds still at the first waypoint before its time and at the last after its time; with
``loop: true`` it repeats with the period of the last waypoint's time (the path must be closed: the last
waypoint where the first is). The shape keeps its size and yaw; only its centre moves. Time is the
simulation's: t = 0 at the start of a run (control step k is t = k * 0.02 s).

Who uses it: the simulation moves a mocap body (:mod:`stages.execute.scene`); the planner sees every
obstacle as a centre and a constant velocity (:meth:`Motion.linearised` at the plan's start time:
exact for constant velocity, the current waypoint segment extended over the horizon for waypoints, as
a tracker's constant-velocity prediction would be); plots, videos and the replay page draw it where it
is (:func:`position`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

#: m/s: the fastest an obstacle may move (a running person is about 3 m/s; docs/limits.md)
MAX_SPEED = 3.0
#: waypoints of one obstacle's motion
MAX_WAYPOINTS = 1000


@dataclasses.dataclass(frozen=True)
class Motion:
    """``velocity`` (vx, vy) m/s, or ``waypoints`` ((t, x, y), ...) with ``loop``; see the module docstring."""

    velocity: tuple[float, float] | None = None
    waypoints: tuple[tuple[float, float, float], ...] = ()
    loop: bool = False

    @property
    def period(self) -> float | None:
        """The loop period (s): the last waypoint's time; None without a loop."""
        return float(self.waypoints[-1][0]) if self.loop and self.waypoints else None

    def _local_time(self, t: Any) -> np.ndarray:
        t = np.asarray(t, float)
        return np.mod(t, self.period) if self.period else t

    def position(self, center: Any, t: Any) -> np.ndarray:
        """The centre xy at time(s) t [...] -> [..., 2]; ``center``: the shape's centre at t = 0 (used by
        velocity motion; waypoint motion has its own positions)."""
        t = np.asarray(t, float)
        if self.velocity is not None:
            return np.asarray(center, float) + t[..., None] * np.asarray(self.velocity, float)
        w = np.asarray(self.waypoints, float)
        tau = self._local_time(t)
        return np.stack([np.interp(tau, w[:, 0], w[:, 1]), np.interp(tau, w[:, 0], w[:, 2])], -1)

    def velocity_at(self, t: float) -> np.ndarray:
        """The velocity [2] m/s at time t: the waypoint segment that starts at or before t (0 before the first
        waypoint and, without a loop, from the last on)."""
        if self.velocity is not None:
            return np.asarray(self.velocity, float)
        w = np.asarray(self.waypoints, float)
        tau = float(self._local_time(t))
        i = int(np.searchsorted(w[:, 0], tau, side="right")) - 1
        if i < 0 or i >= len(w) - 1:
            return np.zeros(2)
        return (w[i + 1, 1:] - w[i, 1:]) / (w[i + 1, 0] - w[i, 0])

    def linearised(self, center: Any, t0: float) -> tuple[np.ndarray, np.ndarray]:
        """(c, v): the constant-velocity motion c + v t that is where this one is at ``t0`` and moves with its
        velocity there (what the planner sees for a plan that starts at t0). Exact for velocity motion."""
        if self.velocity is not None:
            return np.asarray(center, float), np.asarray(self.velocity, float)
        v = self.velocity_at(t0)
        return self.position(center, t0) - v * float(t0), v

    def max_speed(self) -> float:
        """The largest speed of the motion (m/s)."""
        if self.velocity is not None:
            return float(math.hypot(*self.velocity))
        w = np.asarray(self.waypoints, float)
        return float(np.max(np.linalg.norm(np.diff(w[:, 1:], axis=0), axis=1) / np.diff(w[:, 0])))

    def raw(self) -> dict[str, Any]:
        """The scenario-schema form (``motion:`` mapping)."""
        if self.velocity is not None:
            return {"velocity": [float(v) for v in self.velocity]}
        return {"waypoints": [[float(v) for v in w] for w in self.waypoints], "loop": bool(self.loop)}

    @staticmethod
    def from_raw(d: dict[str, Any]) -> Motion:
        """The inverse of :meth:`raw` (no validation: scenario files go through stages.plan.scenario)."""
        if "velocity" in d:
            vx, vy = d["velocity"]
            return Motion(velocity=(float(vx), float(vy)))
        return Motion(waypoints=tuple((float(t), float(x), float(y)) for t, x, y in d["waypoints"]),
                      loop=bool(d.get("loop", False)))


def position(motion: Motion | None, center: Any, t: Any) -> np.ndarray:
    """Where a shape's centre is at time(s) t [...] -> [..., 2]: ``center`` for a static shape (no motion)."""
    if motion is None:
        return np.broadcast_to(np.asarray(center, float), np.shape(t) + (2,)).copy()
    return motion.position(center, t)
