"""The human-readable side of an evaluation: a markdown summary and a PNG grid of the runs' top views
(obstacles, holes, goals and the executed base path; failed runs framed red with their reasons, red
crosses where the robot touched an obstacle, red dots where a foot stood in a hole).

Obstacles and goals are drawn with :mod:`stages.plan.plot`'s helpers (the plan figures' look).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stages.artifact import atomic_path
from stages.execute.metrics import goals_text
from stages.plan.plot import draw_goals, draw_obstacles
from stages.plan.scenario import parse_scenario


def _f(v: Any, fmt: str = "{:.3g}") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return fmt.format(v) if isinstance(v, float) else str(v)


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f} %"


def _near(m: Mapping[str, Any]) -> str:
    """`` (n)``: the run's foot-steps over a hole within 1 cm of the floor, where the record has them."""
    near = m.get("step_obstacle_near_contacts")
    return "" if near is None else f" ({near})"


def markdown(title: str, command: str, agg: Mapping[str, Any], records: Sequence[Mapping[str, Any]]) -> str:
    """The summary: one aggregate table and one row per run (seed order)."""
    lo, hi = agg["success_ci95"]
    ttc = agg["time_to_complete_s"]
    lines = [
        f"# {title}", "", f"`{command}`", "",
        "| runs | success | 95 % interval | goals visited (of) | collision runs | hole-contact runs | falls | "
        "time to complete (median) | plan p50 / p95 | real-time factor |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| {agg['runs']} | {agg['successes']} ({_pct(agg['success_rate'])}) | {_pct(lo)} - {_pct(hi)} | "
        f"{_f(agg['mean_goals_visited'])} ({_f(agg['goals_total'])}) | {_pct(agg['collision_rate'])} | "
        f"{_pct(agg['hole_contact_rate'])} | {_pct(agg['fall_rate'])} | {_f(ttc['median'], '{:.1f} s')} | "
        f"{_f(agg['plan_seconds_p50'], '{:.3g} s')} / {_f(agg['plan_seconds_p95'], '{:.3g} s')} | "
        f"{_f(agg['realtime_factor_total'], '{:.2f}')} |",
        *(["", f"MPC replans (each run's first plan left out): p50 {_f(agg['replan_seconds_p50'], '{:.3g} s')}, "
            f"p95 {_f(agg['replan_seconds_p95'], '{:.3g} s')}" + _delays(agg) + "."]
          if agg.get("replan_seconds_p50") is not None else []),
        *(["", "Hole contact: a foot touching the floor inside a hole. Runs with a foot within 1 cm of the floor "
            f"over a hole (the policy's contact label; in brackets below): {_pct(agg['near_hole_contact_rate'])}."
            + ("" if agg.get("reference_hole_rate") is None else " Runs whose reference (the plan the policy followed, "
               f"after the foothold moves) had a stance in a hole: {_pct(agg['reference_hole_rate'])}.")]
          if agg.get("near_hole_contact_rate") is not None else []),
        "",
        "## Runs", "",
        "| seed | start | success | goals visited, laps | collision steps | hole foot-steps (within 1 cm) | fell | end error | "
        "all goals at | mean plan | RTF | why not |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(records, key=lambda r: r["seed"]):
        m = r["metrics"]
        lines.append(
            f"| {r['seed']} | {r['start']} | {_f(bool(r['success']))} | {goals_text(m)} | {m['collision_steps']} | {m['step_obstacle_contacts']}{_near(m)} | {_f(bool(m['fell']))} | "
            f"{_f(m.get('final_goal_error_m'), '{:.2f} m')} | {_f(m.get('time_all_goals_s'), '{:.1f} s')} | "
            f"{_f(m.get('mean_plan_seconds'), '{:.3g} s')} | {_f(m.get('realtime_factor'), '{:.2f}')} | "
            f"{'; '.join(r['failures'])} |")
    return "\n".join(lines) + "\n"


def write_markdown(path: str | Path, text: str, *, force: bool = False) -> Path:
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text)
    return Path(path)


def plot_grid(path: str | Path, records: Sequence[Mapping[str, Any]], *, title: str = "", force: bool = False) -> Path:
    """One top view per run, in seed order, failures framed red. PNG, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = sorted(records, key=lambda r: r["seed"])
    n = max(len(recs), 1)
    cols = min(n, max(1, math.ceil(math.sqrt(n * 1.4))), 8)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.8 * cols, 2.8 * rows + 0.5), squeeze=False)
    for ax in axes.ravel()[len(recs):]:
        ax.set_axis_off()
    for ax, r in zip(axes.ravel(), recs, strict=False):
        sc = parse_scenario(r["scenario"], f"seed {r['seed']}")
        xy = np.asarray(r["base_xy"], float).reshape(-1, 2)
        pts = np.concatenate([xy, np.asarray([sc.start_xy, *sc.goal_points], float)])
        # moving obstacles: their paths over the run, near the walk
        draw_obstacles(ax, sc, float(sc.mpc.get("duration_s", 0.0)) if sc.moving else 0.0,
                       within=(pts.min(0) - 1.0, pts.max(0) + 1.0))
        ax.plot(xy[:, 0], xy[:, 1], color="tab:orange", lw=1.3, zorder=4)
        draw_goals(ax, sc, xy[0] if len(xy) else sc.start_xy)
        for key, style in (("collision_xy", dict(marker="x", color="red", s=18, lw=1.2)),
                           ("hole_xy", dict(marker=".", color="red", s=8))):
            pts = np.asarray(r[key], float).reshape(-1, 2)
            if len(pts):
                ax.scatter(pts[:, 0], pts[:, 1], zorder=7, **style)
        ax.margins(0.12)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.25)
        if r["success"]:
            ax.set_title(f"seed {r['seed']}: ok", fontsize=8, color="tab:green")
        else:
            text = textwrap.fill(f"seed {r['seed']}: " + "; ".join(r["failures"]), 42)
            ax.set_title(text, fontsize=7, color="red")
            for s in ax.spines.values():
                s.set_edgecolor("red")
                s.set_linewidth(2.5)
    k = sum(bool(r["success"]) for r in recs)
    fig.suptitle(f"{title} - {k}/{len(recs)} successful", fontsize=11)
    fig.tight_layout()
    with atomic_path(path, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return Path(path)


def _delays(agg: dict) -> str:
    """``; delay mean .. (max ..) control steps, .. missed replan slots per run`` where the records have them."""
    if agg.get("mean_delay_steps") is None:
        return ""
    return (f"; delay mean {agg['mean_delay_steps']:.1f} control steps (max {_f(agg.get('max_delay_steps'), '{:.0f}')}), "
            f"{_f(agg.get('missed_replans'), '{:.2g}')} missed replan slots per run")
