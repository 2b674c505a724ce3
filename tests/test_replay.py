"""The interactive 3D replay (``gmmloco view``, stages/execute/replay.py): mesh simplification, body poses,
the page's data, the CLI's errors, and the page itself in headless Chromium (tests/browser.py): it draws
the robot, the slider moves it, the URL hash picks the step, it plays, and it logs no errors and asks
the network for nothing."""

import base64
import json
import re

import numpy as np
import pytest

from stages import artifact
from stages.execute import replay
from stages.execute.run import ExecuteOutput, Replan
from stages.execute.scene import OBSTACLE_HEIGHT, Circle, Rect, SceneSpec
from stages.execute.store import read_rollout, write_rollout
from stages.robot import constants as C
from stages.robot.model import load_mj_model
from tests.browser import Browser, chromium

SCENE = SceneSpec(obstacles=(Rect(1.0, 0.8, 0.4, 0.4, 0.3), Circle(0.3, 0.7, 0.2)),  # behind the walk, seen from the camera
                  step_obstacles=(Rect(1.2, -0.2, 0.2, 0.3),), goals=((1.5, 0.0), (0.0, 0.3)))
NAME = "synthetic </script><b>walk"  # user text that must not break out of the page's JSON


@pytest.fixture(scope="module")
def go2():
    return load_mj_model("go2")


def _qpos(T: int) -> np.ndarray:
    """A walk along a gentle curve (1.5 m in x), turning with the path, the legs swinging."""
    t = np.arange(T) * C.CONTROL_DT
    x = 1.5 * t / t[-1]
    y = 0.2 * np.sin(np.pi * x / 1.5)
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    q = np.tile(C.STANDING_QPOS, (T, 1))
    q[:, 0], q[:, 1], q[:, 2] = x, y, C.DEFAULT_BASE_HEIGHT + 0.01 * np.sin(8 * t)
    q[:, 3], q[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
    swing = 0.3 * np.sin(2 * np.pi * 2 * t)
    q[:, 8::3] += swing[:, None] * np.array([1, -1, -1, 1])  # thighs, trot pairs
    return q


def write_synthetic_rollout(path, T: int = 150, scene: SceneSpec = SCENE):
    """A rollout artifact of the synthetic walk with two plans (the second active from step 75)."""
    q = _qpos(T)
    base = q[:, :3]
    feet = base[:, None] + np.array([[0.19, 0.14, -0.25], [0.19, -0.14, -0.25], [-0.19, 0.14, -0.25],
                                     [-0.19, -0.14, -0.25]])
    contact = np.ones((T, 4))
    log = {"time": np.arange(T) * C.CONTROL_DT, "qpos": q, "base_pos": base, "base_quat": q[:, 3:7],
           "base_rpy": np.zeros((T, 3)), "feet_pos": feet, "contact": contact, "ref_base_pos": base,
           "ref_base_rpy": np.zeros((T, 3)), "ref_feet_pos": feet, "ref_contact": contact,
           "collisions": np.zeros(T), "goal_index": (np.arange(T) > 140).astype(int),
           "plan_index": (np.arange(T) >= 75).astype(int)}
    plans = [Replan(step=s, active_step=a, delay_steps=a - s, plan_seconds=0.5, goal_index=0, best_reward=-1.0,
                    plan_base_pos=base[s:s + 50], plan_feet_pos=feet[s:s + 50],
                    plan_contact=(np.arange(50)[:, None] % 10 < 6) * np.ones((1, 4)))
             for s, a in ((0, 0), (60, 75))]
    metrics = {"mode": "mpc", "scenario": NAME, "goals_visited": 1, "goals_total": 2, "collisions": 0, "replans": 1}
    out = ExecuteOutput(log=log, replans=plans, metrics=metrics, scene=scene, config={}, model=None)
    write_rollout(path, out, artifact.make_manifest("rollout", config={}), {"name": NAME})
    return path


def page_data(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="gmmloco-data">(.*?)</script>', html, re.S)
    return json.loads(m.group(1))


def unpack(a: dict) -> np.ndarray:
    """The inverse of replay.packed / replay.quantise (what viewer.js decode() does)."""
    dtype = {"u8": "<u1", "u16": "<u2", "u32": "<u4", "i32": "<i4"}[a["dtype"]]
    v = np.frombuffer(base64.b64decode(a["data"]), dtype).reshape(a["shape"])
    return np.asarray(a["offset"]) + np.asarray(a["scale"]) * v if "scale" in a else v


def test_simplify_mesh_keeps_the_shape_with_fewer_faces(go2):
    m = int(np.argmax(go2.mesh_facenum))  # the body shell, the largest mesh
    va, vn, fa, fn = go2.mesh_vertadr[m], go2.mesh_vertnum[m], go2.mesh_faceadr[m], go2.mesh_facenum[m]
    vert, face = go2.mesh_vert[va:va + vn], go2.mesh_face[fa:fa + fn]
    v, f = replay.simplify_mesh(vert, face, 0.003)
    assert len(f) < fn / 2 and len(v) < vn / 2
    assert f.min() == 0 and f.max() == len(v) - 1  # every vertex used, every index valid
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    np.testing.assert_allclose(v.min(0), vert.min(0), atol=0.003)
    np.testing.assert_allclose(v.max(0), vert.max(0), atol=0.003)


def test_quantise_round_trips_within_half_a_step():
    x = np.random.default_rng(0).normal(size=(40, 5, 3)) * [1.0, 10.0, 0.0]  # one constant component
    a = replay.quantise(x)
    assert a["shape"] == [40, 5, 3]
    err = np.abs(unpack(a) - x)
    assert np.all(err <= np.asarray(a["scale"]) / 2 + 1e-12) and np.all(err[..., 2] == 0)


def test_body_poses_and_geom_offsets_give_mujocos_geom_poses(go2):
    """What the page composes (body world pose x geom pose in the body) is MuJoCo's geom_xpos/geom_xmat."""
    import mujoco
    from scipy.spatial.transform import Rotation

    body_ids, bodies, meshes = replay.robot_visuals(go2)
    geoms = [g for g in range(go2.ngeom) if go2.geom_group[g] == 2 and go2.geom_bodyid[g] != 0]
    assert len(meshes) == go2.nmesh and sum(len(b["geoms"]) for b in bodies) == len(geoms) == 33  # 5 + 4 x 7
    q = _qpos(60)[[0, 37]]
    pos, quat = replay.body_poses(go2, q, body_ids)
    data = mujoco.MjData(go2)
    data.qpos[:] = q[1]
    mujoco.mj_kinematics(go2, data)
    wxyz_to_R = lambda w: Rotation.from_quat(np.roll(w, -1)).as_matrix()
    k = 0
    for b, body in enumerate(bodies):
        Rb = wxyz_to_R(quat[1, b])
        for geom in body["geoms"]:
            g = geoms[k]
            np.testing.assert_allclose(pos[1, b] + Rb @ geom["pos"], data.geom_xpos[g], atol=1e-9)
            np.testing.assert_allclose(Rb @ wxyz_to_R(np.array(geom["quat"])), data.geom_xmat[g].reshape(3, 3), atol=1e-9)
            k += 1
    np.testing.assert_allclose(pos[:, 0], q[:, :3], atol=1e-12)  # the trunk is body 0: the base


def test_page_data_holds_the_run(tmp_path, go2):
    run = write_synthetic_rollout(tmp_path / "run.h5")
    out = replay.write_replay(tmp_path / "run.html", read_rollout(run), go2)
    html = out.read_text()
    assert NAME not in html and "synthetic &lt;/script&gt;&lt;b&gt;walk" in html  # escaped in <title>, \u003c in JSON
    d = page_data(html)
    assert d["scenario"] == NAME and d["frames"] == 150 and d["mode"] == "mpc"
    np.testing.assert_allclose(unpack(d["pose"]["pos"])[:, 0], _qpos(150)[:, :3], atol=1e-4)
    assert d["plans"]["count"] == 2 and d["plans"]["active_step"] == [0, 75]
    assert [o["type"] for o in d["scene"]["obstacles"]] == ["Rect", "Circle"] and len(d["scene"]["holes"]) == 1
    assert list(unpack(d["plan_index"])[[74, 75]]) == [0, 1]
    assert 0.8e6 < out.stat().st_size < 2e6  # three.js ~0.6 MB + meshes ~0.7 MB + 150 steps


def test_view_cli_writes_once_and_rejects_other_artifacts(run_cli, tmp_path, synthetic_dataset):
    run = write_synthetic_rollout(tmp_path / "run.h5")
    code, out, err = run_cli("view", run, "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["out"] == str(tmp_path / "run.html") and res["steps"] == 150
    page = (tmp_path / "run.html").read_bytes()
    code, _, err = run_cli("view", run)  # the page exists
    assert code == 2 and "--force" in err and err.strip().count("\n") == 0
    assert (tmp_path / "run.html").read_bytes() == page
    assert run_cli("view", run, "--force")[0] == 0
    code, _, err = run_cli("view", synthetic_dataset, "--out", tmp_path / "d.html")
    assert code == 3 and "'dataset' artifact, expected 'rollout'" in err and err.strip().count("\n") == 0
    assert not (tmp_path / "d.html").exists()
    code, _, err = run_cli("view", tmp_path / "missing.h5")
    assert code == 3 and "does not exist" in err
    code, _, err = run_cli("view", run, "--out", run, "--force")
    assert code == 2 and "rollout itself" in err
    assert read_rollout(run)["robot"]["qpos"].shape == (150, 19)  # untouched
    assert not list(tmp_path.glob(".*.tmp-*"))


def _robot_drawn(b: Browser) -> float:
    """The share of the robot's screen box whose pixels change when the robot is hidden (the legs leave
    much of the box empty: ~0.3 seen from the side)."""
    b.next_frames()
    box = b.evaluate("gmmlocoViewer.robotScreenBox()")
    w, h = b.evaluate("[innerWidth, innerHeight]")
    x0, y0 = max(0, int(box["x0"])), max(0, int(box["y0"]))
    x1, y1 = min(w, int(np.ceil(box["x1"]))), min(h, int(np.ceil(box["y1"])))
    assert x1 - x0 > 20 and y1 - y0 > 20, box  # on screen, not a speck
    clip = {"x": x0, "y": y0, "width": x1 - x0, "height": y1 - y0}
    shown = b.screenshot(clip)
    b.evaluate("gmmlocoViewer.setRobotVisible(false)")
    b.next_frames()
    hidden = b.screenshot(clip)
    b.evaluate("gmmlocoViewer.setRobotVisible(true)")
    return float(np.mean(np.any(np.abs(shown - hidden) > 24, axis=-1)))


def test_replay_page_in_headless_chromium(tmp_path, go2):
    exe = chromium()
    if exe is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium; .ci/run installs it)")
    pytest.importorskip("websockets.sync.client", reason="the websockets package (dev extra) drives Chromium")
    run = write_synthetic_rollout(tmp_path / "run.h5")
    out = replay.write_replay(tmp_path / "run.html", read_rollout(run), go2)
    q = _qpos(150)
    url = out.resolve().as_uri()
    with Browser(exe, 800, 600) as b:
        b.goto(url + "#frame=10")
        b.wait_for("window.gmmlocoViewer && gmmlocoViewer.ready")
        assert b.evaluate("[gmmlocoViewer.frame, gmmlocoViewer.playing, gmmlocoViewer.frames]") == [10, False, 150]
        np.testing.assert_allclose(b.evaluate("gmmlocoViewer.robotPosition()"), q[10, :3], atol=1e-3)
        assert b.evaluate("gmmlocoViewer.activePlan()") == 0
        whole = b.screenshot()
        assert len(np.unique(whole.reshape(-1, 3), axis=0)) > 200  # a drawn scene, not a blank canvas
        assert _robot_drawn(b) > 0.1

        # scrubbing: the slider as a user moves it
        b.evaluate("(() => { const s = document.getElementById('slider'); s.value = s.max; "
                   "s.dispatchEvent(new Event('input')); })()")
        assert b.evaluate("gmmlocoViewer.frame") == 149
        np.testing.assert_allclose(b.evaluate("gmmlocoViewer.robotPosition()"), q[149, :3], atol=1e-3)
        assert b.evaluate("gmmlocoViewer.activePlan()") == 1
        assert _robot_drawn(b) > 0.1
        assert "step 149" in b.evaluate("document.getElementById('clock').textContent")

        # the hash picks a time; play moves on
        b.goto("about:blank")
        b.goto(url + "#t=1.0&view=overview")
        b.wait_for("window.gmmlocoViewer && gmmlocoViewer.ready")
        assert b.evaluate("gmmlocoViewer.frame") == 50
        assert _robot_drawn(b) > 0.1
        b.evaluate("gmmlocoViewer.play()")
        b.wait_for("gmmlocoViewer.frame > 55", timeout=20)
        b.evaluate("1")  # collect the events sent so far
        assert b.console == []
        assert b.requests and all(u.split(":")[0] in ("file", "data", "blob", "about") for u in b.requests), b.requests


def test_replay_page_moves_a_moving_obstacle_per_frame(tmp_path, go2):
    """A moving obstacle's centre at every frame is in the page's data, and the page puts it there."""
    from stages.motion import Motion

    moving = SceneSpec(obstacles=(Rect(1.0, 0.8, 0.4, 0.4, 0.3), Circle(0.3, -1.0, 0.2, Motion(velocity=(0.0, 0.5)))),
                       goals=((1.5, 0.0),))
    run = write_synthetic_rollout(tmp_path / "run.h5", scene=moving)
    rollout = read_rollout(run)
    data = replay.replay_data(rollout, go2)
    xy = unpack(data["scene"]["moving"]["xy"])
    assert data["scene"]["moving"]["index"] == [1] and xy.shape == (150, 1, 2)
    np.testing.assert_allclose(xy[[0, 100], 0], [[0.3, -1.0], [0.3, 0.0]], atol=1e-4)  # 0.5 m/s for 2 s
    exe = chromium()
    if exe is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium; .ci/run installs it)")
    pytest.importorskip("websockets.sync.client", reason="the websockets package (dev extra) drives Chromium")
    out = replay.write_replay(tmp_path / "run.html", rollout, go2)
    with Browser(exe, 400, 300) as b:
        b.goto(out.resolve().as_uri() + "#frame=0")
        b.wait_for("window.gmmlocoViewer && gmmlocoViewer.ready")
        h = OBSTACLE_HEIGHT / 2
        np.testing.assert_allclose(b.evaluate("gmmlocoViewer.obstaclePosition(1)"), [0.3, -1.0, h], atol=1e-3)
        b.evaluate("gmmlocoViewer.setFrame(100)")
        np.testing.assert_allclose(b.evaluate("gmmlocoViewer.obstaclePosition(1)"), [0.3, 0.0, h], atol=1e-3)
        np.testing.assert_allclose(b.evaluate("gmmlocoViewer.obstaclePosition(0)"), [1.0, 0.8, h], atol=1e-3)  # static
        assert b.console == []
