"""Moving obstacles (issue 41): the motion schema and its errors, positions over time, the planner's view
(velocities and the start time in the Task; the goal field on the static obstacles), the simulated mocap
obstacles and their collisions, the rollout/replay/plot round trip, and the random_crossing family."""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stages.errors import UsageError
from stages.motion import Motion
from stages.plan import scenario as S

ROOT = Path(__file__).resolve().parents[1]
ART = Path(os.environ.get("GMMLOCO_TEST_ART", ROOT / "artifacts"))
POLICY = ART / "policy.h5"


def scene(obstacles, **more):
    return S.parse_scenario({"name": "m", "goals": {"end": [2.0, 0.0]}, "obstacles": obstacles, **more}, "m.yaml")


def circle(motion=None, center=(1.0, 1.0), radius=0.2):
    c = {"radius": radius} | ({"center": list(center)} if center is not None else {})
    return {"circles": [c | ({"motion": motion} if motion is not None else {})]}


# ----------------------------------------------------------------------------------------------
# schema
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("obstacles,field,says", [
    (circle({"velocity": [3.0, 1.0]}), "obstacles.circles[0].motion.velocity", "faster than 3 m/s"),
    (circle({"velocity": [float("nan"), 0.0]}), "obstacles.circles[0].motion.velocity[0]", "finite"),
    (circle({"velocity": [1.0]}), "obstacles.circles[0].motion.velocity", "a list of 2"),
    (circle({"velocity": [1.0, 0.0], "loop": True}), "obstacles.circles[0].motion.loop", "waypoints only"),
    (circle({}), "obstacles.circles[0].motion", "exactly one of 'velocity'"),
    (circle({"speed": 1}), "obstacles.circles[0].motion.speed", "not a known key"),
    (circle({"waypoints": [[0, 1, 1], [2, 1, -1]]}), "obstacles.circles[0].center", "drop 'center'"),
    (circle({"waypoints": [[0, 1, 1]]}, None), "obstacles.circles[0].motion.waypoints", "2 to 1000 waypoints"),
    (circle({"waypoints": [[1, 1, 1], [1, 1, -1]]}, None), "obstacles.circles[0].motion.waypoints[1]", "times must increase"),
    (circle({"waypoints": [[0, 0, 0], [1, 5, 0]]}, None), "obstacles.circles[0].motion.waypoints[1]", "at 5 m/s"),
    (circle({"waypoints": [[-1, 0, 0], [1, 1, 0]]}, None), "obstacles.circles[0].motion.waypoints[0][0]", ">= 0"),
    (circle({"waypoints": [[0, 0, 0], [1, "x", 0]]}, None), "obstacles.circles[0].motion.waypoints[1][1]", "finite"),
    (circle({"waypoints": [[0, 0, 0], [1, 1]]}, None), "obstacles.circles[0].motion.waypoints[1]", "[t, x, y]"),
    (circle({"waypoints": [[0, 0, 0], [2, 1, 0]], "loop": True}, None), "obstacles.circles[0].motion.loop", "closed path"),
    (circle({"waypoints": [[0, 0, 0], [2, 1, 0]], "loop": "yes"}, None), "obstacles.circles[0].motion.loop", "true or false"),
    ({"rectangles": [{"motion": {"waypoints": [[0, 0, 0], [2, 1, 0]]}}]}, "obstacles.rectangles[0]", "needs 'size'"),
])
def test_motion_errors_are_one_line_and_name_the_key(obstacles, field, says):
    with pytest.raises(UsageError) as e:
        scene(obstacles)
    msg = str(e.value)
    assert msg.startswith(f"scenario m.yaml: '{field}'") and says in msg and "\n" not in msg, msg


def test_holes_do_not_move():
    with pytest.raises(UsageError, match=r"'step_obstacles.circles\[0\].motion' is not allowed: holes"):
        scene({}, step_obstacles=circle({"velocity": [0.0, 1.0]}))


def test_motions_parse_and_move():
    sc = scene({"circles": [{"center": [1.0, 1.0], "radius": 0.2, "motion": {"velocity": [0.0, -0.5]}},
                            {"center": [3.0, 3.0], "radius": 0.1}],
                "rectangles": [{"size": [0.2, 0.4], "yaw": 0.3,
                                "motion": {"waypoints": [[1.0, 0.0, 2.0], [3.0, 2.0, 2.0], [5.0, 0.0, 2.0]], "loop": True}}]})
    (cv, cs), (rw,) = sc.motions
    assert sc.moving and cs is None and cv == Motion(velocity=(0.0, -0.5))
    assert sc.rectangles[0][0] == (0.0, 2.0)  # the t = 0 position of a waypoint motion is its centre
    np.testing.assert_allclose(cv.position((1.0, 1.0), [0.0, 2.0]), [[1.0, 1.0], [1.0, 0.0]])
    # waypoints: held before the first time, linear between, looping with the last time's period (5 s)
    np.testing.assert_allclose(rw.position(None, [0.5, 2.0, 3.0, 4.5, 7.0, 8.0]),
                               [[0, 2], [1, 2], [2, 2], [0.5, 2], [1, 2], [2, 2]], atol=1e-12)
    np.testing.assert_allclose(rw.velocity_at(2.0), [1.0, 0.0])
    np.testing.assert_allclose(rw.velocity_at(4.0), [-1.0, 0.0])
    np.testing.assert_allclose(rw.velocity_at(0.5), [0.0, 0.0])  # still before the first waypoint
    c, v = rw.linearised(None, 7.5)  # at 7.5 s = 2.5 s into the loop: (1.5, 2) moving +x at 1 m/s
    np.testing.assert_allclose(c + v * 7.5, [1.5, 2.0]) and np.testing.assert_allclose(v, [1.0, 0.0])
    once = Motion(waypoints=((0.0, 0.0, 0.0), (1.0, 1.0, 0.0)))
    np.testing.assert_allclose(once.position(None, 9.0), [1.0, 0.0]) and np.testing.assert_allclose(once.velocity_at(9.0), 0.0)
    assert Motion.from_raw(rw.raw()) == rw and Motion.from_raw(cv.raw()) == cv
    assert sc.static_only().circles == (((3.0, 3.0), 0.1),) and not sc.static_only().rectangles


def test_moving_obstacles_may_cross_a_goal_but_not_start_on_the_robot():
    S.check_scene(scene(circle({"velocity": [0.0, 1.0]}, (2.0, 0.0))))  # over the goal at t = 0: it moves on
    with pytest.raises(UsageError, match="goals.end"):
        S.check_scene(scene(circle(None, (2.0, 0.0))))
    with pytest.raises(UsageError, match="start.xy"):
        S.check_scene(scene(circle({"velocity": [0.0, 1.0]}, (0.0, 0.0))))


def test_the_fingerprint_tells_a_moving_scene_from_its_frozen_twin():
    moving, frozen = scene(circle({"velocity": [0.0, 1.0]})), scene(circle())
    assert S.scene_fingerprint(moving) != S.scene_fingerprint(frozen)
    assert S.scene_fingerprint(frozen) == S.scene_fingerprint(scene(circle()))


# ----------------------------------------------------------------------------------------------
# the planner's view
# ----------------------------------------------------------------------------------------------


def test_the_task_linearises_motions_at_the_plan_start_and_fields_see_static_obstacles_only():
    from stages.plan.planner import build_task
    from stages.plan.stage import default_config

    obstacles = {"circles": [{"radius": 0.2, "motion": {"waypoints": [[0.0, 1.0, -1.0], [2.0, 1.0, 1.0]]}},
                             {"center": [0.5, 0.5], "radius": 0.2, "motion": {"velocity": [0.3, 0.0]}}],
                 "rectangles": [{"center": [1.0, -0.6], "size": [0.2, 0.6]}]}
    sc = scene(obstacles, goal_distance={"metric": "geodesic"})
    cfg = default_config()
    task = build_task(sc, cfg, 10, t0=1.5)
    obs = task.obstacles
    assert float(task.t0) == 1.5
    # where the planner puts them at t0: the motions' positions then, and their velocities there
    np.testing.assert_allclose(obs.circle_center[:2] + 1.5 * obs.circle_velocity[:2], [[1.0, 0.5], [0.95, 0.5]], atol=1e-6)
    np.testing.assert_allclose(obs.circle_velocity[:2], [[0.0, 1.0], [0.3, 0.0]], atol=1e-6)
    assert np.all(obs.circle_velocity[2:] == 0) and np.all(obs.rect_velocity == 0)  # static shapes and padding
    # the path distance is that of the static box alone
    static = build_task(sc.static_only(), cfg, 10)
    np.testing.assert_array_equal(task.goal_field.values, static.goal_field.values)
    assert float(static.t0) == 0.0 and np.all(static.obstacles.circle_velocity == 0)


def test_static_and_moving_scenes_share_one_compiled_planner():
    import jax

    from stages.plan.planner import Planner, PlannerSpec, build_task
    from stages.plan.stage import default_config
    from stages.plan.start import make_start
    from stages.plan.testing import untrained_model

    model = untrained_model("autoregressive", size="tiny", seed=1)
    planner = Planner(model, PlannerSpec(horizon_steps=10, iterations=2))
    start, _ = make_start("standing", (0.0, 0.0), 0.0)
    cfg = default_config()
    sig = lambda sc, t0=0.0: planner._signature(planner._prepare(start, build_task(sc, cfg, 10, t0=t0),  # noqa: E731
                                                                 jax.random.PRNGKey(0)))
    assert sig(scene(circle())) == sig(scene(circle({"velocity": [0.0, 1.0]})), 2.0)


# ----------------------------------------------------------------------------------------------
# the simulation
# ----------------------------------------------------------------------------------------------


def need_policy():
    if not POLICY.exists():
        pytest.skip(f"{POLICY} is not there: ship it or set GMMLOCO_TEST_ART")


def _standing_plan(T=100):
    from stages.plan.start import standing_history

    h = standing_history(T)
    from stages.robot.representation import AbsTrajectory

    return SimpleNamespace(best_abs=AbsTrajectory(*(np.asarray(a, float) for a in h)), best_reward=0.0,
                           best_rel=np.zeros((T, 22)), best_z=np.zeros(8),
                           violations={"obstacle_violation_steps": 0, "step_obstacle_violation_steps": 0})


class StandingPlanner:
    """Plans to stand still; records the requests."""

    def __init__(self):
        self.requests = []

    def compile(self, start, goal):
        return 0.0

    def plan(self, request):
        self.requests.append(request)
        return _standing_plan(), 0.01, False


def test_a_moving_obstacle_is_a_mocap_body_that_walks_into_the_standing_robot(tmp_path):
    """A 1 s MPC run (a planner that stands still): the mocap obstacle follows its motion at the simulated
    time, the robot collides with it once it arrives (not before), the metrics measure the distance to it
    where it was, the replans start from the right times, and the rollout / replay page / plot carry it."""
    need_policy()
    from stages.artifact import make_manifest
    from stages.execute import stage
    from stages.execute.mpc import MpcSettings, run_mpc
    from stages.execute.plots import top_view
    from stages.execute.replay import scene_data
    from stages.execute.scene import mocap_ids
    from stages.execute.store import read_rollout, write_rollout
    from stages.plan.start import make_start
    from stages.policy.store import load_policy

    # a circle of 0.2 m moving at 1 m/s towards the robot's flank: its edge reaches the base box
    # (y = -0.16) at 0.44 s
    sc = S.check_scene(scene(circle({"velocity": [0.0, 1.0]}, (0.0, -0.8))))
    cfg = stage.default_config() | {"duration_s": 1.0}
    start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
    planner = StandingPlanner()
    out = run_mpc(load_policy(POLICY), sc, start, planner, MpcSettings(horizon_steps=100, replan_steps=10, delay=3,
                                                                       predict_start=True), cfg)
    # every replan asks for its start step's time: predicted 3 steps ahead of the step it started at
    assert [(r.step, r.start_step) for r in planner.requests] == [(0, 0)] + [(k, k + 3) for k in range(10, 50, 10)]
    hits = np.asarray(out.log["collisions"])
    t = np.asarray(out.log["time"])
    assert hits[t < 0.3].sum() == 0 and hits[t > 0.5].sum() > 0 and out.metrics["collisions"] >= 1
    assert out.metrics["min_base_obstacle_distance_m"] < 0.1
    ids = mocap_ids(out.model, out.scene)
    assert len(ids) == 1 and out.model.body("obstacle_0_body").mocapid[0] == ids[0]
    # the rollout keeps the motion; the page has the obstacle's centre at every frame
    path = write_rollout(tmp_path / "r.h5", out, make_manifest("rollout", config={}, seed=0), sc.raw)
    back = read_rollout(path)["scene"]
    assert back.obstacles[0].motion == Motion(velocity=(0.0, 1.0)) and back.moving == [0]
    data = scene_data(back, t)
    assert data["moving"]["index"] == [0] and data["moving"]["xy"]["shape"] == [len(t), 1, 2]
    json.dumps(data)
    png = top_view(tmp_path / "top.png", back, out.log["base_pos"][:, :2], out.log["ref_base_pos"][:, :2], time_s=t)
    assert png.stat().st_size > 10_000


def test_the_sim_places_mocap_obstacles_at_the_simulated_time():
    need_policy()
    import mujoco

    from stages.execute import stage
    from stages.execute.run import Sim, reference_from_plan, scene_from_scenario, start_qpos
    from stages.plan.start import make_start
    from stages.policy.store import load_policy

    sc = scene({"circles": [{"radius": 0.1, "motion": {"waypoints": [[0.0, 2.0, 2.0], [0.2, 2.0, 2.4]], "loop": False}}],
                "rectangles": [{"center": [-2.0, 0.0], "size": [0.2, 0.2], "motion": {"velocity": [0.5, 0.0]}},
                               {"center": [3.0, -3.0], "size": [0.2, 0.2]}]})
    sim = Sim(load_policy(POLICY), scene_from_scenario(sc), stage.default_config(), 0.15)
    start, _ = make_start("standing", (0.0, 0.0), 0.0)
    sim.reset(reference_from_plan(start, _standing_plan().best_abs), start_qpos(start))
    for _ in range(10):
        sim.step()
    data = sim.runner.data
    last = float(data.time) - float(sim.model.opt.timestep)  # placed before the last physics step
    assert float(data.time) == pytest.approx(0.2)
    np.testing.assert_allclose(data.mocap_pos[:, :2], [[2.0, 2.0 + 2.0 * last], [-2.0 + 0.5 * last, 0.0]], atol=1e-9)
    static = sim.model.geom("obstacle_2")
    assert sim.model.body(static.bodyid[0]).id == 0 and np.allclose(static.pos[:2], [3.0, -3.0])  # static: a world geom
    mujoco.mj_forward(sim.model, data)
    np.testing.assert_allclose(data.geom_xpos[sim.model.geom("obstacle_1").id, :2], data.mocap_pos[1, :2])


# ----------------------------------------------------------------------------------------------
# the random_crossing family
# ----------------------------------------------------------------------------------------------


def test_random_crossing_is_feasible_and_crosses_the_path_for_seeds_0_to_50():
    from stages.eval import families as F

    p = F.resolve_params("random_crossing")
    counts = set()
    for seed in range(51):
        raw = F.generate("random_crossing", seed, mode="mpc")
        sc = S.check_scene(S.parse_scenario(raw, f"seed {seed}"))
        n = len(sc.circles) + len(sc.rectangles)
        counts.add(n)
        assert 1 <= n <= 4 and all(m is not None for ms in sc.motions for m in ms), seed
        assert len(sc.goal_sequence) == 1 and 2.0 - 1e-3 <= np.hypot(*sc.goal_sequence[0]) <= 3.0 + 1e-3
        assert all(0.2 - 1e-3 <= m.max_speed() <= 0.8 + 1e-3 for ms in sc.motions for m in ms)
        assert F.crossing_problems(sc, p) == [] and F.check(sc, p, holes=False) == []
        assert sc.mpc["replan_steps"] == 25 and raw["weights"]["goal_pos_end"] == 9600  # MPC sections of crosswalk
    assert counts == {1, 2, 3, 4}
    # the rule holds: the nominal walk keeps its clearance (a slower walk is refused for seed 0's scene)
    sc = S.parse_scenario(F.generate("random_crossing", 0))
    assert F.crossing_problems(sc, p) == []
    assert any("nominal walk" in w for w in F.crossing_problems(sc, p | {"clearance": 5.0}))


def test_frozen_crossing_has_the_same_obstacles_standing_where_they_are_at_t0():
    from stages.eval import families as F

    for seed in (0, 7, 33):
        moving = S.parse_scenario(F.generate("random_crossing", seed))
        frozen = S.parse_scenario(F.generate("random_crossing", seed, {"frozen": "true"}))
        assert not frozen.moving and moving.moving
        assert frozen.circles == moving.circles and frozen.rectangles == moving.rectangles
        assert frozen.goal_sequence == moving.goal_sequence and "frozen" in frozen.description
    with pytest.raises(UsageError, match="frozen must be true or false"):
        F.resolve_params("random_crossing", {"frozen": "maybe"})


def test_a_written_crossing_scene_round_trips(tmp_path):
    from stages.eval import jobs as J
    from stages.execute import stage as execute_stage

    t = J.resolve_target("random_crossing", ["crossers_min=3"])
    [job] = J.expand(t, [5], mode="mpc")
    path = J.write_scene(job, tmp_path, t.stem, mode="mpc")
    sc = S.load_scenario(path)
    assert sc.raw == job.scenario and sc.moving and len(sc.circles) + len(sc.rectangles) >= 3
    assert S.scene_fingerprint(sc) == S.scene_fingerprint(S.parse_scenario(job.scenario))
    assert execute_stage.resolve_config(sc, mode="mpc")["execute"]["mpc"]["replan_steps"] == 25


def test_the_video_draws_a_moving_obstacle_where_it_is_at_each_frame(tmp_path, monkeypatch):
    """The robot stands still and the camera with it: only the moving obstacle changes the picture
    between the first and last frame (0.6 s apart, 1.2 m); the same obstacle standing still does not."""
    import mediapy

    from stages.execute.render import render_video
    from stages.execute.run import scene_from_scenario
    from stages.execute.scene import build_model
    from stages.robot import constants as C

    written = {}

    def write_video(path, frames, fps):  # the rendered frames, as they would be encoded
        written["frames"] = np.asarray(frames, float)
        Path(path).write_bytes(b"video")

    monkeypatch.setattr(mediapy, "write_video", write_video)
    qpos = np.tile(C.STANDING_QPOS, (7, 1))
    change = {}
    for name, motion in (("moving", {"velocity": [0.0, 2.0]}), ("static", None)):
        spec = scene_from_scenario(scene(circle(motion, (0.6, -0.6))))
        model, _ = build_model(spec)
        render_video(model, qpos, tmp_path / f"{name}.mp4", every=6, width=160, height=120, scene=spec,
                     time_s=np.arange(7) * 0.1)
        video = written["frames"]
        assert len(video) == 2
        change[name] = float(np.abs(video[1] - video[0]).mean())
    assert change["moving"] > 1.0 and change["moving"] > 20 * change["static"], change
