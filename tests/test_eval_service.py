"""``gmmloco eval`` with the planner service (issue 39) gives the records it gives without: the same plans
(batched plans equal lone ones to float tolerance), so the same rollouts.

Two short MPC runs (shipped artifacts, 2 GMMVI iterations, one planner spec): without the service in
this process, then with it and two local worker processes, then with it and a one-CPU Ray instance
(the tasks get the service's address). The service here waits up to 5 s for batch mates and batches
lone requests too, so the runs' plans are planned in batches (the planner compiled once, for batches of
two, and shared by both service evals)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stages.eval import runner
from stages.eval.store import read_evaluation
from stages.plan.service import PlannerService

ART = Path(__file__).resolve().parents[1] / "artifacts"
ARGS = ("eval", "--scenario", "two_goal_mpc", "--mpc", "--seeds", "0-1", "--duration", "2", "--set", "mpc.iterations=2",
        "--set", "mpc.replan_samples=0", "--set", "mpc.polish_steps=0", "--set", "mpc.fallback=false", "--json")


def same_records(a: list[dict], b: list[dict]) -> None:
    assert [r["seed"] for r in a] == [r["seed"] for r in b]
    for x, y in zip(a, b, strict=True):
        assert x["key"] == y["key"] and x["failures"] == y["failures"]
        assert len(x["base_xy"]) == len(y["base_xy"])
        np.testing.assert_allclose(x["base_xy"], y["base_xy"], atol=2e-3)
        mx, my = x["metrics"], y["metrics"]
        assert len(mx["plan_seconds"]) == len(my["plan_seconds"]) >= 2  # the first plan and a replan
        for k in ("goals_visited", "collision_steps", "fell"):
            assert mx[k] == my[k]
        assert mx["final_goal_error_m"] == pytest.approx(my["final_goal_error_m"], abs=2e-3)


@pytest.mark.full  # 1-2 min on 2 cores: two planner compilations (lone, batched), a Ray instance, worker processes
@pytest.mark.filterwarnings("ignore:os.fork")
def test_eval_records_are_the_same_with_and_without_the_planner_service(run_cli, tmp_path, monkeypatch):
    if not all((ART / f).exists() for f in ("policy.h5", "vae-ar-nocontact.h5")):
        pytest.skip("the shipped policy / VAE are not here")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax-cache"))
    started = []

    def batching_service(batch_size):
        started.append(PlannerService(batch_size, window_s=5.0, batched=True).start())
        return started[-1]

    monkeypatch.setattr(runner, "start_service", batching_service)
    code, out, err = run_cli(*ARGS, "--workers", "1", "--out", tmp_path / "off.h5")  # in this process, no service
    assert code == 0, err
    assert json.loads(out)["planner_service"] is None and not started
    off = read_evaluation(tmp_path / "off.h5")["records"]

    code, out, err = run_cli(*ARGS, "--workers", "2", "--planner-service", "--out", tmp_path / "on.h5")
    assert code == 0, err
    stats = json.loads(out)["planner_service"]
    assert stats["requests"] == 4 and stats["largest_batch"] == 2 and stats["batch_size"] == 2  # 2 runs x (plan + replan)
    same_records(read_evaluation(tmp_path / "on.h5")["records"], off)

    pytest.importorskip("ray")
    code, out, err = run_cli(*ARGS, "--ray-address", "local", "--workers", "2", "--planner-service",
                             "--out", tmp_path / "ray.h5")
    assert code == 0, err
    stats = json.loads(out)["planner_service"]
    assert stats["requests"] == 4 and stats["compile_seconds"] < 5  # planned on the planner the last eval compiled
    same_records(read_evaluation(tmp_path / "ray.h5")["records"], off)
    assert len(started) == 2
