"""Batched planning (issue 39): ``Planner.plan_batch`` gives the plans ``Planner.plan`` gives, and the
planner service gives them to workers over its socket.

One tiny untrained VAE, short horizons and few samples: these check mechanics (the same plan batched or
alone, one compilation for every batch, answers routed to the right worker, errors coming back), not
plan quality. The service tests reuse the planner the first test compiled (the service and the tests
share this process's planners), so they compile nothing themselves.
"""

from __future__ import annotations

import dataclasses
import threading

import jax
import numpy as np
import pytest

from stages.errors import ArtifactError
from stages.plan import stage
from stages.plan.planner import WarmStart, build_task, shared_planner
from stages.plan.scenario import load_scenario
from stages.plan.service import PlannerService, ServiceClient
from stages.plan.start import make_start
from stages.plan.testing import untrained_model

#: three scenes of other obstacle counts within the default capacities (rectangles; holes; circles), each
#: with its own iteration budget
SCENES = (("wall_gap", 7), ("step_crosswalk", 4), ("slalom", 9))
OPTS = {"horizon_s": 0.8, "components": 2, "samples": 4, "polish.steps": 0}
BATCH = 4


@pytest.fixture(scope="module")
def model():
    return untrained_model("autoregressive", size="tiny", seed=1)


def requests(model, opts=OPTS):
    """(planner, [(start, task, key, iterations)]) for the scenes, on this process's shared planner."""
    planner, reqs = None, []
    for i, (name, iters) in enumerate(SCENES):
        sc = load_scenario(name)
        cfg = stage.resolve_config(sc, "autoregressive", options={**opts, "iterations": iters})
        T = stage.horizon_steps(cfg)
        planner = planner or shared_planner(model, stage.planner_spec(cfg, "autoregressive", T))
        start, _ = make_start("standing", sc.start_xy, sc.start_yaw)
        reqs.append((start, build_task(sc, cfg, T), np.asarray(jax.random.PRNGKey(10 + i)), iters))
    return planner, reqs


def same_plan(a, b):
    np.testing.assert_allclose(a.best_z, b.best_z, rtol=1e-4, atol=1e-4)
    assert float(a.best_reward) == pytest.approx(float(b.best_reward), rel=1e-5)
    for k in ("obstacle_violation_steps", "step_obstacle_violation_steps"):
        assert int(a.violations[k]) == int(b.violations[k])
    np.testing.assert_allclose(a.best_abs.base_pos, b.best_abs.base_pos, atol=1e-4)
    assert a.trace["elbo"].shape == b.trace["elbo"].shape


def test_batched_plans_equal_lone_plans_on_one_compilation(model):
    planner, reqs = requests(model)
    caps = {(r[1].obstacles.capacity, r[1].step_obstacles.capacity) for r in reqs}
    assert len(caps) == 1 and sum(len(load_scenario(n).step_rectangles) for n, _ in SCENES) > 0  # one shape, holes too
    lone = [planner.plan(s, t, k, iterations=n)[0] for s, t, k, n in reqs]
    assert planner.num_compilations == 1
    batch, seconds = planner.plan_batch(*zip(*reqs, strict=True), batch_size=BATCH)  # 3 requests + 1 padding
    assert seconds > 0 and len(batch) == 3 and planner.num_compilations == 2  # the batched function: one more
    for (_, _, _, n), a, b in zip(reqs, lone, batch, strict=True):
        assert b.trace["elbo"].shape == (n,)  # each trace cut to its own iteration count
        same_plan(a, b)
    # another batch: other order, a request twice, other keys -- the same compilation
    again = [reqs[2], reqs[0], (*reqs[0][:2], np.asarray(jax.random.PRNGKey(99)), 3)]
    out, _ = planner.plan_batch(*zip(*again, strict=True), batch_size=BATCH)
    assert planner.num_compilations == 2
    same_plan(out[0], lone[2])
    same_plan(out[1], lone[0])
    assert not np.allclose(out[2].best_z, out[1].best_z) and out[2].trace["elbo"].shape == (3,)
    # more requests than the batch size run as several padded calls of that size
    five, _ = planner.plan_batch(*zip(*(reqs + reqs[:2]), strict=True), batch_size=BATCH)
    assert planner.num_compilations == 2
    same_plan(five[4], lone[1])
    with pytest.raises(ValueError, match="iterations must be in"):
        starts, tasks, keys, _ = zip(*reqs, strict=True)
        planner.plan_batch(starts, tasks, keys, [1, 2, planner.max_iterations + 1], batch_size=BATCH)


def test_planner_service_answers_each_worker_with_its_own_plan(model):
    planner, reqs = requests(model)
    lone = [planner.plan(s, t, k, iterations=n)[0] for s, t, k, n in reqs]
    planner.compile_batch(*reqs[0][:3], BATCH)  # (done by the test above)
    compiled = planner.num_compilations
    results, errors_ = [None] * 3, []
    with PlannerService(BATCH, window_s=2.0, models={model.model_id: model}, batched=True) as svc:
        gate = threading.Barrier(3)

        def worker(i):
            try:
                remote = ServiceClient(svc.address).planner(model, planner.spec)
                s, t, k, n = reqs[i]
                assert remote.compile(s, t, k) == 0.0  # the service has it compiled
                gate.wait()
                results[i] = remote.plan(s, t, k, iterations=n)
            except Exception as exc:  # noqa: BLE001 -- reported below
                errors_.append(exc)

        threads = [threading.Thread(target=worker, args=(i,)) for i in range(3)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(timeout=300)
        stats = svc.stats()
    assert not errors_, errors_
    for (res, seconds), a in zip(results, lone, strict=True):
        assert seconds > 0
        same_plan(res, a)
    assert stats["requests"] == 3 and stats["backend"] == "cpu" and 1 <= stats["batches"] <= 3
    assert planner.num_compilations == compiled  # the service planned on the test's compiled planner


def test_planner_service_errors_come_back_to_the_worker(model, tmp_path):
    planner, reqs = requests(model)
    s, t, k, n = reqs[0]
    missing = dataclasses.replace(model, path=str(tmp_path / "gone.h5"))
    with PlannerService(BATCH, models={model.model_id: model}) as svc:
        client = ServiceClient(svc.address)
        with pytest.raises(ArtifactError, match="gone.h5"):
            client.planner(missing, planner.spec).plan(s, t, k, iterations=n)
        remote = client.planner(model, planner.spec)
        with pytest.raises(ValueError, match="iterations must be in"):
            remote.plan(s, t, k, iterations=planner.max_iterations + 1)
        with pytest.raises(RuntimeError, match="cannot reach the planner service"):  # the key is the address's
            ServiceClient(svc.address[:-4] + ("0000" if not svc.address.endswith("0000") else "1111"))
        res, _ = remote.plan(s, t, k, iterations=n)  # the service is still up
        assert res.trace["elbo"].shape == (n,)
    with pytest.raises(RuntimeError, match="cannot reach the planner service"):
        ServiceClient(svc.address)


@pytest.mark.full  # ~3 min on 2 cores: the polish stages (the polish-only one on the hole scene) and warm starts
def test_batched_plans_with_polish_and_warm_starts_equal_lone_plans(model):
    opts = {**OPTS, "polish.steps": 3, "polish.only_steps": 2, "polish.fine_steps": 2}
    planner, reqs = requests(model, opts)
    assert planner.spec.polish_only  # the hole scene runs the polish-only stage, the others skip it
    warm = WarmStart(np.full(planner.dim, 0.3, np.float32), np.float32(0.5))
    warms = [None, warm, warm]
    lone = [planner.plan(s, t, k, warm=w, iterations=n)[0] for (s, t, k, n), w in zip(reqs, warms, strict=True)]
    batch, _ = planner.plan_batch(*zip(*reqs, strict=True), warms=warms, batch_size=BATCH)
    for a, b in zip(lone, batch, strict=True):
        same_plan(a, b)
