"""Plots of an executed run: a top view (thesis Fig. 30) and tracking errors around replans (Fig. 32)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stages.artifact import atomic_path
from stages.execute.scene import Circle, Rect, SceneSpec, at_time, centre_at
from stages.robot.constants import CONTROL_DT


def _draw_shape(ax, shape: Circle | Rect, **kw) -> None:
    from matplotlib.patches import Circle as MCircle
    from matplotlib.patches import Rectangle

    if isinstance(shape, Circle):
        ax.add_patch(MCircle((shape.x, shape.y), shape.radius, **kw))
    else:
        c, s = np.cos(shape.yaw), np.sin(shape.yaw)
        corner = np.array([shape.x, shape.y]) - np.array([[c, -s], [s, c]]) @ np.array([shape.size_x, shape.size_y]) / 2
        ax.add_patch(Rectangle(corner, shape.size_x, shape.size_y, angle=np.degrees(shape.yaw), **kw))


#: snapshots of a moving obstacle in the top view (besides the one at the closest approach)
MOVING_SNAPSHOTS = 5


#: m around the base path and the goals within which a moving obstacle's path is drawn
MOVING_MARGIN = 1.5


def _draw_moving(ax, scene: SceneSpec, executed_xy: np.ndarray, t: np.ndarray) -> None:
    from stages.execute.metrics import base_obstacle_distance

    pts = np.concatenate([executed_xy, np.asarray(scene.goals, float).reshape(-1, 2)])
    lo, hi = pts.min(0) - MOVING_MARGIN, pts.max(0) + MOVING_MARGIN
    for n, i in enumerate(scene.moving):
        ob = scene.obstacles[i]
        track = centre_at(ob, t)
        near = np.nonzero(np.all((track >= lo) & (track <= hi), axis=1))[0]  # while it is in the picture
        if len(near):
            seg = track[near[0]:near[-1] + 1]
            ax.plot(seg[:, 0], seg[:, 1], ":", color="#b5533c", lw=1.0, label="moving obstacle path" if n == 0 else None)
        times = np.linspace(t[near[0]], t[near[-1]], MOVING_SNAPSHOTS) if len(near) else []
        for k, tk in enumerate(times):
            shape = at_time(ob, tk)
            _draw_shape(ax, shape, color="#b5533c", alpha=0.12 + 0.28 * k / max(MOVING_SNAPSHOTS - 1, 1), lw=0)
            ax.annotate(f"{tk:.{0 if t[-1] >= 10 else 1}f}s", (shape.x, shape.y), fontsize=6, ha="center", va="center",
                        color="0.25")
        d = base_obstacle_distance(SceneSpec(obstacles=(ob,)), executed_xy, t)
        k = int(np.argmin(d))
        _draw_shape(ax, at_time(ob, t[k]), facecolor="#b5533c", edgecolor="k", alpha=0.85, lw=0.8)
        ax.plot(*executed_xy[k], "x", color="k", ms=7,
                label="closest approach (time, base distance)" if n == 0 else None)
        closest = at_time(ob, t[k])
        ax.annotate(f"{t[k]:.1f}s\n{d[k]:.2f} m", (closest.x, closest.y), fontsize=6, ha="center", va="center",
                    color="white", weight="bold")


def _save(fig, out: str | Path, force: bool) -> Path:
    out = Path(out)
    with atomic_path(out, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=130, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out


def top_view(
    out: str | Path,
    scene: SceneSpec,
    executed_xy: np.ndarray,
    reference_xy: np.ndarray,
    *,
    replan_steps: np.ndarray | None = None,
    feet_contacts_xy: np.ndarray | None = None,
    time_s: np.ndarray | None = None,
    title: str = "",
    force: bool = False,
) -> Path:
    """executed_xy/reference_xy: [T, 2] base paths; replan_steps: step indices of replans;
    feet_contacts_xy: [N, 2] executed foot positions while in contact (drawn as dots); time_s: [T] the
    steps' times (default 0.02 s apart). A moving obstacle is drawn where it was at a few times (faded,
    labelled with the time), its centre's path dotted, and solid where it came closest to the base, with
    the base's position at that time marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6))
    for ob in scene.static_obstacles:
        _draw_shape(ax, ob, color="#b5533c", alpha=0.8)
    if scene.moving:
        t = np.arange(len(executed_xy)) * CONTROL_DT if time_s is None else np.asarray(time_s, float)
        _draw_moving(ax, scene, np.asarray(executed_xy, float), t)
    for ob in scene.step_obstacles:
        _draw_shape(ax, ob, color="#d62728", alpha=0.35, hatch="//")
    for i, (gx, gy) in enumerate(scene.goals):
        ax.plot(gx, gy, marker="*", ms=16, color="tab:green", mec="k")
        ax.annotate(str(i), (gx, gy), textcoords="offset points", xytext=(7, 7), fontsize=11, weight="bold")
    if feet_contacts_xy is not None and len(feet_contacts_xy):
        ax.scatter(feet_contacts_xy[:, 0], feet_contacts_xy[:, 1], s=2, color="0.5", alpha=0.4, label="foot contacts")
    ax.plot(reference_xy[:, 0], reference_xy[:, 1], "--", color="tab:blue", lw=1.5, label="reference base")
    ax.plot(executed_xy[:, 0], executed_xy[:, 1], "-", color="tab:orange", lw=1.5, label="executed base")
    if replan_steps is not None and len(replan_steps):
        idx = np.clip(np.asarray(replan_steps, int), 0, len(executed_xy) - 1)
        ax.scatter(executed_xy[idx, 0], executed_xy[idx, 1], s=14, color="k", zorder=5, label="replans")
    ax.plot(*executed_xy[0], "o", color="k", ms=7, label="start")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    return _save(fig, out, force)


def tracking_errors(
    out: str | Path,
    time_s: np.ndarray,
    errors: dict[str, np.ndarray],
    *,
    replan_times: np.ndarray | None = None,
    window_s: float | None = None,
    title: str = "",
    force: bool = False,
) -> Path:
    """One panel per error series (e.g. base xy m, base angle rad, feet m) over time, with replans marked.
    With ``window_s`` also a panel of the mean error in a window around replans (the jump after switching)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(errors) + (1 if window_s and replan_times is not None and len(replan_times) else 0)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.2 * n), sharex=False)
    axes = np.atleast_1d(axes)
    for ax, (name, series) in zip(axes, errors.items(), strict=False):
        ax.plot(time_s, series, lw=1)
        if replan_times is not None:
            for rt in replan_times:
                ax.axvline(rt, color="k", alpha=0.15, lw=0.8)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[len(errors) - 1].set_xlabel("time [s]")
    if n > len(errors):
        ax = axes[-1]
        dt = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 0.02
        w = int(round(window_s / dt))
        lags = np.arange(-w, w + 1)
        name, series = next(iter(errors.items()))
        rows = []
        for rt in replan_times:
            k = int(round(rt / dt))
            if k - w >= 0 and k + w < len(series):
                rows.append(series[k - w : k + w + 1])
        if rows:
            ax.plot(lags * dt, np.mean(rows, 0), color="tab:red")
            ax.axvline(0, color="k", alpha=0.3)
        ax.set_xlabel("time relative to a replan [s]")
        ax.set_ylabel(f"mean {name}")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, out, force)
