"""Writing the rollout artifact of an execute run, and reading it back with its scene (the schema:
:mod:`stages.rollout`)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from stages import artifact, rollout
from stages.execute import metrics as M
from stages.execute.run import ExecuteOutput
from stages.execute.scene import Circle, Rect, SceneSpec
from stages.motion import Motion


def write_rollout(path: str | Path, out: ExecuteOutput, manifest: artifact.Manifest, scenario_raw: dict, *,
                  force: bool = False) -> Path:
    log = out.log
    manifest.metrics.update(out.metrics)
    err = M.tracking_errors(log["base_pos"], log["base_quat"], log["feet_pos"], log["ref_base_pos"], log["ref_base_rpy"],
                            log["ref_feet_pos"])
    with artifact.create(path, manifest, force=force) as w:
        h = w.h5
        r = h.create_group("robot")
        for k in ("time", "qpos", "base_pos", "base_quat", "base_rpy", "feet_pos", "contact"):
            r.create_dataset(k, data=np.asarray(log[k], np.float32 if k != "time" else np.float64), compression="gzip")
        ref = h.create_group("reference")
        for k in ("base_pos", "base_rpy", "feet_pos", "contact"):
            ref.create_dataset(k, data=np.asarray(log[f"ref_{k}"], np.float32), compression="gzip")
        e = h.create_group("errors")
        for k, v in err.items():
            e.create_dataset(k, data=np.asarray(v, np.float32))
        for k in ("collisions", "goal_index", "plan_index"):
            e.create_dataset(k, data=np.asarray(log[k], np.int32))
        rp = h.create_group("replans")
        reps = out.replans
        for f in ("step", "active_step", "delay_steps"):
            rp.create_dataset(f, data=np.asarray([getattr(x, f) for x in reps], np.int32))
        for f in ("plan_seconds", "best_reward"):
            rp.create_dataset(f, data=np.asarray([getattr(x, f) for x in reps], np.float64))
        rp.create_dataset("goal_index", data=np.asarray([x.goal_index for x in reps], np.int32))
        for f in ("plan_base_pos", "plan_feet_pos", "plan_contact"):
            rp.create_dataset(f, data=np.asarray([getattr(x, f) for x in reps], np.float32), compression="gzip")
        s = h.create_group("scene")
        s.create_dataset("goals", data=np.asarray(out.scene.goals, np.float64).reshape(-1, 2))
        s.attrs["obstacles"] = _shapes_json(out.scene.obstacles)
        s.attrs["step_obstacles"] = _shapes_json(out.scene.step_obstacles)
        artifact.save_json_attr(h, "scenario", scenario_raw)
        h.attrs["mode"] = out.metrics["mode"]
    return Path(path)


def _shapes_json(shapes) -> str:
    """Circle / Rect tuple -> JSON [{type, fields..., motion (a moving obstacle's, schema form)}] (the
    /scene obstacle attrs)."""
    def one(o) -> dict:
        d = {f.name: getattr(o, f.name) for f in dataclasses.fields(o) if f.name != "motion"}
        return d | {"type": type(o).__name__} | ({"motion": o.motion.raw()} if o.motion is not None else {})

    return json.dumps([one(o) for o in shapes])


def _shapes(shapes: list[dict]) -> tuple:
    """The inverse of :func:`_shapes_json` (its decoded JSON list)."""
    kinds = {"Circle": Circle, "Rect": Rect}
    return tuple(kinds[d["type"]](**{k: v for k, v in d.items() if k not in ("type", "motion")},
                                  motion=Motion.from_raw(d["motion"]) if "motion" in d else None) for d in shapes)


def read_rollout(path: str | Path) -> dict[str, Any]:
    """The rollout's groups as arrays, plus ``metrics``, ``mode`` and ``scene`` (a SceneSpec)."""
    r = rollout.read_arrays(path)
    sc = r["scene"]
    r["scene"] = SceneSpec(obstacles=_shapes(sc["obstacles"]), step_obstacles=_shapes(sc["step_obstacles"]),
                           goals=tuple(map(tuple, sc["goals"])))
    return r
