"""Plan plots: the top view of one plan (like thesis Fig. 20) and evaluation summaries (like Fig. 19).

matplotlib with the Agg backend (headless); every function writes one PNG atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages.artifact import atomic_path
from stages.robot.constants import CONTROL_DT

FOOT_COLORS = ("tab:red", "tab:orange", "tab:purple", "tab:brown")  # FL FR RL RR
FEET = ("FL", "FR", "RL", "RR")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path, force: bool) -> Path:
    with atomic_path(path, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return Path(path)


def draw_obstacles(ax: Any, scenario: Any, horizon_s: float = 0.0, within: Any = None) -> None:
    """Obstacles and holes. A moving obstacle is drawn where it is at t = 0 (an open-loop plan's start), and
    with ``horizon_s`` > 0 its centre's path over [0, horizon_s] dotted, faded where the path ends;
    ``within`` ((x0, y0), (x1, y1)): only the part of the path in that box (and the t = 0 shape only if
    it lies there), so that an obstacle coming from afar does not zoom the axes out."""
    from matplotlib.patches import Circle, Rectangle
    from matplotlib.transforms import Affine2D

    def rect(c, s, yaw, **kw):
        r = Rectangle((c[0] - s[0] / 2, c[1] - s[1] / 2), s[0], s[1], **kw)
        r.set_transform(Affine2D().rotate_around(c[0], c[1], yaw) + ax.transData)
        ax.add_patch(r)

    def inside(xy):
        return np.all((xy >= within[0]) & (xy <= within[1]), -1) if within is not None else np.ones(len(xy), bool)

    def shape(c, m, draw):
        if m is None or inside(np.asarray([c], float))[0]:
            draw(c, alpha=0.8)
        if m is not None and horizon_s > 0:
            track = m.position(c, np.linspace(0.0, horizon_s, 60))
            track = track[inside(track)]
            if len(track):
                ax.plot(track[:, 0], track[:, 1], ":", color="0.4", lw=1.0, zorder=1)
                draw(track[-1], alpha=0.25)

    cm, rm = getattr(scenario, "motions", ((None,) * len(scenario.circles), (None,) * len(scenario.rectangles)))
    for (c, r), m in zip(scenario.circles, cm, strict=True):
        shape(c, m, lambda xy, alpha, r=r: ax.add_patch(Circle(xy, r, color="0.55", alpha=alpha, zorder=1)))
    for (c, s, yaw), m in zip(scenario.rectangles, rm, strict=True):
        shape(c, m, lambda xy, alpha, s=s, yaw=yaw: rect(xy, s, yaw, color="0.55", alpha=alpha, zorder=1))
    for c, r in scenario.step_circles:
        ax.add_patch(Circle(c, r, color="tab:blue", alpha=0.35, zorder=1))
    for c, s, yaw in scenario.step_rectangles:
        rect(c, s, yaw, color="tab:blue", alpha=0.35, zorder=1)


def draw_goals(ax: Any, scenario: Any, start_xy: Any) -> None:
    ax.plot(*start_xy, marker="o", ms=11, mfc="white", mec="black", mew=1.5, zorder=6, ls="none", label="start")
    goals = []
    if scenario.goal_mid is not None:
        goals.append(("mid goal", scenario.goal_mid, "s"))
    if scenario.active_end_goal is not None:
        goals.append(("end goal", scenario.active_end_goal, "*"))
    for i, g in enumerate(scenario.goal_sequence):
        if scenario.goal_end is None and i == 0:
            continue
        ax.plot(*g, marker="*", ms=10, color="tab:green", alpha=0.4, zorder=5, ls="none")
        ax.annotate(str(i), g, textcoords="offset points", xytext=(4, 4), fontsize=8, color="tab:green")
    for label, g, m in goals:
        ax.plot(*g, marker=m, ms=13, color="tab:green", mec="black", zorder=6, ls="none", label=label)


def draw_plan(ax: Any, base_pos: Any, base_rpy: Any, feet_pos: Any, contact: Any, *, feet: bool = True,
              arrows: bool = True, color: Any = "black", lw: float = 2.0, alpha: float = 1.0,
              label: str | None = None, feet_color: Any = None, arrow_every: int = 12,
              arrow_color: Any = "tab:blue") -> None:
    """Base path (with heading arrows every 0.25 s), feet paths and contact dots of one plan.

    feet_color: one colour for all four feet paths (default: a colour per foot, FL FR RL RR)."""
    xy = np.asarray(base_pos)[:, :2]
    if feet:
        fp, c = np.asarray(feet_pos), np.asarray(contact)
        for k in range(4):
            ax.plot(fp[:, k, 0], fp[:, k, 1], color=feet_color or FOOT_COLORS[k], lw=0.8 if feet_color is None else 0.5,
                    alpha=(0.8 if feet_color is None else 0.35) * alpha, zorder=3,
                    label=f"{FEET[k]} foot" if label and feet_color is None else None)
            on = c[:, k] > 0.5
            ax.scatter(fp[on, k, 0], fp[on, k, 1], s=5, color="0.35" if feet_color is None else feet_color,
                       alpha=0.6 * alpha, zorder=3, lw=0)
    ax.plot(xy[:, 0], xy[:, 1], color=color, lw=lw, alpha=alpha, zorder=4, label=label,
            path_effects=_outline() if lw >= 1.5 else None)
    if arrows:
        yaw = np.asarray(base_rpy)[:, 2]
        idx = np.arange(0, len(xy), arrow_every)
        ax.quiver(xy[idx, 0], xy[idx, 1], np.cos(yaw[idx]), np.sin(yaw[idx]), color=arrow_color, scale=28,
                  width=0.0035, zorder=5, alpha=alpha)


def _outline():
    import matplotlib.patheffects as pe

    return [pe.Stroke(linewidth=3.5, foreground="white"), pe.Normal()]


def _frame(ax: Any, title: str) -> None:
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)


def plot_plan(path: str | Path, scenario: Any, best: Any, samples: Any, components: Any, component_weights: Any,
              start_xy: Any, *, title: str = "", force: bool = False) -> Path:
    """Top view (Fig. 20): left the best plan with 5 mixture samples, right the best sample per component.

    best: AbsTrajectory [T]; samples / components: AbsTrajectory [P, T] / [K, T].
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.5), layout="constrained")
    P = np.asarray(samples.base_pos).shape[0]
    K = np.asarray(components.base_pos).shape[0]
    horizon_s = np.asarray(best.base_pos).shape[0] * CONTROL_DT  # moving obstacles: also where they are at the end
    ax = axes[0]
    draw_obstacles(ax, scenario, horizon_s)
    for i in range(P):
        draw_plan(ax, samples.base_pos[i], samples.base_rpy[i], samples.feet_pos[i], samples.contact[i],
                  feet=False, arrows=False, color="0.4", lw=1.0, alpha=0.7, label="GMM samples" if i == 0 else None)
    draw_plan(ax, best.base_pos, best.base_rpy, best.feet_pos, best.contact, label="best plan")
    draw_goals(ax, scenario, start_xy)
    _frame(ax, f"best plan and {P} samples of the final GMM")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=5, frameon=False)
    ax = axes[1]
    draw_obstacles(ax, scenario, horizon_s)
    cmap = plt.get_cmap("tab10")
    w = np.asarray(component_weights)
    for k in range(K):
        draw_plan(ax, components.base_pos[k], components.base_rpy[k], components.feet_pos[k], components.contact[k],
                  feet=True, arrows=True, color=cmap(k % 10), lw=2.0, alpha=0.9, label=None, feet_color=cmap(k % 10),
                  arrow_every=25, arrow_color=cmap(k % 10))
        ax.plot([], [], color=cmap(k % 10), lw=2, label=f"component {k} (w={w[k]:.2g})")
    draw_goals(ax, scenario, start_xy)
    _frame(ax, "best final sample of each component")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=4, frameon=False)
    lims = [np.array(a.get_xlim() + a.get_ylim()) for a in axes]
    lo = np.minimum(lims[0], lims[1])
    hi = np.maximum(lims[0], lims[1])
    for a in axes:
        a.set_xlim(min(lo[0], hi[0]), max(lo[1], hi[1]))
        a.set_ylim(min(lo[2], hi[2]), max(lo[3], hi[3]))
    dx, dy = max(lo[1], hi[1]) - min(lo[0], hi[0]), max(lo[3], hi[3]) - min(lo[2], hi[2])
    fig.set_size_inches(13, float(np.clip(6.2 * dy / max(dx, 1e-6) + 2.2, 4.5, 12.0)))
    if title:
        fig.suptitle(title, fontsize=11, y=1.03)
    return _save(fig, path, force)


def plot_eval(path: str | Path, runs: list[dict], *, title: str = "", force: bool = False) -> Path:
    """Fig. 19-style summary of evaluation runs.

    Each run: common_reward [I] (best sample per iteration), time_s [I], start_mismatch, iterations_per_second,
    obstacle_violation_steps, step_obstacle_violation_steps, component_common_reward [K] (final),
    component_weights [K].
    """
    plt = _plt()
    fig, ax = plt.subplots(4, 2, figsize=(11, 13))
    R = np.stack([r["common_reward"] for r in runs])
    t = np.mean(np.stack([r["time_s"] for r in runs]), 0)
    it = np.arange(1, R.shape[1] + 1)
    for a, x, xl in ((ax[0, 0], it, "iteration"), (ax[0, 1], t, "time (s)")):
        m, s = R.mean(0), R.std(0)
        a.plot(x, m, color="tab:blue")
        a.fill_between(x, m - s, m + s, color="tab:blue", alpha=0.25)
        a.set_xlabel(xl)
        a.set_ylabel("common reward sum (best sample)")
        a.set_yscale("symlog")
        a.grid(alpha=0.3)
    ax[1, 0].boxplot([[r["start_mismatch"] for r in runs]])
    ax[1, 0].set_ylabel("start state mismatch (mean of m, rad, m)")
    ax[1, 1].boxplot([[r["iterations_per_second"] for r in runs]])
    ax[1, 1].set_ylabel("iterations / s")
    ax[2, 0].boxplot([[r["obstacle_violation_steps"] for r in runs], [r["step_obstacle_violation_steps"] for r in runs]])
    ax[2, 0].set_xticks([1, 2], ["obstacles", "step obstacles"])
    ax[2, 0].set_ylabel("best sample violation steps")
    C = np.sort(np.stack([r["component_common_reward"] for r in runs]), axis=1)[:, ::-1]
    ax[2, 1].boxplot([C[:, k] for k in range(C.shape[1])])
    ax[2, 1].set_xlabel("component (sorted by reward)")
    ax[2, 1].set_ylabel("final common reward")
    ax[2, 1].set_yscale("symlog")
    W = np.sort(np.stack([r["component_weights"] for r in runs]), axis=1)[:, ::-1]
    ax[3, 0].boxplot([W[:, k] for k in range(W.shape[1])])
    ax[3, 0].set_xlabel("component (sorted by weight)")
    ax[3, 0].set_ylabel("final component weight")
    goal = [r["goal_error_m"] for r in runs if r.get("goal_error_m") is not None]
    ax[3, 1].boxplot([goal] if goal else [[0.0]])
    ax[3, 1].set_ylabel("final goal distance (m)")
    for a in ax[1:].ravel():
        a.grid(alpha=0.3)
    fig.suptitle(title or f"{len(runs)} runs", fontsize=11)
    fig.tight_layout()
    return _save(fig, path, force)
