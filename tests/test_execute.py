"""execute: scene building, metrics, the rollout artifact and the CLI on the shipped artifacts."""

import json
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from stages.execute import metrics as M
from stages.execute.scene import Circle, Rect, SceneSpec, build_model, inside, robot_obstacle_contacts
from stages.robot import constants as C

ROOT = Path(__file__).resolve().parents[1]
ART = Path(os.environ.get("GMMLOCO_TEST_ART", ROOT / "artifacts"))
POLICY = ART / "policy.h5"
VAE_NC = ART / "vae-ar-nocontact.h5"
VAE_AR = ART / "vae-ar.h5"


def test_inside_shapes():
    c = Circle(1.0, 0.0, 0.5)
    assert inside(c, np.array([1.2, 0.3])) and not inside(c, np.array([1.6, 0.0]))
    r = Rect(0.0, 0.0, 2.0, 0.2, yaw=np.pi / 2)  # long along y after rotation
    pts = np.array([[0.0, 0.9], [0.9, 0.0], [0.05, -0.5]])
    np.testing.assert_array_equal(inside(r, pts), [True, False, True])
    assert inside(r, np.array([0.15, 0.0]), margin=0.1)


def test_scene_geoms_and_collision_count():
    scene = SceneSpec(obstacles=(Rect(0.3, 0.0, 0.2, 0.6), Circle(3.0, 3.0, 0.2)),
                      step_obstacles=(Rect(-1.0, 0.0, 0.3, 0.3),), goals=((2.0, 0.0),))
    model, ids = build_model(scene)
    assert len(ids) == 2 and model.geom("step_obstacle_0").contype == 0 and model.geom("goal_0").conaffinity == 0
    data = mujoco.MjData(model)
    data.qpos[:] = C.STANDING_QPOS
    mujoco.mj_forward(model, data)
    assert robot_obstacle_contacts(model, data, ids) > 0  # the robot's head is inside the first box
    data.qpos[0] = -3.0
    mujoco.mj_forward(model, data)
    assert robot_obstacle_contacts(model, data, ids) == 0  # feet on the floor are not collisions


def test_tracking_errors_known_values():
    T = 5
    base = np.tile([0.0, 0.0, 0.3], (T, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    feet = np.tile(np.array([[0.2, 0.1, 0.02], [0.2, -0.1, 0.02], [-0.2, 0.1, 0.02], [-0.2, -0.1, 0.02]]), (T, 1, 1))
    e = M.tracking_errors(base, quat, feet, base, np.zeros((T, 3)), feet)
    assert all(np.allclose(v, 0) for v in e.values())
    ref_base = base + [0.03, 0.04, 0.0]  # 5 cm off in xy; the reference feet move with it
    ref_rpy = np.tile([0.0, 0.0, 0.1], (T, 1))
    e = M.tracking_errors(base, quat, feet, ref_base, ref_rpy, feet + [0.03, 0.04, 0.0])
    np.testing.assert_allclose(e["base_pos_err_m"], 0.05)
    np.testing.assert_allclose(e["base_angle_err_rad"], 0.1, atol=1e-9)
    assert np.all(e["feet_err_m"] > 0.005)  # the feet differ in the (rotated) reference base frame


def test_step_obstacle_contacts_and_events():
    scene = SceneSpec(step_obstacles=(Circle(0.0, 0.0, 0.1),))
    feet = np.zeros((3, 4, 3))
    feet[:, 1:, 0] = 1.0  # only FL is at the hole
    contact = np.array([[1, 1, 1, 1], [0, 1, 1, 1], [1, 0, 0, 0]], bool)
    assert M.step_obstacle_contacts(scene, feet, contact) == 2
    assert M.contact_events(np.array([0, 1, 1, 0, 2, 0, 0, 1])) == 3
    assert M.fell(np.array([[0, 0, 0.3], [0, 0, 0.05]]), np.tile([1.0, 0, 0, 0], (2, 1)))


def test_hole_contacts_count_feet_touching_the_floor_only():
    """A foot over a hole counts when its sphere touches the floor (centre below the foot radius), not
    when it passes the edge in the air within the 1 cm of the policy's contact label."""
    scene = SceneSpec(step_obstacles=(Circle(0.0, 0.0, 0.1),))
    feet = np.zeros((4, 4, 3))
    feet[:, 1:, 0] = 1.0  # only FL is at the hole
    feet[:, :, 2] = [[0.002], [0.021], [0.025], [0.05]]  # stance (sunk into the soft floor), touching, in the air x2
    hit = M.hole_contacts(scene, feet)
    assert hit[:, 0].tolist() == [True, True, False, False] and not hit[:, 1:].any()
    assert M.touching(feet)[:, 1].tolist() == [True, True, False, False]  # away from the hole: just the height
    label = feet[..., 2] < 0.032  # the label: within 1 cm of the floor
    assert M.step_obstacle_contacts(scene, feet, M.touching(feet)) == 2
    assert M.step_obstacle_contacts(scene, feet, label) == 3


def test_compute_metrics_splits_plan_and_tracking_hole_steps():
    """reference_hole_steps counts the reference's stances inside a hole, step_obstacle_contacts the real
    feet touching the floor there: a plan that keeps out of the hole with a foot that lands in it counts
    for the second only; a planned stance in the hole that the foot follows counts for both."""
    from stages.execute.run import compute_metrics

    scene = SceneSpec(goals=((1.0, 0.0),), step_obstacles=(Circle(0.5, 0.0, 0.05),))
    T = 4
    feet = np.zeros((T, 4, 3))
    feet[:, :, 0], feet[:, :, 2] = 2.0, 0.002  # every foot standing, far from the hole
    ref_feet = feet.copy()
    feet[1, 0, :2] = (0.52, 0.0)  # the real FL foot lands in the hole once
    log = {"time": np.arange(T) * C.CONTROL_DT, "base_pos": np.tile([0.9, 0.0, 0.3], (T, 1)),
           "base_quat": np.tile([1.0, 0, 0, 0], (T, 1)), "feet_pos": feet, "ref_base_pos": np.tile([0.95, 0.0, 0.3], (T, 1)),
           "ref_base_rpy": np.zeros((T, 3)), "ref_feet_pos": ref_feet, "contact": np.ones((T, 4)), "ref_contact": np.ones((T, 4)),
           "goal_index": np.zeros(T, int), "collisions": np.zeros(T)}
    m = compute_metrics(log, [], scene, "open_loop", 1.0, 1, "test")
    assert (m["step_obstacle_contacts"], m["reference_hole_steps"]) == (1, 0)
    assert m["final_goal_error_m"] == pytest.approx(0.1) and m["reference_goal_error_m"] == pytest.approx(0.05)
    ref_feet[2:, 1, :2] = feet[2:, 1, :2] = (0.5, 0.01)  # FR planned into the hole and followed
    log["ref_contact"][3, 1] = 0.0  # the plan lifts it at the last step; the foot still stands
    m = compute_metrics(log, [], scene, "open_loop", 1.0, 1, "test")
    assert (m["step_obstacle_contacts"], m["reference_hole_steps"]) == (3, 1)


def test_execute_cli_errors(run_cli, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nobstacles:\n  circles: [{center: [0, 0]}]\n")
    code, _, err = run_cli("execute", "--scenario", bad, "--out", tmp_path / "r.h5")
    assert code == 2 and "circles[0]" in err and err.strip().count("\n") == 0
    code, _, err = run_cli("execute", "--scenario", "slalom", "--policy", tmp_path / "nope.h5", "--out", tmp_path / "r.h5")
    assert code == 3 and "nope.h5 does not exist" in err
    code, _, err = run_cli("execute", "--scenario", "slalom", "--mpc", "--delay", "soon", "--out", tmp_path / "r.h5")
    assert code == 2 and "--delay" in err
    (tmp_path / "exists.h5").write_text("x")
    code, _, err = run_cli("execute", "--scenario", "slalom", "--out", tmp_path / "exists.h5")
    assert code == 2 and "--force" in err and (tmp_path / "exists.h5").read_text() == "x"


def need_artifacts(*paths: Path) -> None:
    """Skip unless the trained artifacts exist (tests/test_examples.py covers the chain on tiny ones)."""
    missing = [p.name for p in paths if not p.exists()]
    if missing:
        pytest.skip(f"{', '.join(missing)} not in {ART}: ship them or set GMMLOCO_TEST_ART")


@pytest.fixture(scope="module")
def mpc_run(tmp_path_factory):
    """A short MPC run of the slalom with the shipped policy and no-contact AR VAE (few iterations)."""
    need_artifacts(POLICY, VAE_NC, VAE_AR)
    from gmmloco_cli.app import main

    d = tmp_path_factory.mktemp("exec")
    out = d / "mpc.h5"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["-q", "execute", "--mpc", "--scenario", "slalom", "--duration", "2.5", "--iterations", "3",
                     "--delay", "7", "--policy", str(POLICY), "--vae", str(VAE_NC), "--out", str(out),
                     "--html", str(d / "mpc.html"), "--json"])
    return code, json.loads(buf.getvalue()), out


def test_execute_mpc_end_to_end(mpc_run):
    from gmmloco_cli.execute import JSON_KEYS
    from stages.execute.store import read_rollout

    code, res, out = mpc_run
    assert code == 0
    assert set(JSON_KEYS) <= set(res) and res["mode"] == "mpc" and res["goals_total"] == 6
    assert res["replans"] == 2 and abs(res["duration_s"] - 2.5) < 0.03
    r = read_rollout(out)
    n = len(r["robot"]["time"])
    assert r["robot"]["qpos"].shape == (n, 19) and r["reference"]["feet_pos"].shape == (n, 4, 3)
    assert list(r["replans"]["delay_steps"]) == [0, 7, 7]
    assert np.all(np.isfinite(r["errors"]["base_pos_err_m"]))
    assert Path(res["plot"]).stat().st_size > 10_000 and Path(res["errors_plot"]).exists()
    page = Path(res["html"]).read_text()  # the replay page (tests/test_replay.py opens one in Chromium)
    assert f'"frames":{n},' in page and '"count":3,' in page


def test_execute_plan_from_other_vae_fails(run_cli, tmp_path, mpc_run):
    plan = tmp_path / "plan.h5"
    code, _, err = run_cli("plan", "--scenario", "wall_gap", "--vae", VAE_AR, "--iterations", "2", "--horizon", "1",
                           "--out", plan)
    assert code == 0, err
    code, _, err = run_cli("execute", "--scenario", "wall_gap", "--plan", plan, "--vae", VAE_NC, "--policy", POLICY,
                           "--out", tmp_path / "r.h5")
    assert code == 3 and "planned with VAE" in err
    code, out, err = run_cli("execute", "--scenario", "wall_gap", "--plan", plan, "--policy", POLICY, "--out",
                             tmp_path / "r.h5", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["mode"] == "open_loop" and abs(res["duration_s"] - 1.0) < 0.03
    assert res["foothold_moves"] == 0  # counted in open loop too (no holes in this scene)


def test_render_video(tmp_path, mpc_run):
    from stages.execute.render import render_video
    from stages.execute.store import read_rollout

    r = read_rollout(mpc_run[2])
    model, _ = build_model(SceneSpec(obstacles=(Rect(0.0, 0.0, 0.5, 0.5),)))
    out = render_video(model, r["robot"]["qpos"][:6], tmp_path / "v.mp4", every=2, width=160, height=120,
                       plans=[r["replans"]["plan_base_pos"][0]] * 6)
    assert out.stat().st_size > 1000


def test_goal_sequence_counts_entries_not_steps():
    from stages.execute.run import goal_step

    def count(goals, path, reach=0.15):
        idx, inside, n = 0, False, 0
        for xy in path:
            idx, inside, hit = goal_step(goals, idx, inside, np.asarray(xy, float), reach)
            n += hit
        return n, idx

    near, far = (1.0, 0.0), (0.0, 0.0)
    assert count([(1.0, 0.0)], [far, near, near, near]) == (1, 0)  # one goal: staying there is one reach
    assert count([(1.0, 0.0)], [near, far, near]) == (2, 0)  # leaving and coming back counts again
    two = [(1.0, 0.0), (0.0, 0.0)]
    assert count(two, [(0.5, 0.0), near, near, (0.5, 0.0), far, far]) == (2, 0)  # both goals, then wrapped
    assert count(two, [far, (0.5, 0.0)]) == (0, 0)  # the second goal does not count before the first


def test_replan_on_goal(run_cli, tmp_path):
    """--replan-on-goal plans for the next goal at the step the active one is reached (here at once: the
    start lies inside the first goal's tolerance), instead of waiting for the 1 s replanning period."""
    need_artifacts(POLICY, VAE_NC)
    from stages.execute.store import read_rollout

    sc = tmp_path / "near.yaml"
    sc.write_text("name: Near\nhorizon_s: 2.0\nstart: {pose: standing, xy: [0.0, 0.0], yaw: 0.0}\n"
                  "goals: {sequence: [[0.4, 0.0], [3.0, 3.0]], reach_tolerance: 0.5}\n")
    steps = {}
    for flag in ([], ["--replan-on-goal"]):
        out = tmp_path / f"r{len(flag)}.h5"
        # replans with the first plan's samples and no polish: one compiled planner (the defaults are
        # test_execute_mpc_end_to_end's)
        code, stdout, err = run_cli("-q", "execute", "--mpc", "--scenario", sc, "--duration", "1.5", "--iterations", "2",
                                    "--delay", "7", "--policy", POLICY, "--vae", VAE_NC, "--out", out, "--json",
                                    "--set", "mpc.replan_samples=0", "--set", "mpc.polish_steps=0", *flag)
        assert code == 0, err
        res = json.loads(stdout)
        assert res["replan_on_goal"] is bool(flag) and res["goals_reached"] >= 1
        steps[bool(flag)] = list(read_rollout(out)["replans"]["step"])
    assert steps[False] == [0, 50]
    assert steps[True] == [0, 1, 51]  # replanned at the goal switch (step 1), then every 50 steps from its start


def test_rollout_report(mpc_run):
    """bench/rollout_report.py: contacts by body from replayed states, step contacts split plan/tracking."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("rollout_report", ROOT / "bench" / "rollout_report.py")
    rr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rr)
    scene = SceneSpec(obstacles=(Rect(0.3, 0.0, 0.2, 0.6),), step_obstacles=(Rect(1.0, 0.0, 0.2, 0.2),))
    q = np.array(C.STANDING_QPOS, float)
    far = q.copy()
    far[0] = -3.0
    hits = rr.collisions_by_body(scene, np.stack([q, far]))
    assert hits and sum(hits.values()) > 0  # the head is inside the box at the first state only
    assert rr.collisions_by_body(scene, far[None]) == {}
    feet = np.zeros((2, 4, 3))
    feet[:, 0, :2] = (1.0, 0.0)  # FL inside the hole at both steps
    ref = feet.copy()
    ref[1, 0, :2] = (1.5, 0.0)  # ... but the reference put it outside at the second
    sc = rr.step_contacts(scene, feet, np.ones((2, 4)), ref)
    assert sc == {"total": 2, "near": 2, "from_plan": 1, "from_tracking": 1, "by_foot": {"FL": 2, "FR": 0, "RL": 0, "RR": 0}}
    feet[1, 0, 2] = 0.03  # lifting off: within 1 cm of the floor (the label), not touching it
    sc = rr.step_contacts(scene, feet, np.ones((2, 4)), ref)
    assert sc["total"] == 1 and sc["near"] == 2 and sc["from_tracking"] == 0
    from stages.execute.store import read_rollout

    rep = rr.report(mpc_run[2])
    assert rep["scenario"] == "Slalom" and rep["step_contacts"] == {"total": 0}
    assert rep["collision_steps"] == int(np.sum(read_rollout(mpc_run[2])["errors"]["collisions"] > 0))


def test_default_output_names_stay_in_runs():
    from gmmloco_cli.execute import default_out

    for name in ("/tmp/x/pwned", "../../x", "a/../../b", "Slalom", "[/red]x"):
        p = default_out(name, "mpc")
        assert p.parent == Path("runs") and "/" not in p.name and ".." not in p.name and p.suffix == ".h5"


def test_execute_config_routes_keys_and_honours_the_scenario_mpc_section(tmp_path):
    from stages.errors import UsageError
    from stages.execute import stage
    from stages.plan.scenario import load_scenario, parse_scenario

    sc = load_scenario("slalom")
    cfg = stage.resolve_config(sc, mode="mpc", sets=["mpc.replan_steps=25", "weights.goal_pos_end=123", "seed=4"])
    ex, pl = cfg["execute"], cfg["plan"]
    assert ex["mpc"]["replan_steps"] == 25 and pl["weights"]["goal_pos_end"] == 123.0
    assert ex["seed"] == pl["seed"] == 4 and ex["duration_s"] == 45.0  # the scenario's mpc.duration_s
    assert pl["horizon_s"] == 2.0 and pl["iterations"] == 70  # MPC's horizon and iterations
    raw = {**sc.raw, "mpc": {"duration_s": 12.0, "replan_steps": 30}}
    ex = stage.resolve_config(parse_scenario(raw, "x"), mode="mpc")["execute"]
    assert ex["duration_s"] == 12.0 and ex["mpc"]["replan_steps"] == 30
    f = tmp_path / "c.yaml"
    f.write_text("mpc: {warm_start: false}\ntolerances: {obs_rect_tol: 0.3}\n")
    cfg = stage.resolve_config(sc, mode="mpc", config_file=f)
    assert cfg["execute"]["mpc"]["warm_start"] is False and cfg["plan"]["tolerances"]["obs_rect_tol"] == 0.3
    with pytest.raises(UsageError, match="mpc.replan_steps"):
        stage.resolve_config(sc, mode="mpc", sets=["mpc.replan_steps=0"])
    with pytest.raises(UsageError, match="unknown config key"):
        stage.resolve_config(sc, mode="mpc", sets=["mpc.replan=3"])
    pl = stage.resolve_config(sc, mode="mpc", sets=["mpc.polish_steps=7", "mpc.polish_lr=0.25"])["plan"]
    assert pl["polish"]["steps"] == 7 and pl["polish"]["lr"] == 0.25  # MPC's polish sets the plan's
    # MPC plans pay for climbing the path distance (mpc.rise_gain sets the plan's), open-loop plans do not
    assert pl["goal_distance"]["rise_gain"] == 5.0 and pl["goal_distance"]["rise_slack"] == 0.2
    assert stage.resolve_config(sc, mode="mpc", sets=["mpc.rise_gain=0"])["plan"]["goal_distance"]["rise_gain"] == 0.0
    assert stage.resolve_config(sc, mode="open_loop")["plan"]["goal_distance"]["rise_gain"] == 0.0
    for bad in ("mpc.rise_gain=-1", "mpc.rise_gain=nan"):
        with pytest.raises(UsageError, match="mpc.rise_gain"):
            stage.resolve_config(sc, mode="mpc", sets=[bad])
    for bad in ("mpc.polish_lr=0", "mpc.polish_lr=-1"):
        with pytest.raises(UsageError, match="mpc.polish_lr"):
            stage.resolve_config(sc, mode="mpc", sets=[bad])
    for bad in ("mpc.fallback_iterations=-1", "mpc.fallback_iterations=2.5"):
        with pytest.raises(UsageError, match="mpc.fallback_iterations"):
            stage.resolve_config(sc, mode="mpc", sets=[bad])
    for bad in ("mpc.context_clip=-1", "mpc.context_clip=nan"):
        with pytest.raises(UsageError, match="mpc.context_clip"):
            stage.resolve_config(sc, mode="mpc", sets=[bad])
    # the policy's xy error gain: auto = 3 for open-loop runs in scenes with holes, else 1 (as in training)
    gain = lambda scene, mode, sets=(): stage.resolve_config(scene, mode=mode, sets=list(sets))["execute"]["tracking"]["xy_err_gain"]
    holes = load_scenario("step_crosswalk")
    assert gain(sc, "open_loop") == 1.0 and gain(sc, "mpc") == 1.0 and gain(holes, "mpc") == 1.0
    assert gain(holes, "open_loop") == stage.XY_ERR_GAIN_HOLES == 3.0
    assert gain(sc, "mpc", ["tracking.xy_err_gain=2.5"]) == 2.5 and gain(holes, "open_loop", ["tracking.xy_err_gain=1"]) == 1.0
    # the plan's hole-margin term: the open-loop plan has it, an MPC plan only with mpc.hole_margin
    weight = lambda mode, sets=(): stage.resolve_config(holes, mode=mode, sets=list(sets))["plan"]["weights"]["step_obs_margin_feet"]
    assert weight("open_loop") == 1e4 and weight("mpc") == 0.0 and weight("mpc", ["mpc.hole_margin=true"]) == 1e4
    for bad in ("tracking.xy_err_gain=-1", "tracking.xy_err_gain=nan", "tracking.xy_err_gain=inf"):
        with pytest.raises(UsageError, match="tracking.xy_err_gain"):
            stage.resolve_config(sc, mode="open_loop", sets=[bad])
    # sizes that cannot fit in memory are refused before anything is built
    for bad, key in (("mpc.horizon_s=100", "mpc.horizon_s"), ("duration_s=1e12", "duration_s"),
                     ("mpc.horizon_s=0", "mpc.horizon_s")):
        with pytest.raises(UsageError, match=key) as e:
            stage.resolve_config(sc, mode="mpc", sets=[bad])
        assert "\n" not in str(e.value)


def test_a_one_goal_sequence_counts_as_visited_when_reached():
    """A single goal wraps to index 0 when reached, so visits come from the reach flags (the generated
    families' MPC scenes have one goal: their runs reached it and counted 0 of 1 before)."""
    from stages.execute.run import goal_visits

    t = np.arange(6) * 0.02
    assert goal_visits(np.zeros(6, int), t, 1, np.array([0, 0, 0, 1, 0, 0])) == (1, pytest.approx(0.06))
    assert goal_visits(np.zeros(6, int), t, 1, np.zeros(6)) == (0, None)
    # two goals: the flags and the index changes agree
    gi, hit = np.array([0, 0, 1, 1, 0, 0]), np.array([0, 0, 1, 0, 1, 0])
    assert goal_visits(gi, t, 2, hit) == goal_visits(gi, t, 2) == (2, pytest.approx(0.08))


def test_goals_read_as_visited_of_total_with_laps_and_the_wrap_around_named():
    """A slalom lap reaches its six goals and then, wrapped around, the first again: 7 reach events read
    "6/6, laps 1 (+1 wrap-around)" (they read "goals 7/6" before), in the metrics, the CLI table and eval."""
    from gmmloco_cli.execute import _for_table
    from stages.execute.metrics import goal_laps, goals_text
    from stages.execute.run import compute_metrics

    assert [goal_laps(r, 6) for r in (0, 4, 6, 7, 12, 13)] == [(0, 0), (0, 0), (1, 0), (1, 1), (2, 0), (2, 1)]
    assert goal_laps(3, 1) == (3, 0) and goal_laps(2, 0) == (0, 0)
    scene = SceneSpec(goals=tuple((float(i), 0.0) for i in range(6)))
    T = 3
    log = {"time": np.arange(T) * C.CONTROL_DT, "base_pos": np.tile([0.0, 0.0, 0.3], (T, 1)),
           "base_quat": np.tile([1.0, 0, 0, 0], (T, 1)), "feet_pos": np.zeros((T, 4, 3)), "ref_base_pos": np.tile([0.0, 0.0, 0.3], (T, 1)),
           "ref_base_rpy": np.zeros((T, 3)), "ref_feet_pos": np.zeros((T, 4, 3)), "contact": np.ones((T, 4)),
           "ref_contact": np.ones((T, 4)), "goal_index": np.array([0, 1, 2]), "collisions": np.zeros(T)}
    m = compute_metrics(log, [], scene, "mpc", 1.0, 7, "slalom")
    assert (m["goals_reached"], m["laps"], m["wrap_around_goals"]) == (7, 1, 1)
    m["goals_visited"] = 6  # (this short log moved the index twice; the counters come from the reaches)
    assert goals_text(m) == "6/6, laps 1 (+1 wrap-around)"
    assert goals_text({"goals_visited": 4, "goals_total": 6, "goals_reached": 4}) == "4/6, laps 0"
    # records written before laps existed: from goals_reached
    assert goals_text({"goals_visited": 6, "goals_total": 6, "goals_reached": 13}) == "6/6, laps 2 (+1 wrap-around)"
    assert goals_text({"goals_visited": 0, "goals_total": 0, "goals_reached": 0}) == "no goals"
    row = _for_table({"scenario": "slalom", "mode": "mpc", **{k: m[k] for k in ("goals_visited", "goals_total", "laps",
                                                                                "wrap_around_goals", "goals_reached")}})
    assert list(row) == ["goals", "scenario", "mode"] and row["goals"] == "6/6, laps 1 (+1 wrap-around)"
