"""gmmloco eval on a stand-in execute stage (deterministic per seed): outputs, resume after a kill, bad input."""

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stages.eval import runner
from stages.eval.store import read_evaluation, runs_dir
from stages.execute.run import scene_from_scenario

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "artifacts" / "policy.h5"


class FakeStage:
    """The execute stage contract (resolve_config / load_inputs / run) with made-up runs: the robot walks
    straight to the first goal; seed % 4 decides the outcome (0 ok, 1 a collision, 2 a fall, 3 misses)."""

    def __init__(self, kill_at=None):
        self.calls, self.kill_at, self.delay_modes = [], kill_at, []

    def resolve_config(self, sc, *, mode=None, config_file=None, sets=None, options=None):
        if "iterations=oops" in sets:
            from stages.errors import UsageError

            raise UsageError("--set iterations: expected an integer, got 'oops'")
        return {"execute": {"mode": mode, "vae": "", **(options or {})}, "plan": {}}

    def vae_choice(self, ex, sc):
        return "autoregressive-nocontact" if ex["mode"] == "mpc" else "autoregressive"

    def load_inputs(self, sc, cfg, *, policy=None, plan=None, dataset=None):
        return SimpleNamespace(scenario=sc, paths={"policy": POLICY})

    def run(self, cfg, inputs, *, progress=None):
        ex, sc = cfg["execute"], inputs.scenario
        seed = ex["seed"]
        if seed == self.kill_at:
            raise KeyboardInterrupt  # as a Ctrl-C (or a kill) in the middle of this run
        self.calls.append(seed)
        self.delay_modes.append(ex.get("mpc.delay_mode"))
        scene = scene_from_scenario(sc)
        goal = np.asarray(scene.goals[0])
        T = 30
        frac = np.linspace(0, 1.0 if seed % 4 != 3 else 0.5, T)[:, None]
        xy = np.asarray(sc.start_xy) + frac * (goal - np.asarray(sc.start_xy))
        base = np.concatenate([xy, np.full((T, 1), 0.3)], 1)
        feet = np.repeat(base[:, None], 4, 1)
        collisions = np.zeros(T, int)
        collisions[10:12] = 1 if seed % 4 == 1 else 0
        visited = len(scene.goals) if seed % 4 != 3 else 0
        metrics = {"scenario": sc.name, "mode": ex["mode"], "duration_s": 0.58, "goals_reached": visited,
                   "goals_total": len(scene.goals), "goals_visited": visited, "time_all_goals_s": 0.5 if visited else None,
                   "final_goal_error_m": float(np.linalg.norm(xy[-1] - goal)), "fell": seed % 4 == 2,
                   "collisions": int(seed % 4 == 1), "collision_steps": int(collisions.sum()), "step_obstacle_contacts": 0,
                   "step_obstacle_near_contacts": seed % 2, "reference_hole_steps": int(seed == 0), "base_pos_err_m": 0.02, "plan_seconds": [0.1 * (seed + 1), 0.2], "mean_plan_seconds": 0.1,
                   "wall_seconds": 2.0, "realtime_factor": 0.29}
        log = {"base_pos": base, "feet_pos": feet, "contact": np.ones((T, 4)), "collisions": collisions}
        return SimpleNamespace(log=log, metrics=metrics, scene=scene, replans=[])


@pytest.fixture
def fake(monkeypatch):
    def install(**kw):
        stage = FakeStage(**kw)
        monkeypatch.setattr(runner, "execute_stage", stage)
        return stage

    return install


def _bench(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _eval(run_cli, out, *args):
    code, stdout, err = run_cli("eval", "--scenario", "two_goal_mpc", "--mpc", "--workers", "1", "--out", out, *args)
    return code, (json.loads(stdout) if code == 0 and "--json" in args else stdout), err


def test_eval_writes_artifact_summary_and_grid(run_cli, fake, tmp_path):
    stage = fake()
    out = tmp_path / "ev.h5"
    code, res, err = _eval(run_cli, out, "--seeds", "0-3", "--json", "--write-scene", tmp_path / "scenes")
    assert code == 0, err
    assert stage.calls == [0, 1, 2, 3] and res["ran"] == 4 and res["reused"] == 0
    assert res["runs"] == 4 and res["successes"] == 1 and res["failed_seeds"] == [1, 2, 3]
    assert res["failure_kinds"] == {"collision": 1, "fell": 1, "goals": 1} and res["fall_rate"] == 0.25
    assert res["plan_seconds_p50"] == pytest.approx(0.2) and res["success_ci95"][1] < 0.81
    ev = read_evaluation(out)
    assert ev["aggregate"] == {k: res[k] for k in ev["aggregate"]} and ev["manifest"].kind == "evaluation"
    assert [r["seed"] for r in ev["records"]] == [0, 1, 2, 3] and ev["records"][1]["collision_xy"]
    assert {i["role"] for i in ev["manifest"].inputs} == {"policy", "vae"}
    assert ev["settings"]["mode"] == "mpc" and ev["settings"]["delay"] == "15"
    md = Path(res["summary"]).read_text()
    assert "| 4 | 1 (25 %) |" in md and "collision 2 steps" in md and md.count("\n| ") >= 6
    assert Path(res["plot"]).stat().st_size > 20_000
    assert len(list((tmp_path / "scenes").glob("two_goal_mpc-seed*.yaml"))) == 4
    assert "| 0 (1) |" in md and res["near_hole_contact_rate"] == 0.5  # near hole steps: in brackets, not failures
    assert "| yes | 2/2, laps 1 |" in md and "| no | 0/2, laps 0 |" in md  # goals visited of total, laps
    assert ev["records"][0]["device"] == "cpu"  # the machine of the provenance
    assert res["reference_hole_rate"] == 0.25 and "had a stance in a hole: 25 %" in md
    table = _bench("eval_table")
    row = table.row(out)
    assert row.startswith("| 2 Goal MPC | MPC, delay 15 | - | 0-3 | 1/4 (25 %) |") and row.endswith("| touching | - |")
    assert "| 0 % (25 %) |" in row  # hole-contact runs, the reference's own in brackets
    assert "0.2 s / 0.2 s" in row  # MPC rows: the replans' times (every run's first plan left out)
    assert not runs_dir(out).exists()  # finished: the runs live in the artifact
    code, _, err = _eval(run_cli, out, "--seeds", "0-3")
    assert code == 2 and "--force" in err and err.strip().count("\n") == 0


def test_resume_after_a_kill_repeats_no_run_and_gives_the_same_aggregate(run_cli, fake, tmp_path):
    fake()
    code, whole, err = _eval(run_cli, tmp_path / "whole.h5", "--seeds", "0-5", "--json")
    assert code == 0, err
    out = tmp_path / "killed.h5"
    stage = fake(kill_at=4)
    code, _, err = _eval(run_cli, out, "--seeds", "0-5", "--json")
    assert code == 130 and not out.exists() and stage.calls == [0, 1, 2, 3]
    folder = runs_dir(out)
    assert sorted(p.name for p in folder.glob("seed_*.json")) == [f"seed_{i:05d}.json" for i in range(4)]
    (folder / "seed_00003.json").write_text('{"seed": 3, "key": "tru')  # torn by the kill: rerun
    (folder / ".seed_00004.json.tmp-x").write_text("partial")  # a temporary file is never read
    code, _, err = _eval(run_cli, out, "--seeds", "0-5")
    assert code == 2 and "--resume" in err  # the finished runs are not thrown away silently
    stage = fake()
    code, res, err = _eval(run_cli, out, "--seeds", "0-5", "--resume", "--json")
    assert code == 0, err
    assert stage.calls == [3, 4, 5] and res["reused"] == 3 and res["ran"] == 3
    agg = read_evaluation(out)["aggregate"]
    assert agg == read_evaluation(tmp_path / "whole.h5")["aggregate"]
    # resuming a finished eval with more seeds runs only the new ones; other settings are refused
    stage = fake()
    code, res, err = _eval(run_cli, out, "--seeds", "0-7", "--resume", "--json")
    assert code == 0 and stage.calls == [6, 7] and res["runs"] == 8
    code, _, err = _eval(run_cli, out, "--seeds", "0-7", "--resume", "--delay", "7")
    assert code == 2 and "other settings" in err


def test_delay_realtime_runs_every_execute_in_realtime_mode(run_cli, fake, tmp_path):
    stage = fake()
    code, res, err = _eval(run_cli, tmp_path / "rt.h5", "--seeds", "0-1", "--delay", "realtime", "--json",
                           "--write-scene", tmp_path / "scenes")
    assert code == 0, err
    assert stage.delay_modes == ["realtime", "realtime"] and read_evaluation(tmp_path / "rt.h5")["settings"]["delay"] == "realtime"
    header = (tmp_path / "scenes" / "two_goal_mpc-seed000.yaml").read_text().splitlines()[1]
    assert "--realtime" in header and "--delay" not in header  # the replay command is execute's own flag


@pytest.mark.parametrize("args, msg", [
    (("--scenario", "random_foo"), "unknown scenario or family 'random_foo'"),
    (("--scenario", "random_holes", "--seeds", "9-2"), "--seeds 9-2 is an empty range"),
    (("--scenario", "random_holes", "--workers", "0"), "--workers must be at least 1"),
    (("--scenario", "random_holes", "--family-set", "strips_max=20"), "random_holes: strips_max must be in [0, 8], got 20"),
    (("--scenario", "random_holes", "--family-set", "strips"), "--family-set takes KEY=VALUE"),
    (("--scenario", "slalom", "--family-set", "strips_max=2"), "--family-set applies to the families"),
    (("--scenario", "slalom", "--mpc", "--delay", "soon"), "--delay takes"),
    (("--scenario", "slalom", "--duration", "0"), "--duration must be > 0"),
    (("--scenario", "slalom", "--set", "iterations=oops"), "--set iterations"),
    (("--scenario", "slalom", "--scenes-only"), "--scenes-only needs --write-scene"),
])
def test_bad_input_is_one_line_and_exit_2(run_cli, fake, tmp_path, args, msg):
    fake()
    code, _, err = run_cli("eval", *args, "--out", tmp_path / "x.h5")
    assert code == 2 and msg in err and err.strip().count("\n") == 0, err
    assert not (tmp_path / "x.h5").exists()


def test_scenes_only_writes_replayable_scenes(run_cli, fake, tmp_path):
    stage = fake()
    code, out, err = run_cli("eval", "--scenario", "random_obstacles", "--num", "3", "--write-scene", tmp_path, "--scenes-only",
                             "--json")
    assert code == 0 and json.loads(out)["scenes"] == 3 and stage.calls == []
    from stages.plan.scenario import load_scenario

    scenes = sorted(tmp_path.glob("random_obstacles-seed*.yaml"))
    assert len(scenes) == 3 and all(load_scenario(p).circles or load_scenario(p).rectangles for p in scenes)
