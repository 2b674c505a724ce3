"""eval jobs (seeds, targets, per-seed scenes, written scenes) and the aggregate maths."""

import math

import numpy as np
import pytest

from stages.errors import UsageError
from stages.eval import aggregate as A
from stages.eval import jobs as J
from stages.plan import scenario as S
from stages.plan.start import sample_cases


def test_parse_seeds():
    assert J.parse_seeds("0-4", None) == [0, 1, 2, 3, 4]
    assert J.parse_seeds("3, 0-1,10-11", None) == [0, 1, 3, 10, 11]
    assert J.parse_seeds(None, 3) == [0, 1, 2] and J.parse_seeds(None, None) == list(range(10))
    for text, msg in (("5-3", "empty range"), ("a-b", "ranges like"), ("-1", "ranges like"), ("", "ranges like")):
        with pytest.raises(UsageError, match=msg):
            J.parse_seeds(text, None)
    with pytest.raises(UsageError, match="--num must be at least 1"):
        J.parse_seeds(None, 0)
    with pytest.raises(UsageError, match="not both"):
        J.parse_seeds("0-1", 2)


def test_resolve_target():
    t = J.resolve_target("random_holes", ["strips_max=2"])
    assert t.kind == "family" and t.params["strips_max"] == 2 and t.identity()["family"] == "random_holes"
    t = J.resolve_target("Slalom")
    assert t.kind == "scenario" and t.stem == "slalom" and t.scenario.name == "Slalom"
    with pytest.raises(UsageError, match="unknown scenario or family 'random_foo'; families: random_obstacles"):
        J.resolve_target("random_foo")
    with pytest.raises(UsageError, match="does not exist"):
        J.resolve_target("missing.yaml")


def test_sampled_scenario_draws_one_scene_per_seed_like_plan_eval():
    t = J.resolve_target("wall_gap")
    jobs = J.expand(t, [0, 1, 5], mode="open_loop")
    assert [j.seed for j in jobs] == [0, 1, 5] and len({j.key for j in jobs}) == 3
    # the draw plan --eval 1 --eval-goals 1 --seed 5 makes first: start.sample, then goals.sample
    rng = np.random.default_rng(5)
    want = S.sample_goals(S.sample_start(t.scenario, rng), rng)
    got = S.parse_scenario(jobs[2].scenario)
    assert got.start_xy == want.start_xy and got.goal_end == want.goal_end and got.start_yaw == want.start_yaw
    assert "sample" not in jobs[2].scenario["start"] and "sample" not in jobs[2].scenario["goals"]
    assert got.rectangles == t.scenario.rectangles and jobs[2].start == "standing"
    # a sequence sample (MPC) and a file without samples (the same scene for every seed)
    seq = S.parse_scenario(J.expand(J.resolve_target("two_goal_mpc"), [3], mode="mpc")[0].scenario)
    assert len(seq.goal_sequence) == 2 and seq.goal_sequence != S.load_scenario("two_goal_mpc").goal_sequence
    fixed = J.expand(J.resolve_target("slalom"), [0, 1], mode="mpc")
    assert fixed[0].scenario == fixed[1].scenario and fixed[0].key != fixed[1].key
    with pytest.raises(UsageError, match="seed range is empty"):
        J.expand(t, [], mode="open_loop")


def test_dataset_starts_use_the_plan_eval_draws(synthetic_dataset):
    sc = S.load_scenario("wall_gap")
    jobs = J.expand(J.resolve_target("wall_gap"), [2], mode="open_loop", start="dataset", dataset=synthetic_dataset)
    [(spec, want)] = sample_cases(sc, np.random.default_rng(2), starts=1, goals=1, dataset_path=synthetic_dataset)
    assert jobs[0].start == spec and spec.startswith("dataset:")
    assert S.parse_scenario(jobs[0].scenario).goal_end == want.goal_end
    [fam] = J.expand(J.resolve_target("random_holes"), [2], mode="open_loop", start="dataset", dataset=synthetic_dataset)
    assert fam.start == spec  # the same dataset draw for the seed, placed at the generated scene's start


def test_written_scene_replays(tmp_path):
    t = J.resolve_target("random_mixed")
    [job] = J.expand(t, [4], mode="mpc")
    path = J.write_scene(job, tmp_path, t.stem, mode="mpc", replay_args="--delay 15")
    text = path.read_text()
    assert path.name == "random_mixed-seed004.yaml"
    assert f"gmmloco execute --mpc --scenario {path} --seed 4 --delay 15" in text.splitlines()[1]
    sc = S.load_scenario(path)
    assert sc.raw == job.scenario and sc.goal_sequence and sc.mpc["duration_s"] > 5
    from stages.execute import stage as execute_stage
    from stages.plan import stage as plan_stage

    cfg = execute_stage.resolve_config(sc, mode="mpc", options={"seed": 4})  # as execute --mpc --scenario FILE
    assert cfg["execute"]["duration_s"] == sc.mpc["duration_s"] and cfg["plan"]["weights"]["goal_pos_end"] == 9600
    assert plan_stage.resolve_config(sc, "autoregressive")["horizon_s"] == 6.0  # as plan --scenario FILE
    with pytest.raises(UsageError, match="--force"):
        J.write_scene(job, tmp_path, t.stem, mode="mpc")


def test_wilson_interval_known_values():
    # 8 of 10 at 95 %: p = 0.8, z^2 = 3.8415; centre (0.8 + 0.19207) / 1.38415 = 0.71681,
    # half width 1.96 * sqrt(0.016 + 0.009604) / 1.38415 = 0.22657 -> (0.4902, 0.9434)
    lo, hi = A.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9434, abs=1e-4)
    lo, hi = A.wilson_interval(0, 10)  # z^2 / (n + z^2) = 3.8415 / 13.8415
    assert lo == 0.0 and hi == pytest.approx(3.8415 / 13.8415, abs=1e-4)
    lo, hi = A.wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(10 / 13.8415, abs=1e-4)
    assert A.wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = A.wilson_interval(50, 100)  # symmetric about 1/2
    assert lo + hi == pytest.approx(1.0) and hi - lo == pytest.approx(2 * 1.96 * math.sqrt(0.25 / 100 + 3.8415 / 40000) / 1.038415, abs=1e-4)


def _m(**kw):
    base = {"goals_total": 2, "goals_visited": 2, "goals_reached": 3, "fell": False, "collision_steps": 0,
            "step_obstacle_contacts": 0, "final_goal_error_m": 0.1, "time_all_goals_s": 10.0, "duration_s": 20.0,
            "wall_seconds": 40.0, "realtime_factor": 0.5, "plan_seconds": [1.0, 2.0]}
    return base | kw


def test_failures_and_summary():
    assert A.failures(_m(), "mpc", 0.15) == []
    assert A.failures(_m(goals_visited=1, fell=True, collision_steps=3, step_obstacle_contacts=7), "mpc", 0.15) == [
        "goals 1/2", "fell", "collision 3 steps", "holes 7 foot-steps"]
    # open loop: the goals before the end must be passed in order, the end is judged where the run ends
    assert A.failures(_m(goals_visited=1, goals_before_end=1), "open_loop", 0.15) == []
    assert A.failures(_m(goals_visited=0, goals_before_end=1), "open_loop", 0.15) == ["goals 0/1 before the end"]
    assert A.failures(_m(goals_total=6, goals_visited=0, goals_before_end=0), "open_loop", 0.15) == []  # a sequence
    assert A.failures(_m(goals_visited=0), "open_loop", 0.15) == []  # a record without the count
    assert A.failures(_m(final_goal_error_m=0.2), "open_loop", 0.15) == ["end 0.20 m from the goal"]
    assert A.failures(_m(final_goal_error_m=None), "open_loop", 0.15) == ["end: no goal"]
    # where the plan itself ended, when the record has it: short by the plan or by the tracking
    assert A.failures(_m(final_goal_error_m=0.3, reference_goal_error_m=0.25), "open_loop", 0.15) == [
        "end 0.30 m from the goal (plan 0.25 m)"]
    ms = [_m(), _m(goals_visited=1, time_all_goals_s=None, plan_seconds=[3.0, 4.0, 5.0]),
          _m(fell=True, collision_steps=2, wall_seconds=20.0, realtime_factor=1.0), _m(step_obstacle_contacts=4)]
    recs = [{"seed": s, "metrics": m, "failures": A.failures(m, "mpc", 0.15)} for s, m in zip((3, 0, 2, 1), ms, strict=True)]
    for r in recs:
        r["success"] = not r["failures"]
    agg = A.summarise(recs, "mpc")
    assert agg["runs"] == 4 and agg["successes"] == 1 and agg["success_rate"] == 0.25
    assert agg["success_ci95"] == list(A.wilson_interval(1, 4))
    assert agg["fall_rate"] == 0.25 and agg["collision_rate"] == 0.25 and agg["hole_contact_rate"] == 0.25
    assert agg["mean_goals_visited"] == 1.75 and agg["mean_collision_steps"] == 0.5 and agg["mean_hole_contacts"] == 1.0
    assert agg["time_to_complete_s"] == {"runs": 3, "mean": 10.0, "median": 10.0, "max": 10.0}
    # plans 1, 2, 3, 4, 5, 1, 2, 1, 2: median 2; p95 at rank 0.95 * 8 = 7.6 of the sorted list -> 4 + 0.6 * 1
    assert agg["plans"] == 9 and agg["plan_seconds_p50"] == 2.0 and agg["plan_seconds_p95"] == pytest.approx(4.6)
    # replans: each run's first plan left out -> 2, 4, 5, 2, 2: median 2; p95 at rank 3.8 -> 4 + 0.8 * 1
    assert agg["replan_seconds_p50"] == 2.0 and agg["replan_seconds_p95"] == pytest.approx(4.8)
    assert A.summarise(recs, "open_loop")["replan_seconds_p50"] is None
    assert agg["realtime_factor_total"] == pytest.approx(80.0 / 140.0) and agg["realtime_factor_mean"] == 0.625
    assert agg["failure_kinds"] == {"collision": 1, "fell": 1, "goals": 1, "holes": 1}
    assert agg["seeds"] == [0, 1, 2, 3] and agg["failed_seeds"] == [0, 1, 2]
    assert agg["mean_delay_steps"] is None  # records without delays (open loop, or written before they were kept)
    for r, (mean, mx, missed) in zip(recs, ((15.0, 15, 0), (40.0, 55, 2), (48.0, 50, 0), (45.0, 49, 1)), strict=True):
        r["metrics"].update(mean_delay_steps=mean, max_delay_steps=mx, missed_replans=missed)
    agg = A.summarise(recs, "mpc")
    assert agg["mean_delay_steps"] == 37.0 and agg["max_delay_steps"] == 55 and agg["missed_replans"] == 0.75


def test_open_loop_goals_before_the_end():
    assert S.load_scenario("two_goal").goals_before_end == 1  # mid, then end
    assert S.load_scenario("wall_gap").goals_before_end == 0
    assert S.load_scenario("slalom").goals_before_end == 0  # a sequence: one plan goes to its first goal
