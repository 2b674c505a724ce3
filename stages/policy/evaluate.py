"""Sim-to-sim evaluation of a policy on dataset references in CPU MuJoCo (``gmmloco eval-policy``).

Each reference is tracked from its first step (robot placed exactly on the reference) until its end or
a fall. Errors are averaged over all tracked steps of all episodes: base xy position (m), base
orientation angle (rad), feet positions in the base frame (m, mean over feet), contact match (fraction
of foot-steps whose contact state equals the reference's), base height (m).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from stages.errors import UsageError
from stages.policy.reference import Reference
from stages.policy.runner import Runner


def run(policy: Any, references: Sequence[tuple[str, Reference]], *, model: str = "scene", pushes: bool = False,
        seed: int = 0, progress: Callable[[str, dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Track each (name, reference); returns summary metrics and per-episode rows."""
    if not references:
        raise UsageError("no references to evaluate on")
    runner = Runner(policy, model=model, pushes=pushes, seed=seed)
    keys = ("base_xy", "base_angle", "feet", "contact_match", "base_z")
    sums = dict.fromkeys(keys, 0.0)
    steps_total = 0
    episodes = []
    for name, ref in references:
        runner.reset(ref, 0)
        ep = dict.fromkeys(keys, 0.0)
        n, info = 0, None
        while True:
            info = runner.step()
            n += 1
            for k in keys:
                ep[k] += info.errors[k]
            if info.done:
                break
        for k in keys:
            sums[k] += ep[k]
        steps_total += n
        row = {"name": name, "steps": n, "reference_steps": int(ref.length) - 1, "fell": bool(info.fell),
               **{f"{k}_err" if k != "contact_match" else k: ep[k] / n for k in keys}}
        episodes.append(row)
        if progress is not None:
            progress(name, row)
    survived = [not e["fell"] for e in episodes]
    return {
        "episodes": len(episodes),
        "survival_rate": float(np.mean(survived)),
        "base_pos_err_m": sums["base_xy"] / steps_total,
        "base_angle_err_rad": sums["base_angle"] / steps_total,
        "feet_err_m": sums["feet"] / steps_total,
        "contact_match": sums["contact_match"] / steps_total,
        "base_height_err_m": sums["base_z"] / steps_total,
        "steps": steps_total,
        "model": model,
        "pushes": pushes,
        "per_episode": episodes,
    }
