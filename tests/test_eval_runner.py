"""A tiny real eval end to end (shipped artifacts, short MPC runs with 2 GMMVI iterations): Ray tasks on a
local one-CPU Ray instance, then the same seeds in local worker processes. The two must agree run for run
(same seeds, same fixed delay: the same plans and simulation), and the workers load the planner the Ray
task compiled from the shared persistent compilation cache (one compilation for the whole test).

The first test (in the README's test command, so in CI) is the smallest such run: one seed, 1 s, one
plan, one planner compilation. The second (``full``) runs two seeds with a replan each and two workers."""

import json
import os
from pathlib import Path

import pytest

from stages.eval.store import read_evaluation

ROOT = Path(__file__).resolve().parents[1]
ART = ROOT / "artifacts"
# --no-planner-service: every Ray task and worker plans itself (tests/test_eval_service.py runs the service)
TINY = ("eval", "--scenario", "two_goal_mpc", "--mpc", "--seeds", "0-1", "--duration", "2", "--set", "mpc.iterations=2",
        "--no-planner-service", "--json")


@pytest.fixture
def compile_cache(tmp_path, monkeypatch):
    d = tmp_path / "jax-cache"
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(d))
    return d


def _shipped_or_skip():
    missing = [p.name for p in (ART / "policy.h5", ART / "vae-ar-nocontact.h5") if not p.exists()]
    if missing:
        pytest.skip(f"{', '.join(missing)} not shipped")
    pytest.importorskip("ray")


@pytest.mark.slow  # ~1 min on 2 cores: a Ray instance, one planner compilation, two 1 s runs
@pytest.mark.filterwarnings("ignore:os.fork")
def test_smallest_real_eval_on_ray_and_on_a_local_worker_agree(run_cli, tmp_path, compile_cache):
    _shipped_or_skip()
    # replan_samples 0 and polish 0: the only plan uses one small planner (one compilation, then cached)
    args = ("eval", "--scenario", "two_goal_mpc", "--mpc", "--seeds", "3", "--duration", "1", "--set", "mpc.iterations=2",
            "--set", "mpc.replan_samples=0", "--set", "mpc.polish_steps=0", "--set", "mpc.fallback=false", "--json")
    code, out, err = run_cli(*args, "--ray-address", "local", "--workers", "1", "--out", tmp_path / "ray.h5")
    assert code == 0, err
    res = json.loads(out)
    assert res["runs"] == 1 and res["ran"] == 1 and res["plans"] == 1 and res["seeds"] == [3]
    assert any(compile_cache.rglob("*"))  # the Ray task filled the compilation cache
    code, out, err = run_cli(*args, "--workers", "1", "--out", tmp_path / "local.h5")
    assert code == 0, err
    (a,), (b,) = (read_evaluation(tmp_path / f)["records"] for f in ("ray.h5", "local.h5"))
    m = a["metrics"]
    assert abs(m["duration_s"] - 1.0) < 0.03 and m["goals_total"] == 2 and not m["fell"] and a["failures"]
    assert a["key"] == b["key"] and a["base_xy"] == b["base_xy"] and len(a["base_xy"]) >= 10
    assert m["final_goal_error_m"] == pytest.approx(b["metrics"]["final_goal_error_m"], abs=1e-6)
    assert 0 < m["reference_goal_error_m"] < 3  # where the reference ended (1 s: far from the goal too)


@pytest.mark.full  # ~3 min on 2 cores (a Ray instance and four worker processes)
@pytest.mark.filterwarnings("ignore:os.fork")  # Ray starts its processes from this (JAX-loaded) process
def test_tiny_eval_with_local_workers_and_with_ray(run_cli, tmp_path, compile_cache):
    _shipped_or_skip()
    code, out, err = run_cli(*TINY, "--ray-address", "local", "--workers", "1", "--out", tmp_path / "ray.h5")
    assert code == 0, err
    res = json.loads(out)
    assert res["runs"] == 2 and res["plans"] == 4 and res["ran"] == 2  # a plan at 0 s and a replan at 1 s
    assert any(compile_cache.rglob("*"))  # the Ray task filled the compilation cache
    recs = read_evaluation(tmp_path / "ray.h5")["records"]
    for r in recs:
        m = r["metrics"]
        assert abs(m["duration_s"] - 2.0) < 0.03 and m["goals_total"] == 2 and not m["fell"]
        assert len(r["base_xy"]) == 22 and r["inputs"]["vae"].endswith("vae-ar-nocontact.h5")
        assert m["final_goal_error_m"] > 0.1 and r["failures"] == [f"goals {m['goals_visited']}/2"]  # 2 s is too short
    assert recs[0]["scenario"] != recs[1]["scenario"]  # two_goal_mpc samples its goals per seed
    code, out, err = run_cli(*TINY, "--workers", "2", "--out", tmp_path / "local.h5", "--rollouts", tmp_path / "rollouts")
    assert code == 0, err
    local = read_evaluation(tmp_path / "local.h5")["records"]
    from stages.execute.store import read_rollout

    rollout = read_rollout(tmp_path / "rollouts" / "seed00001.h5")
    assert rollout["metrics"]["goals_visited"] == local[1]["metrics"]["goals_visited"]
    assert rollout["robot"]["base_pos"][-1, :2] == pytest.approx(local[1]["base_xy"][-1], abs=1e-3)
    for a, b in zip(recs, local, strict=True):
        assert a["key"] == b["key"] and a["base_xy"] == b["base_xy"]
        assert a["metrics"]["final_goal_error_m"] == pytest.approx(b["metrics"]["final_goal_error_m"], abs=1e-6)
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == str(compile_cache)
