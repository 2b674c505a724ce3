"""The interactive 3D replay of a rollout: one self-contained HTML file (``gmmloco view``, ``execute --html``).

The page needs no network: three.js (a tree-shaken build of the classes the viewer uses, MIT, see
``viewer_assets/``) and the viewer script are inlined, and the run is a JSON block in the page:

- the Go2's visual meshes, taken from the compiled MjModel (``mesh_vert``/``mesh_face`` of the group-2 mesh
  geoms), simplified by vertex clustering (``MESH_CELL_M``) and stored once per mesh;
- per robot body its visual geoms (mesh, pose in the body frame, colour), and per control step every body's
  world pose from MuJoCo forward kinematics (``mj_kinematics``) of the rollout's qpos;
- the scene (obstacles, holes, goals; a moving obstacle's centre at every frame), the executed base path, the goal being walked to, and every plan
  (base path, feet, contacts) with the step it became active: the page draws the plan being followed at
  each step and the other replans.

Arrays travel as little-endian base64; floats as 16-bit integers with an offset and scale per component
(``quantise``), which is below 0.2 mm for positions in a 10 m scene.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from stages.artifact import atomic_path
from stages.errors import ArtifactError
from stages.execute.scene import (
    GOAL_RGBA,
    OBSTACLE_HEIGHT,
    OBSTACLE_RGBA,
    STEP_RGBA,
    SceneSpec,
    obstacle_tracks,
)
from stages.robot.constants import CONTROL_DT

ASSETS = Path(__file__).with_name("viewer_assets")
#: the vertex-clustering cell of the robot meshes (m): 197 k faces -> about 62 k, ~0.55 MB
MESH_CELL_M = 0.003
VISUAL_GROUP = 2  # menagerie's class "visual" (group 3 is the collision geoms)
#: the manifest metrics the page shows
SHOWN_METRICS = ("goals_visited", "goals_total", "goals_reached", "collisions", "fell", "step_obstacle_contacts",
                 "replans", "base_pos_err_m", "duration_s")


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def packed(a: np.ndarray, dtype: str) -> dict[str, Any]:
    """An integer array as ``{dtype, shape, data}`` (little-endian base64)."""
    a = np.asarray(a)
    return {"dtype": dtype, "shape": list(a.shape), "data": _b64(a.astype({"u8": "<u1", "u16": "<u2", "u32": "<u4",
                                                                           "i32": "<i4"}[dtype]))}


def quantise(x: np.ndarray) -> dict[str, Any]:
    """A float array [..., d] as uint16 with an offset and scale per last-axis component; the page reads
    ``offset[k] + scale[k] * q``. NaN is stored as the offset (callers keep NaN out where it matters)."""
    x = np.asarray(x, np.float64)
    flat = x.reshape(-1, x.shape[-1])
    finite = np.where(np.isfinite(flat), flat, np.nan)
    lo = np.nan_to_num(np.nanmin(finite, 0) if flat.size else np.zeros(x.shape[-1]))
    hi = np.nan_to_num(np.nanmax(finite, 0) if flat.size else np.zeros(x.shape[-1]))
    scale = np.where(hi > lo, (hi - lo) / 65535.0, 1.0)
    q = np.rint((np.nan_to_num(flat, nan=0.0) - lo) / scale)
    q[~np.isfinite(flat)] = 0
    out = packed(np.clip(q, 0, 65535).reshape(x.shape), "u16")
    return out | {"offset": lo.tolist(), "scale": scale.tolist()}


def simplify_mesh(vert: np.ndarray, face: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: vertices in one ``cell``-sized grid cube merge to their mean; faces that collapse
    or repeat are dropped, unused vertices removed. Returns (vertices [V, 3], faces [F, 3])."""
    vert, face = np.asarray(vert, np.float64), np.asarray(face, np.int64)
    _, inv = np.unique(np.floor(vert / cell).astype(np.int64), axis=0, return_inverse=True)
    inv = inv.ravel()
    merged = np.zeros((inv.max() + 1, 3))
    np.add.at(merged, inv, vert)
    merged /= np.bincount(inv)[:, None]
    f = inv[face]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    _, first = np.unique(np.sort(f, 1), axis=0, return_index=True)
    f = f[np.sort(first)]
    used = np.unique(f)
    remap = np.full(len(merged), -1)
    remap[used] = np.arange(len(used))
    return merged[used], remap[f]


def robot_visuals(model, cell: float = MESH_CELL_M) -> tuple[list[int], list[dict], list[dict]]:
    """(robot body ids, per body {name, geoms: [{mesh, pos, quat (w x y z), rgba}]}, meshes [{v, f}]) of
    the visual mesh geoms of the robot (bodies other than the world)."""
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0 and model.geom_group[g] == VISUAL_GROUP
             and model.geom_dataid[g] >= 0 and model.geom_type[g] == 7]  # mjGEOM_MESH
    if not geoms:
        raise ArtifactError("the Go2 model has no visual mesh geoms (group 2); check MENAGERIE_ROOT's unitree_go2")
    body_ids = sorted({int(model.geom_bodyid[g]) for g in geoms})
    mesh_ids = sorted({int(model.geom_dataid[g]) for g in geoms})
    meshes = []
    for m in mesh_ids:
        va, vn, fa, fn = model.mesh_vertadr[m], model.mesh_vertnum[m], model.mesh_faceadr[m], model.mesh_facenum[m]
        v, f = simplify_mesh(model.mesh_vert[va:va + vn], model.mesh_face[fa:fa + fn], cell)
        meshes.append({"v": quantise(v.astype(np.float32)), "f": packed(f, "u16" if len(v) <= 65536 else "u32")})
    bodies = []
    for b in body_ids:
        items = []
        for g in (g for g in geoms if model.geom_bodyid[g] == b):
            mat = model.geom_matid[g]
            rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
            items.append({"mesh": mesh_ids.index(int(model.geom_dataid[g])), "pos": model.geom_pos[g].tolist(),
                          "quat": model.geom_quat[g].tolist(), "rgba": [round(float(c), 4) for c in rgba]})
        bodies.append({"name": model.body(b).name, "geoms": items})
    return body_ids, bodies, meshes


def body_poses(model, qpos: np.ndarray, body_ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """World positions [N, B, 3] and quaternions (w x y z) [N, B, 4] of ``body_ids`` at every qpos [N, nq]
    (MuJoCo forward kinematics)."""
    import mujoco

    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ArtifactError(f"the rollout's qpos has shape {qpos.shape}, the Go2 model needs [N, {model.nq}]; "
                            "rerun `gmmloco execute`")
    data = mujoco.MjData(model)
    pos = np.zeros((len(qpos), len(body_ids), 3))
    quat = np.zeros((len(qpos), len(body_ids), 4))
    for i, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pos[i] = data.xpos[body_ids]
        quat[i] = data.xquat[body_ids]
    return pos, quat


def _shape(ob) -> dict[str, Any]:
    import dataclasses

    return {"type": type(ob).__name__} | {f.name: float(getattr(ob, f.name)) for f in dataclasses.fields(ob)
                                          if f.name != "motion"}


def scene_data(scene: SceneSpec, time: np.ndarray | None = None) -> dict[str, Any]:
    """The scene for the page; with the frames' ``time`` [N], the moving obstacles' centres at every frame
    (``moving``: {index: obstacle indices, xy: [N, M, 2]}; the page moves them per frame)."""
    out = {"obstacles": [_shape(o) for o in scene.obstacles], "holes": [_shape(o) for o in scene.step_obstacles],
           "goals": [[float(x), float(y)] for x, y in scene.goals], "obstacle_height": OBSTACLE_HEIGHT,
           "colors": {"obstacle": list(OBSTACLE_RGBA), "hole": list(STEP_RGBA), "goal": list(GOAL_RGBA)}}
    if scene.moving and time is not None:
        out["moving"] = {"index": scene.moving, "xy": quantise(obstacle_tracks(scene, time))}
    return out


def replay_data(rollout: dict[str, Any], model, *, title: str = "") -> dict[str, Any]:
    """The page's data for a rollout (``stages.execute.store.read_rollout``) and a Go2 MjModel."""
    robot, errors, replans = rollout["robot"], rollout["errors"], rollout["replans"]
    n = len(robot["time"])
    if n == 0:
        raise ArtifactError("the rollout has no steps; rerun `gmmloco execute`")
    body_ids, bodies, meshes = robot_visuals(model)
    pos, quat = body_poses(model, robot["qpos"], body_ids)
    r = len(replans["step"])
    plans: dict[str, Any] = {"count": r}
    if r:
        base = np.asarray(replans["plan_base_pos"])  # [R, T, 3]
        plans |= {"steps": int(base.shape[1]), "step": replans["step"].astype(int).tolist(),
                  "active_step": replans["active_step"].astype(int).tolist(), "base": quantise(base),
                  "feet": quantise(np.asarray(replans["plan_feet_pos"]).reshape(r, -1, 3)),
                  "contact": packed(np.asarray(replans["plan_contact"]) > 0.5, "u8")}
    metrics = rollout["metrics"]
    return {
        "version": 1,
        "title": title,
        "scenario": str(metrics.get("scenario", "")),
        "mode": rollout["mode"],
        "metrics": {k: metrics.get(k) for k in SHOWN_METRICS if k in metrics},
        "dt": CONTROL_DT,
        "frames": n,
        "time": quantise(np.asarray(robot["time"])[:, None]),
        "meshes": meshes,
        "bodies": bodies,
        "pose": {"pos": quantise(pos), "quat": quantise(quat)},
        "goal_index": packed(errors["goal_index"], "i32"),
        "plan_index": packed(np.clip(errors["plan_index"], 0, max(r - 1, 0)), "i32"),
        "collisions": packed(np.asarray(errors["collisions"]) > 0, "u8"),
        "plans": plans,
        "scene": scene_data(rollout["scene"], np.asarray(robot["time"], float)),
    }


def _json_for_script(data: dict[str, Any]) -> str:
    """JSON that can sit inside <script>: no '<' (so no '</script>' or '<!--' from user text)."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")


def render_html(data: dict[str, Any]) -> str:
    """The self-contained page: template + inlined three.js, viewer script and the data."""
    template = (ASSETS / "viewer.html").read_text()
    parts = {
        "{{TITLE}}": html.escape(data["title"] or data["scenario"] or "gmmloco replay"),
        "{{THREE_LICENSE}}": (ASSETS / "three.LICENSE").read_text().replace("*/", "* /"),
        "{{THREE}}": (ASSETS / "three.min.js").read_text(),
        "{{VIEWER}}": (ASSETS / "viewer.js").read_text(),
        "{{DATA}}": _json_for_script(data),
    }
    for key, value in parts.items():  # one pass per placeholder; the values hold no placeholders
        template = template.replace(key, value)
    return template


def write_replay(out: str | Path, rollout: dict[str, Any], model=None, *, title: str = "", force: bool = False) -> Path:
    """Write the replay page of ``rollout`` to ``out`` (atomically; an existing file only with ``force``).
    ``model``: the Go2 MjModel (with or without the scene's obstacles) [the menagerie ``go2``]."""
    if model is None:
        from stages.robot.model import load_mj_model

        model = load_mj_model("go2")
    page = render_html(replay_data(rollout, model, title=title))
    with atomic_path(out, force=force) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return Path(out)
