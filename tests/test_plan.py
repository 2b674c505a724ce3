"""The jitted planner and ``gmmloco plan`` end to end on untrained (randomly initialised) VAEs.

Untrained VAEs make meaningless motions, so these tests check mechanics: one compilation for changing
weights / goals / obstacles / start states, the best sample is what the rewards say, the optimisation
improves the reward, the artifact, JSON, PNG, errors and --eval.
"""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from stages.plan import stage
from stages.plan.planner import Planner, build_task, goals_missed, select_feasible
from stages.plan.rewards import total_reward, violations
from stages.plan.scenario import load_scenario, parse_scenario
from stages.plan.start import make_start
from stages.plan.testing import untrained_model, write_untrained_vae
from stages.robot.representation import AbsTrajectory

JSON_KEYS = ("scenario", "vae", "horizon_s", "iterations", "plan_seconds", "iterations_per_second", "best_reward",
             "goal_error_m", "obstacle_violation_steps", "step_obstacle_violation_steps", "start_mismatch",
             "component_weights")


@pytest.fixture(scope="module")
def ar_model():
    return untrained_model("autoregressive", size="tiny", seed=1)


def test_planner_compiles_once_for_new_weights_goals_obstacles_and_starts(ar_model):
    sc = load_scenario("wall_gap")
    cfg = stage.resolve_config(sc, "autoregressive", options={"horizon_s": 0.8, "iterations": 12, "components": 3,
                                                               "samples": 8})
    T = stage.horizon_steps(cfg)
    planner = Planner(ar_model, stage.planner_spec(cfg, "autoregressive", T))
    start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
    task = build_task(sc, cfg, T)
    res, _ = planner.plan(start, task, jax.random.PRNGKey(0))
    assert planner.num_compilations == 1

    # the returned plan is the component the selection rule (default: feasible) picks from the final
    # samples' exact violations and rewards, and its reward is what the rewards say
    s32, t32 = jax.tree.map(np.float32, start), jax.tree.map(np.float32, task)
    d = planner.decode(res.best_z, s32)
    value, terms = total_reward(d, start, t32, planner.spec.reward)
    assert float(value) == pytest.approx(float(res.best_reward), rel=1e-4)
    assert float(sum(terms.values())) == pytest.approx(float(sum(res.best_terms.values())), rel=1e-4)
    comp_v = [violations(planner.decode(z, s32), t32) for z in res.component_z]
    steps = np.array([int(v["obstacle_violation_steps"]) + int(v["step_obstacle_violation_steps"]) for v in comp_v])
    missed = np.array([int(goals_missed(planner.decode(z, s32).abs, t32, planner.spec.select_reach)) for z in res.component_z])
    assert planner.spec.select_reach == pytest.approx(0.1)
    k = int(select_feasible(np.asarray(res.component_reward), steps, planner.spec.select_band, missed,
                            planner.spec.select_clean_band))
    assert planner.spec.select == "feasible" and float(res.best_reward) == pytest.approx(float(res.component_reward[k]), rel=1e-6)
    assert int(res.violations["obstacle_violation_steps"]) + int(res.violations["step_obstacle_violation_steps"]) == steps[k]
    np.testing.assert_allclose(res.best_abs.base_pos, d.abs.base_pos, atol=1e-5)
    assert res.best_rel.shape == (T, 22) and res.component_abs.base_pos.shape == (3, T, 3)
    assert res.trace["elbo"].shape == (12,) and res.trace["log_weights"].shape == (12, 3)
    assert res.trace["max_log_density"][-1] > res.trace["max_log_density"][0]  # it optimises

    # runtime inputs: weights, goals, obstacle positions, the start state and the key
    weights = dict(task.weights, goal_pos_end=np.float32(5e4))
    moved = sc.with_goals(end=(-1.0, 0.4))
    task2 = build_task(moved, cfg, T, capacities={"obstacles": task.obstacles.capacity,
                                                  "step_obstacles": task.step_obstacles.capacity}).replace(weights=weights)
    task2 = task2.replace(obstacles=task2.obstacles.replace(rect_center=task2.obstacles.rect_center + 0.3))
    start2, _ = make_start("standing", (0.5, -0.2), 1.0)
    r2, _ = planner.plan(start2, task2, jax.random.PRNGKey(7))
    planner.plan(start, task.replace(old_ref_mask=np.ones(T, np.float32)), jax.random.PRNGKey(1))
    assert planner.num_compilations == 1
    assert np.linalg.norm(r2.best_abs.base_pos[0, :2] - np.array([0.5, -0.2])) < 0.2  # plans from the new start
    # more obstacles than the padded capacity (default: 8 rectangles) is a new input shape, i.e. a new compilation
    crowded = sc.__class__(**{**sc.__dict__, "rectangles": sc.rectangles * 5})
    sig = planner._signature(planner._prepare(start, task, jax.random.PRNGKey(0)))
    assert planner._signature(planner._prepare(start, task2, jax.random.PRNGKey(0))) == sig
    assert planner._signature(planner._prepare(start, build_task(crowded, cfg, T), jax.random.PRNGKey(0))) != sig


def test_one_compiled_planner_serves_other_scenes_and_iteration_budgets(ar_model):
    """Scenes with other obstacle counts (within the default capacities), with holes or none, with or
    without the path distance, and other iteration budgets all run on one compilation."""
    opts = {"horizon_s": 0.8, "components": 3, "samples": 8, "polish.steps": 3, "polish.only_steps": 2,
            "polish.fine_steps": 2}
    key = jax.random.PRNGKey(4)
    planner = None
    for name, iters in (("wall_gap", 7), ("step_crosswalk", 4), ("slalom", 9), ("two_goal", 5)):
        sc = load_scenario(name)
        cfg = stage.resolve_config(sc, "autoregressive", options={**opts, "iterations": iters})
        T = stage.horizon_steps(cfg)
        if planner is None:
            planner = Planner(ar_model, stage.planner_spec(cfg, "autoregressive", T))
        start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
        res, _ = planner.plan(start, build_task(sc, cfg, T), key, iterations=iters)
        assert res.trace["elbo"].shape == (iters,)
    assert planner.num_compilations == 1
    # (that n iterations through a bigger loop give what a loop of n gives: tests/test_gmmvi.py)
    with pytest.raises(ValueError, match="iterations must be in"):
        planner.plan(start, build_task(sc, cfg, T), key, iterations=planner.max_iterations + 1)


def test_polish_only_terms_act_in_the_polish_and_not_in_the_gmmvi_run(ar_model):
    sc = load_scenario("step_crosswalk").with_goals(end=(-0.6, 0.2))
    opts = {"horizon_s": 0.8, "iterations": 6, "components": 3, "samples": 8}
    start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
    key = jax.random.PRNGKey(3)

    def plan(weight, only, more=()):
        cfg = stage.resolve_config(sc, "autoregressive", options=opts, sets=[
            f"weights.step_obs_margin_feet={weight}", "tolerances.step_obs_margin=0.5", "polish.steps=5", "polish.only_steps=5",
            f"polish.only_terms=[{', '.join(only)}]", *more])
        T = stage.horizon_steps(cfg)
        planner = Planner(ar_model, stage.planner_spec(cfg, "autoregressive", T))
        task = build_task(sc, cfg, T)
        return planner.plan(start, task, key)[0], planner, task

    off, off_planner, _ = plan(0.0, [])
    only, planner, task = plan(1e5, ["step_obs_margin_feet"])
    # an optional term at weight 0 is not computed at all; at any other weight it is
    assert "step_obs_margin_feet" in off_planner.spec.reward.skip and not planner.spec.reward.skip
    everywhere, _, _ = plan(1e5, [])
    # the GMMVI run is the one without the term; with the term everywhere it is another run
    np.testing.assert_array_equal(only.trace["elbo"], off.trace["elbo"])
    assert not np.array_equal(everywhere.trace["elbo"], off.trace["elbo"])
    # the final values (and the plan's terms) are on the full reward, the polish-only term included
    s32, t32 = jax.tree.map(np.float32, start), jax.tree.map(np.float32, task)
    value, terms = total_reward(planner.decode(only.best_z, s32), start, t32, planner.spec.reward)
    assert float(value) == pytest.approx(float(only.best_reward), rel=1e-4)
    assert float(only.best_terms["step_obs_margin_feet"]) < 0.0  # the 0.5 m margin reaches the standing feet
    assert not np.array_equal(only.best_z, off.best_z)  # the second polish stage moved the plan
    # then the fine stage (polish.fine_steps at fine_lr) moves it on from there; at a vanishing
    # learning rate it stays where the second stage left it
    assert planner.spec.polish_fine_steps == 400 and planner.spec.polish_fine_lr == pytest.approx(0.02)
    second = plan(1e5, ["step_obs_margin_feet"], ["polish.fine_steps=0"])[0]
    still = plan(1e5, ["step_obs_margin_feet"], ["polish.fine_steps=5", "polish.fine_lr=1e-9"])[0]
    fine = plan(1e5, ["step_obs_margin_feet"], ["polish.fine_steps=5"])[0]
    np.testing.assert_allclose(still.best_z, second.best_z, atol=1e-6)
    assert np.abs(fine.best_z - second.best_z).max() > 1e-4 and float(fine.best_reward) >= float(second.best_reward)
    # a scene without holes plans exactly as without the term (no second stage: it would be 0 there)
    sc = load_scenario("wall_gap")
    a, b = plan(0.0, []), plan(1e5, ["step_obs_margin_feet"])
    np.testing.assert_array_equal(a[0].best_z, b[0].best_z)


def test_cli_plan_end_to_end(tmp_path, run_cli, synthetic_dataset):
    vae = write_untrained_vae(tmp_path / "vae.h5", "autoregressive", size="tiny")
    out, png = tmp_path / "plan.h5", tmp_path / "plan.png"
    args = ("plan", "--scenario", "step_crosswalk", "--vae", vae, "--horizon", "0.8", "--iterations", "4",
            "--components", "2", "--samples", "6", "--seed", "3",
            "--start", "dataset:traj_00001:120", "--dataset", synthetic_dataset, "--out", out, "--plot", png, "--json")
    code, stdout, err = run_cli(*args)
    assert code == 0, err
    res = json.loads(stdout)
    assert all(k in res for k in JSON_KEYS)
    assert res["scenario"] == "Step Crosswalk" and res["horizon_s"] == 0.8 and res["iterations"] == 4
    assert len(res["component_weights"]) == 2 and abs(sum(res["component_weights"]) - 1) < 1e-5
    assert res["goal_error_m"] > 0 and res["compilations"] == 1
    assert png.stat().st_size > 10_000

    plan = stage.read_plan(out)
    assert plan["best_abs"].base_pos.shape == (40, 3) and plan["best_rel"].shape == (40, 22)
    assert plan["gmm"]["means"].shape == (2, 32) and plan["components"]["abs"].feet_pos.shape == (2, 40, 4, 3)
    assert plan["trace"]["best_reward"].shape == (4,) and "goal_pos_end" in plan["terms"]
    assert plan["scenario"]["name"] == "Step Crosswalk" and plan["attrs"]["vae_kind"] == "autoregressive"
    # the dataset start state was moved to the scenario's start (0, 0) facing -x
    np.testing.assert_allclose(plan["start"].base_pos[:2], [0.0, 0.0], atol=1e-5)
    assert plan["start"].base_rpy[2] == pytest.approx(np.pi, abs=1e-5)
    roles = {i["role"] for i in plan["manifest"].inputs}
    assert roles == {"vae", "dataset"} and plan["manifest"].metrics["best_reward"] == res["best_reward"]

    code, _, err = run_cli("plan", "--replot", out, "--plot", tmp_path / "again.png")
    assert code == 0, err
    assert (tmp_path / "again.png").stat().st_size > 10_000
    code, info_out, _ = run_cli("info", out, "--kind", "plan", "--json")
    assert code == 0 and json.loads(info_out)["kind"] == "plan"
    before = out.read_bytes()
    code, _, err = run_cli(*args)
    assert code == 2 and "--force" in err and out.read_bytes() == before  # nothing lost


def test_cli_errors(tmp_path, run_cli, monkeypatch):
    import stages.shipped as shipped

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(shipped, "REPO_ROOT", tmp_path)
    code, _, err = run_cli("plan", "--scenario", "wall_gap")
    assert code == 3 and "artifacts/vae-ar.h5" in err and "gmmloco train-vae --model autoregressive" in err
    code, _, err = run_cli("plan", "--scenario", "wall_gap", "--vae", "spline")
    assert code == 3 and "artifacts/vae-spline.h5" in err
    code, _, err = run_cli("plan", "--scenario", "nowhere")
    assert code == 2 and "unknown scenario 'nowhere'" in err
    vae = write_untrained_vae(tmp_path / "v.h5", "autoregressive", size="tiny")
    code, _, err = run_cli("plan", "--scenario", "wall_gap", "--vae", vae, "--start", "sitting")
    assert code == 2 and "dataset:NAME:STEP" in err
    code, _, err = run_cli("plan", "--scenario", "wall_gap", "--vae", vae, "--set", "gmmvi.eta_search=golden")
    assert code == 2 and "gmmvi.eta_search" in err
    code, _, err = run_cli("plan", "--scenario", "wall_gap", "--vae", tmp_path / "none.h5")
    assert code == 3 and "does not exist" in err
    code, _, err = run_cli("plan", "--scenario", "wall_gap", "--vae", vae, "--start", "dataset:traj_00001:5",
                           "--dataset", tmp_path / "no.h5")
    assert code == 2 and "not found" in err
    code, out, _ = run_cli("plan", "--list-scenarios", "--json")
    assert code == 0 and len(json.loads(out)["scenarios"]) >= 7


def test_cli_eval_on_one_compiled_planner(tmp_path, run_cli):
    vae = write_untrained_vae(tmp_path / "spline.h5", "spline", size="tiny")
    png, summary = tmp_path / "eval.png", tmp_path / "eval.json"
    code, out, err = run_cli("plan", "--scenario", "wall_gap", "--vae", vae, "--horizon", "0.5", "--iterations", "3",
                             "--components", "2", "--samples", "4", "--eval", "2",
                             "--eval-goals", "1", "--eval-seeds", "2", "--dataset", tmp_path / "none.h5",
                             "--plot", png, "--out", summary, "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["runs"] == 4 and res["compilations"] == 1 and res["start_source"] == "standing"
    for k in ("common_reward", "start_mismatch", "obstacle_violation_steps", "iterations_per_second"):
        assert res[k]["mean"] is not None
    doc = json.loads(summary.read_text())
    starts = {tuple(r["start_xy"]) for r in doc["runs"]}
    assert len(doc["runs"]) == 4 and len(starts) == 2  # two sampled start positions, two seeds each
    assert png.stat().st_size > 10_000


def test_mpc_reference_alignment():
    from stages.plan.planner import align_old_reference, delay_mask
    from stages.robot.representation import AbsTrajectory

    T = 6
    old = AbsTrajectory(np.arange(8, dtype=float)[:, None] * np.ones((1, 3)), np.zeros((8, 3)), np.zeros((8, 4, 3)),
                        np.ones((8, 4)))
    ref, valid = align_old_reference(old, 3, T)
    np.testing.assert_array_equal(ref.base_pos[:, 0], [3, 4, 5, 6, 7, 7])
    np.testing.assert_array_equal(valid, [1, 1, 1, 1, 1, 0])
    # the expected-delay window: new-plan steps 0..delay, only where the old plan is valid
    np.testing.assert_array_equal(delay_mask(T, 4, valid), [1, 1, 1, 1, 1, 0])
    np.testing.assert_array_equal(delay_mask(T, 0), [1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(delay_mask(T, 2, valid), [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(delay_mask(T, 9, valid), [1, 1, 1, 1, 1, 0])


def test_select_feasible_prefers_fewer_violations_within_the_band():
    """Feasibility first among the plans within band x |best| of the best reward, then the reward; a plan
    that gives the task up (far below the band) does not win for having no violation; band 0 (or no
    difference in violations) is the highest reward, Algorithm 2's rule."""
    reward = np.array([-12000.0, -11612.0, -11049.0, -10468.0, -10601.0], np.float32)
    steps = np.array([48, 60, 0, 46, 35])
    assert int(select_feasible(reward, steps, 0.25)) == 2
    assert int(select_feasible(reward, steps, 0.0)) == 3
    assert int(select_feasible(reward, np.ones(5, int), 0.25)) == 3
    assert int(select_feasible(reward, np.array([48, 60, 3, 46, 3]), 0.25)) == 4  # a tie in violations: the reward
    assert int(select_feasible(np.array([-30000.0, -10000.0]), np.array([0, 5]), 0.25)) == 1  # outside the band
    # then the fewest goals missed (Step Crosswalk held-out seed 110: two clean plans ending 0.16 and
    # 0.10 m from the goal, the nearer one 480 lower in reward), still after the violations
    assert int(select_feasible(reward, np.zeros(5, int), 0.25, np.array([0, 0, 1, 1, 1]))) == 1
    assert int(select_feasible(reward, steps, 0.25, np.array([0, 0, 1, 0, 0]))) == 2
    assert int(select_feasible(reward, np.zeros(5, int), 0.25, np.array([1, 1, 1, 1, 1]))) == 3
    assert int(select_feasible(reward, np.zeros(5, int), 0.1, np.array([0, 0, 1, 1, 1]))) == 3  # 0 is outside the band
    # a clean plan (no violation, no goal missed) within clean_band wins over the band's pick (Step
    # Checkerboard spline held-out 100: clean at the goal at 1.45 x the best reward, picked 0.19 m short)
    cb_reward = np.array([-24238.0, -9204.0, -7776.0, -11254.0, -11538.0], np.float32)
    cb_steps, cb_missed = np.array([24, 0, 7, 0, 24]), np.array([1, 1, 0, 0, 0])
    assert int(select_feasible(cb_reward, cb_steps, 0.25, cb_missed)) == 1
    assert int(select_feasible(cb_reward, cb_steps, 0.25, cb_missed, 0.5)) == 3
    assert int(select_feasible(cb_reward, cb_steps, 0.25, cb_missed, 0.4)) == 1  # beyond the clean band
    assert int(select_feasible(cb_reward, cb_steps, 0.25, np.array([1, 1, 0, 1, 0]), 0.5)) == 1  # none clean


def test_goals_missed_counts_the_end_at_the_last_step_and_the_mid_goal_at_its_closest():
    def task_of(goals: dict):
        sc = parse_scenario({"name": "t", "goals": goals})
        return jax.tree.map(np.float32, build_task(sc, stage.resolve_config(sc, "autoregressive"), 5))

    def traj(y):
        x = [0.0, 0.3, 0.55, 0.8, 0.93]
        pos = np.stack([x, y, [0.3] * 5], -1).astype(np.float32)
        return AbsTrajectory(pos, np.zeros((5, 3), np.float32), np.zeros((5, 4, 3), np.float32), np.ones((5, 4), np.float32))

    both = task_of({"end": [1.0, 0.0], "mid": [0.5, 0.5]})
    near = traj([0.0, 0.2, 0.42, 0.2, 0.05])  # end 0.086 m off, the mid goal passed 0.094 m away
    assert int(goals_missed(near, both, 0.1)) == 0
    assert int(goals_missed(near, both, 0.09)) == 1
    assert int(goals_missed(near, both, 0.08)) == 2
    wide = traj([0.0, 0.2, 0.3, 0.2, 0.05])  # the mid goal passed 0.206 m away
    assert int(goals_missed(wide, both, 0.1)) == 1
    assert int(goals_missed(wide, task_of({"end": [1.0, 0.0]}), 0.1)) == 0  # no mid goal to miss


def test_polish_climbs_to_the_optimum_and_never_gets_worse():
    import jax.numpy as jnp

    from stages.plan.planner import polish

    c = jnp.array([1.0, -2.0, 0.5])
    value = lambda z: -jnp.sum((z - c) ** 2)
    z0 = jnp.array([[0.0, 0.0, 0.0], [1.0, -2.0, 0.5]])  # the second starts at the optimum
    v0 = jax.vmap(value)(z0)
    z, v = polish(value, z0, v0, steps=200, lr=0.05)
    np.testing.assert_allclose(np.asarray(z[0]), np.asarray(c), atol=1e-2)
    assert float(v[1]) == 0.0 and np.all(np.asarray(v) >= np.asarray(v0))
    np.testing.assert_allclose(np.asarray(jax.vmap(value)(z)), np.asarray(v))  # the values are those of z


def test_plan_metrics_mid_goal_at_half_time_and_closest_approach():
    from types import SimpleNamespace

    from stages.plan.rewards import REWARD_NAMES
    from stages.plan.scenario import load_scenario
    from stages.plan.stage import default_config, plan_metrics
    from stages.robot.representation import AbsTrajectory

    T = 10
    base = np.zeros((T, 3))
    base[:, 0] = np.linspace(0.1, 1.0, T)  # x = 0.5 at index T // 2 - 1 = 4, x = 0.7 at index 6
    traj = AbsTrajectory(base, np.zeros((T, 3)), np.zeros((T, 4, 3)), np.ones((T, 4)))
    res = SimpleNamespace(best_abs=traj, best_terms=dict.fromkeys(REWARD_NAMES, 0.0), best_reward=-1.0,
                          violations={"obstacle_violation_steps": 0, "step_obstacle_violation_steps": 0},
                          gmm=SimpleNamespace(log_weights=np.zeros(1)), component_reward=np.zeros(1))
    sc = load_scenario("two_goal").with_goals(end=(1.0, 0.0), mid=(0.7, 0.1))
    first = AbsTrajectory(base[:1], np.zeros((1, 3)), np.zeros((1, 4, 3)), np.ones((1, 4)))
    start = SimpleNamespace(base_pos=base[0], base_rpy=np.zeros(3), feet_pos=np.zeros((4, 3)))
    m = plan_metrics(res, sc, start, default_config(), first, 1.0, 0.5)
    assert m["mid_goal_error_m"] == pytest.approx(np.hypot(0.2, 0.1))  # at half time: x = 0.5
    assert m["mid_goal_pass_m"] == pytest.approx(0.1)  # passed at x = 0.7
    assert m["goal_error_m"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("sets, msg", [
    (["select.reach=-0.1"], "select.reach must be a distance >= 0 in m"),
    (["select.reach=true"], "'select.reach' must be a number"),
    (["select.band=2"], "select.band must be in [0, 1]"),
    (["select.clean_band=-1"], "select.clean_band must be in [0, 1]"),
    (["polish.only_terms=[goal_pos_nowhere]"], "polish.only_terms must be a list of reward names"),
    (["polish.only_steps=-1"], "polish.steps, only_steps, fine_steps and components must be integers >= 0"),
    (["polish.fine_steps=1.5"], "'polish.fine_steps' must be an integer"),
    (["polish.fine_steps=-3"], "polish.steps, only_steps, fine_steps and components must be integers >= 0"),
    (["polish.fine_lr=0"], "polish.lr and fine_lr > 0"),
    (["tolerances.step_obs_margin=0"], "tolerances.step_obs_margin must be > 0 m"),
    (["horizon_s=1e9"], "horizon_s must be in (0, 60] s"),
    (["horizon_s=-1"], "horizon_s must be in (0, 60] s"),
])
def test_plan_config_checks_are_one_line_usage_errors(sets, msg):
    from stages.errors import UsageError

    with pytest.raises(UsageError) as e:
        stage.resolve_config(load_scenario("step_crosswalk"), "autoregressive", sets=sets)
    assert msg in str(e.value) and "\n" not in str(e.value)
