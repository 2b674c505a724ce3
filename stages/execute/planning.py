"""The planner as the MPC loop uses it: one compiled :class:`Planner` per setting, tasks cached per goal,
replans with their own budget, and warm starts.

The first plan of a run is cold with the plan config's ``iterations`` (the thesis's 70). Every later
replan runs ``replan_iterations`` GMMVI iterations with ``replan_samples`` samples per component (0:
as the first plan; never more than the first plan's), from the prior (cold) or, with ``warm_start``,
from the plan being executed.

Warm start (ours; sampling MPC such as MPPI or DIAL-MPC shifts its last solution the same way): a
replan that starts ``elapsed`` control steps after the plan being executed begins the GMM from that
plan moved to the new start. ``warm_init`` encode: the rest of the old plan (its steps elapsed.. on) is
encoded with the autoregressive VAE's encoder from the *new* start's context into the first latents;
the latents past the old plan's end repeat its last latent. ``shift``: the old latents, the used-up
ones dropped. That vector is the mean of component 0, whose standard deviation is ``warm_std`` (wider
than the final GMM's); the other components are drawn from the prior as in a cold start, so the
optimisation can still leave the old solution. A model without an encoder always plans cold.

Context clip (ours, ``context_clip``, execute key ``mpc.context_clip``): the autoregressive VAE decodes
from the last two measured steps in its context form, and its training data came from a model-based
controller that keeps the body flat (dataset roll / pitch std 0.002 / 0.003 rad, base height std 1.2
cm). The policy walks with 0.03-0.09 rad of roll and pitch: 10-45 std outside anything the decoder has
seen. From such contexts every plan of a replan (the 5 x 20 replans, the polish, and the thesis's 70 x 50
alike) had feet sliding through the whole horizon (Crosswalk seed 1 at 5 s: reward -181 k, of it -164 k
slip and -11 k latents out of range, against -5 k to -20 k normally); the policy then lagged, and the next
context was worse. With ``context_clip`` k > 0 every plan's decoder context is clipped to the training
mean +- k std per column (contacts untouched); the measured absolute state (where the plan starts) is
unchanged. Default 3 (execute config); measured in docs/history.md ("Context clip").

Fallback (ours, ``fallback``): a replan whose best plan still puts a foot into a step obstacle or the
body into an obstacle (the planner's exact-geometry violation counts) is planned again, cold, with the
first plan's samples and ``fallback_iterations`` GMMVI iterations (0: the first plan's, the thesis's 70
iterations x 50 samples), and the better of the two is kept (fewer violation steps, then the higher
reward). In Crosswalk runs 1-3 of 45 cheap replans had such plans, and they caused most of the
foot-in-hole steps; the extra optimisation is paid only for those. The execute default is 20 iterations: with the context clip, Crosswalk success was the same as with 70 (tuning seeds
0-5 5 of 6 both; held-out 100-119 16 vs 15 of 20, 5 fallbacks in 880 replans either way) and the
longest replan 4.9 s instead of 13.0 s (2-core CPU, 2 eval workers).
``fallback_within_s`` (set by ``execute --realtime`` to the replan interval): the re-plan is skipped
when it is expected to take longer than that (the last fallback's time, else the first plan's scaled by
the iteration counts), i.e. when its answer could not come before the next replan slot. On the 2-core CPU (first plan about 10 s) a realtime slalom with the fallback reached 1 of 6 goals
with 1663 collision steps (three 10-15 s re-plans, 35 missed slots); the robot walks on its old plan
past its end meanwhile. The skipped re-plans are counted (``fallbacks_skipped``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from stages.plan import service
from stages.plan.planner import Planner, WarmStart, build_task, moving_obstacles, shared_planner
from stages.plan.stage import horizon_steps, planner_spec
from stages.robot.constants import CONTROL_DT
from stages.robot.representation import CONTACT
from stages.vae.api import StartState


def cached_planner(model: Any, spec: Any) -> Planner:
    """The planner of this process for (model, spec) (:func:`stages.plan.planner.shared_planner`: runs in one
    process compile each planner once), or, where this process was pointed at a planner service
    (:func:`stages.plan.service.use_service`: ``gmmloco eval`` workers with the service on), a
    :class:`stages.plan.service.RemotePlanner` that plans there."""
    client = service.current_client()
    return client.planner(model, spec) if client is not None else shared_planner(model, spec)


class MpcPlanner:
    """``plan(request) -> (PlanResult numpy, seconds, warm)`` for :func:`stages.execute.mpc.mpc_step`.

    ``key``: the PRNG key; every plan uses the next split of it. ``seconds`` is the wall time of the
    whole replan (task, warm start, optimisation, results back on the host)."""

    def __init__(self, model: Any, scenario: Any, plan_cfg: dict[str, Any], *, key: Any, replan_steps: int,
                 replan_iterations: int = 0, replan_samples: int = 0, warm_start: bool = False,
                 warm_std: float = 0.5, warm_init: str = "encode", fallback: bool = False,
                 fallback_iterations: int = 0, fallback_within_s: float | None = None,
                 context_clip: float = 0.0):
        self.model = model
        self._clip = context_bounds(model, context_clip)
        self.fallback = bool(fallback)
        self.fallback_within_s = fallback_within_s
        self.first_seconds: float | None = None  # wall time of the first plan
        self.fallback_seconds: float | None = None  # wall time of the last fallback re-plan
        self.fallbacks = 0  # replans planned again with the fallback budget
        self.fallbacks_kept = 0  # ... whose second plan was kept
        self.fallbacks_skipped = 0  # ... not planned again: the expected time did not fit fallback_within_s
        self.key = key
        self.scenario = scenario
        self.cfg = plan_cfg
        T = horizon_steps(plan_cfg, model.dt)
        self.horizon_steps = T
        spec = planner_spec(plan_cfg, model.kind, T)
        self.first = cached_planner(model, spec)
        self.first_iterations = spec.iterations
        self.warm_start = bool(warm_start) and hasattr(model, "steps_per_latent") and hasattr(model, "encode")
        self.warm_std = float(warm_std)
        self.warm_init_mode = warm_init
        # a replan never gets more than the first plan (--iterations 3 makes every plan short); the
        # iteration counts are runtime inputs, so only another sample count is another compiled planner
        self.replan_iterations = min(int(replan_iterations) or spec.iterations, spec.iterations)
        replan_samples = min(int(replan_samples) or spec.samples_per_component, spec.samples_per_component)
        self.replan = (self.first if replan_samples == spec.samples_per_component
                       else cached_planner(model, dataclasses.replace(spec, samples_per_component=replan_samples)))
        # the fallback: cold, the first plan's planner and samples, fallback_iterations GMMVI iterations
        # (0: the first plan's)
        self.fallback_iterations = min(int(fallback_iterations) or spec.iterations, spec.iterations)
        if self.warm_start:
            n = model.steps_per_latent
            self._enc_windows = max(0, (T - int(replan_steps)) // n)
            self._latents = model.num_latents(T)
            self._encode = jax.jit(self._warm_mean)
        self._tasks: dict[Any, Any] = {}
        motions = [m for ms in getattr(scenario, "motions", ()) for m in ms if m is not None]
        self._moving = bool(motions)
        # waypoint motions change their linearisation from replan to replan (constant velocities do not)
        self._waypoints = any(m.waypoints for m in motions)

    # -- tasks ----------------------------------------------------------------------------------

    def task(self, goal: Any, old_ref: Any = None, old_mask: Any = None, t0: float = 0.0) -> Any:
        """The runtime task for a goal (geodesic field and obstacle arrays computed once per goal), with
        this replan's old reference and start time ``t0`` (s; moving obstacles are where they are then:
        a waypoint motion is linearised at t0 for every replan, :func:`stages.plan.planner.moving_obstacles`)."""
        key = None if goal is None else (float(goal[0]), float(goal[1]))
        if key not in self._tasks:
            sc = self.scenario if goal is None else self.scenario.with_goals(end=goal, mid=None, end_yaw=None)
            self._tasks[key] = build_task(sc, self.cfg, self.horizon_steps)
        base = self._tasks[key]
        f = np.float32
        changes: dict[str, Any] = {"t0": f(t0)} if self._moving else {}  # static scenes: t0 changes nothing
        if self._waypoints:
            changes["obstacles"] = moving_obstacles(self.scenario, t0, base.obstacles.capacity)
        if old_ref is not None:
            changes |= {"old_ref": type(base.old_ref)(*(np.asarray(a, f) for a in old_ref)),
                        "old_ref_mask": np.asarray(old_mask, f)}
        return base.replace(**changes) if changes else base

    # -- warm start -----------------------------------------------------------------------------

    def _warm_mean(self, rel_head: Any, context: Any, last_latent: Any) -> Any:
        z_head = self.model.encode(rel_head, context=context) if self._enc_windows else jnp.zeros((0,), jnp.float32)
        tail = jnp.tile(last_latent, self._latents - self._enc_windows)
        return jnp.concatenate([z_head, tail])

    def warm_init(self, request: Any) -> WarmStart | None:
        prev = request.previous
        if not self.warm_start or prev is None:
            return None
        n = self.model.steps_per_latent
        last = np.asarray(prev.best_z, np.float32).reshape(-1, self.model.latent_dim)
        if self.warm_init_mode == "shift":  # drop the latents the elapsed steps used up, repeat the last one
            k = min(int(round(request.elapsed / n)), last.shape[0])
            mean = np.concatenate([last[k:], np.repeat(last[-1:], k, 0)]).reshape(-1)
            return WarmStart(mean=mean.astype(np.float32), std=np.float32(self.warm_std))
        rel = np.asarray(prev.best_rel, np.float32)
        need = self._enc_windows * n
        idx = np.clip(int(request.elapsed) + np.arange(need), 0, rel.shape[0] - 1)
        mean = self._encode(jnp.asarray(rel[idx]), jnp.asarray(request.start.context, jnp.float32), jnp.asarray(last[-1]))
        return WarmStart(mean=np.asarray(mean, np.float32), std=np.float32(self.warm_std))

    # -- planning -------------------------------------------------------------------------------

    def compile(self, start: StartState, goal: Any) -> float:
        """Compile the first-plan and replan planners before the timed loop; returns the seconds it took."""
        task, key = self.task(goal), self.key
        secs = self.first.compile(start, task, key)
        dummy = WarmStart(np.zeros(self.replan.dim, np.float32), np.float32(self.warm_std)) if self.warm_start else None
        secs += self.replan.compile(start, task, key, warm=dummy)  # 0 when it is the first plan's, compiled
        if self.warm_start:
            t0 = time.perf_counter()
            self._encode(jnp.zeros((self._enc_windows * self.model.steps_per_latent, 22), jnp.float32),
                         jnp.asarray(start.context, jnp.float32), jnp.zeros(self.model.latent_dim, jnp.float32))
            secs += time.perf_counter() - t0
        return secs

    def plan(self, request: Any) -> tuple[Any, float, bool]:
        self.key, key = jax.random.split(self.key)
        t0 = time.perf_counter()
        task = self.task(request.goal, request.old_ref, request.old_mask, t0=request.start_step * CONTROL_DT)
        if self._clip is not None:
            request = request._replace(start=clip_context(request.start, *self._clip))
        warm = self.warm_init(request)
        first = request.previous is None
        planner, n = (self.first, self.first_iterations) if first else (self.replan, self.replan_iterations)
        res, secs = planner.plan(request.start, task, key, warm=warm, iterations=n)
        if first:
            self.first_seconds = secs
        if self.fallback and not first and violation_steps(res) > 0:
            if self._fallback_fits():
                res = self._plan_again(request, task, res)
            else:
                self.fallbacks_skipped += 1
        return res, time.perf_counter() - t0, warm is not None

    def _fallback_fits(self) -> bool:
        """Whether a fallback re-plan is expected to finish within ``fallback_within_s``: the last one's
        time, else the first plan's scaled by the iteration counts."""
        if self.fallback_within_s is None:
            return True
        expect = self.fallback_seconds
        if expect is None and self.first_seconds is not None:
            expect = self.first_seconds * self.fallback_iterations / self.first_iterations
        return expect is not None and expect <= self.fallback_within_s

    def _plan_again(self, request: Any, task: Any, res: Any) -> Any:
        """The fallback: plan cold with the fallback budget; the better of the two plans."""
        self.key, key = jax.random.split(self.key)
        again, self.fallback_seconds = self.first.plan(request.start, task, key, iterations=self.fallback_iterations)
        self.fallbacks += 1
        if (violation_steps(again), -float(again.best_reward)) < (violation_steps(res), -float(res.best_reward)):
            self.fallbacks_kept += 1
            return again
        return res


def context_bounds(model: Any, k: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(low, high) [35] of the context columns the decoder saw in training, mean +- k std (contact columns
    unbounded); None when k <= 0 or the model has no context statistics (the spline VAE)."""
    norm = getattr(model, "norm", None)
    if k <= 0 or norm is None or not hasattr(norm, "mean"):
        return None
    mean, std = np.asarray(norm.mean, np.float32), np.asarray(norm.std, np.float32)
    lo, hi = mean - k * std, mean + k * std
    lo[CONTACT], hi[CONTACT] = -np.inf, np.inf
    return lo, hi


def clip_context(start: StartState, lo: np.ndarray, hi: np.ndarray) -> StartState:
    """The start with its decoder context clipped into [lo, hi] (the measured state stays as it is)."""
    return start._replace(context=np.clip(np.asarray(start.context, np.float32), lo, hi))


def violation_steps(result: Any) -> int:
    """Steps of a plan result's best plan with the body in an obstacle or a foot down in a step obstacle."""
    v = result.violations
    return int(v["obstacle_violation_steps"]) + int(v["step_obstacle_violation_steps"])
