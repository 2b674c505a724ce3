"""Offscreen MP4 rendering of a rollout (MUJOCO_GL=egl by default; osmesa also works where installed).

The camera follows the base; the scenario's obstacles, step obstacles and goals are part of the model
(:mod:`stages.execute.scene`; moving obstacles are placed where they are at each frame's time), and the plan being tracked at each frame is drawn as a chain of small
spheres (base path) plus dots where the plan has feet in contact.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from stages.artifact import atomic_path
from stages.errors import GmmlocoError

PLAN_RGBA = np.array([0.2, 0.4, 1.0, 0.8], np.float32)
FOOT_RGBA = np.array([1.0, 0.85, 0.1, 0.9], np.float32)


def _add_sphere(scene, pos, radius, rgba) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0, 0]), np.asarray(pos, float),
                        np.eye(3).ravel(), rgba)
    scene.ngeom += 1


def _use_bundled_ffmpeg(mediapy) -> None:
    """mediapy needs an ffmpeg program; take imageio-ffmpeg's bundled binary when none is on PATH."""
    import shutil

    if shutil.which("ffmpeg"):
        return
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise GmmlocoError("writing MP4 needs ffmpeg: install it or `pip install imageio-ffmpeg`") from exc
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


def render_video(
    model,
    qpos: np.ndarray,
    out: str | Path,
    *,
    fps: float = 50.0,
    every: int = 2,
    plans: list[np.ndarray | None] | None = None,
    plan_feet: list[np.ndarray | None] | None = None,
    width: int = 480,
    height: int = 360,
    force: bool = False,
    progress=None,
    scene=None,
    time_s: np.ndarray | None = None,
) -> Path:
    """Render qpos [T, nq] (at ``fps``) every ``every``-th frame to an MP4.

    plans[t]: [H, 3] planned base positions active at step t (or None); plan_feet[t]: [H, 4, 3] planned
    feet positions with contact in [..., 2] replaced by NaN where not in contact (or None). ``scene``: the
    SceneSpec the model was built from (:func:`stages.execute.scene.build_model`): its moving obstacles are
    drawn where they are at each frame's time (``time_s`` [T], default 1 / fps apart).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mediapy
    import mujoco

    _use_bundled_ffmpeg(mediapy)

    data = mujoco.MjData(model)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # noqa: BLE001 - no GL context: say what to do
        raise GmmlocoError(
            f"offscreen rendering failed ({type(exc).__name__}: {exc}); set MUJOCO_GL=egl (or osmesa) "
            "and make sure its libraries are installed, or drop --video"
        ) from exc
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.elevation, cam.azimuth = 2.2, -30.0, 135.0
    moving = scene is not None and bool(scene.moving)
    if moving:
        from stages.execute.scene import mocap_ids, place_obstacles

        ids = mocap_ids(model, scene)
        times = np.arange(len(qpos)) / fps if time_s is None else np.asarray(time_s, float)
    frames = []
    idx = range(0, len(qpos), max(1, every))
    task = progress.task("render", total=len(idx)) if progress else None
    try:
        for t in idx:
            data.qpos[:] = qpos[t]
            if moving:
                place_obstacles(data, scene, ids, float(times[t]))
            mujoco.mj_forward(model, data)
            cam.lookat[:] = [qpos[t, 0], qpos[t, 1], 0.2]
            renderer.update_scene(data, camera=cam)
            if plans is not None and plans[t] is not None:
                for p in plans[t][::4]:
                    _add_sphere(renderer.scene, p, 0.015, PLAN_RGBA)
            if plan_feet is not None and plan_feet[t] is not None:
                pts = plan_feet[t][::4].reshape(-1, 3)
                for p in pts[np.isfinite(pts[:, 2])]:
                    _add_sphere(renderer.scene, p, 0.01, FOOT_RGBA)
            frames.append(renderer.render().copy())
            if task:
                task.advance()
    finally:
        renderer.close()
    out = Path(out)
    with atomic_path(out, force=force) as tmp:
        tmp_mp4 = tmp.with_suffix(".mp4")
        mediapy.write_video(str(tmp_mp4), frames, fps=fps / max(1, every))
        os.replace(tmp_mp4, tmp)
    return out
