"""The jitted planner (Algorithm 2): GMMVI over a VAE's latent parameterisation, one compiled call.

Build once for (VAE, horizon, K, S, iterations, reward statics), then call it with new start states,
goals, weights, obstacles or an old MPC reference -- these are runtime inputs (:class:`Task`,
``StartState``, the PRNG key) and do not recompile; the planner compiles again only if array shapes
change (e.g. a scenario with more obstacles than the padded capacity)::

    planner = Planner(model, PlannerSpec(horizon_steps=100, iterations=70))
    task = build_task(scenario, config, planner.horizon_steps)   # padded obstacle arrays, goals, weights
    result, seconds = planner(start, task, jax.random.PRNGKey(0))   # device arrays, wall seconds
    # MPC replan: new start, next goal, the old plan to match over the expected delay (no recompile)
    ref, valid = align_old_reference(old_plan_abs, elapsed_steps, planner.horizon_steps)
    task = task.replace(goal_end=np.float32(next_goal), old_ref=ref,
                        old_ref_mask=delay_mask(planner.horizon_steps, delay_steps, valid))
    result, seconds = planner.plan(new_start, task, key)            # numpy PlanResult
    # warm start: component 0 begins at a given mean (e.g. the previous plan moved to the new start)
    result, seconds = planner.plan(new_start, task, key, warm=WarmStart(mean, std))
    # many requests in one call (the vmap of the same computation; each result = its lone plan, to float
    # tolerance), padded to a fixed batch size so that one compilation serves every batch
    results, seconds = planner.plan_batch(starts, tasks, keys, iterations, batch_size=16)

The result holds the decoded best sample of the final iteration (Algorithm 2, line 9: the samples the
last iteration drew and scored), the best of those per component, a few samples of the final mixture
for plots, the final GMM and the per-iteration trace.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from stages.plan import gmmvi
from stages.plan.navigation import DEFAULT_GOAL_DISTANCE, goal_field
from stages.plan.obstacles import capacity_for, make_obstacles
from stages.plan.rewards import (
    DEFAULT_BASE_POINTS,
    DEFAULT_KNEE_OFFSET,
    DEFAULT_TOLERANCES,
    REWARD_NAMES,
    RewardStatic,
    Task,
    term_active,
    term_is_void,
    total_reward,
    violations,
)
from stages.robot.representation import AbsTrajectory
from stages.vae.api import Decoded, StartState


@dataclasses.dataclass(frozen=True)
class PlannerSpec:
    """Static planner settings (Table A.13 defaults). Changing any of these compiles a new planner."""

    horizon_steps: int
    num_components: int = 5
    samples_per_component: int = 50
    iterations: int = 200
    plot_samples: int = 5
    diagonal: bool = True
    init_std: float = 2.0
    prior_mean: float = 0.0
    prior_scale: float = 1.0
    gmmvi: gmmvi.Config = gmmvi.Config()
    reward: RewardStatic = RewardStatic()
    progress_reports: int = 0  # > 0: report (iteration, best log density) to the Planner's ``progress`` about
    # this many times a plan (every max(1, iterations // progress_reports) iterations, worked out at run time)
    polish_steps: int = 0  # > 0: Adam steps on log p~ from each component's best final sample (ours)
    polish_lr: float = 0.1
    polish_components: int = 0  # polish only the best this many components (0: all K)
    # reward terms that act in a second polish stage only (ours): the GMMVI run and the first
    # ``polish_steps`` leave them out, then ``polish_only_steps`` more Adam steps climb the full reward
    # from there; they refine the plan found without changing where it goes (no polish: they are off)
    polish_only: tuple[str, ...] = ()
    polish_only_steps: int = 0
    # then ``polish_fine_steps`` more at ``polish_fine_lr`` (a fresh Adam, full reward; only where the
    # second stage runs): at polish_lr Adam moves every latent dimension ~0.1 a step and stops finding
    # better points within a few hundred steps, while a foot 2 cm inside a hole needs a finer move
    polish_fine_steps: int = 0
    polish_fine_lr: float = 0.02
    # which component's best sample is the plan (ours; "reward": Algorithm 2 line 9, the highest reward):
    # "feasible" takes, among the components within ``select_band`` x |best reward| of the best, the one
    # with the fewest exact violation steps (obstacles + feet down in holes), then the fewest goals
    # missed by more than ``select_reach`` m (the end goal at the last step, the mid goal at its closest
    # approach; 0 = not counted), then the highest reward
    select: str = "reward"  # one of SELECT_RULES
    select_band: float = 0.25
    select_reach: float = 0.0
    select_clean_band: float = 0.0  # a clean plan (no violation, no goal missed) within this x |best| wins


#: the GMMVI iteration budgets one compiled planner serves: the iteration count is a runtime input up to
#: this many (the trace arrays keep this many rows), so scenes with other budgets (two_goal 200, the hole
#: scenes 600, an MPC first plan 70 and its fallback 20) share it; a larger budget gets the next power of two
ITERATION_CAPACITY = 1024


def iteration_capacity(iterations: int) -> int:
    """The static iteration bound of a planner whose plans run up to ``iterations`` GMMVI iterations."""
    n = max(int(iterations), ITERATION_CAPACITY)
    return 1 << (n - 1).bit_length()


#: plan selection rules (PlannerSpec.select; plan config select.rule, execute mpc.select)
SELECT_RULES = ("reward", "feasible")


def select_feasible(reward: Any, violation_steps: Any, band: float, goals_missed: Any = None,
                    clean_band: float = 0.0) -> Any:
    """Index of the plan among candidates [K]: of those whose reward is within ``band`` x |best| of the
    best, the fewest violation steps, then the fewest ``goals_missed`` [K] (if given), then the highest
    reward (feasibility first, as in constrained evolutionary search; the band keeps a plan that gives
    the task up from winning for having no violation). The goal rewards are Huber distances, nearly flat
    within 0.2 m of a goal, so two clean plans that end 0.10 and 0.16 m away can rank either way.

    Before that, with ``goals_missed`` given: a clean plan (no violation step, no goal missed) within
    ``clean_band`` x |best| of the best wins over every plan that is not, highest reward first (a
    Step Checkerboard plan clean and at its goal 45 % below the best lost to one 0.19 m short)."""
    best = jnp.max(reward)
    near = reward >= best - band * jnp.abs(best)

    def fewest(ok: Any, count: Any) -> Any:
        c = jnp.where(ok, count, jnp.iinfo(jnp.int32).max)
        return ok & (c == jnp.min(c))

    ok = fewest(near, violation_steps)
    if goals_missed is None:
        return jnp.argmax(jnp.where(ok, reward, -jnp.inf))
    ok = fewest(ok, goals_missed)
    clean = (violation_steps == 0) & (goals_missed == 0) & (reward >= best - max(band, clean_band) * jnp.abs(best))
    return jnp.argmax(jnp.where(jnp.where(jnp.any(clean), clean, ok), reward, -jnp.inf))


def goals_missed(abs_traj: AbsTrajectory, task: Task, reach: float) -> Any:
    """How many active goals a plan misses by more than ``reach`` m: the end goal by the last step's base
    xy, the mid goal by the closest approach (the open-loop success rule of stages.eval.aggregate)."""
    xy = abs_traj.base_pos[:, :2]
    end = jnp.linalg.norm(xy[-1] - task.goal_end) > reach
    mid = jnp.min(jnp.linalg.norm(xy - task.goal_mid, axis=-1)) > reach
    return (end * (task.goal_end_active > 0)).astype(jnp.int32) + (mid * (task.goal_mid_active > 0)).astype(jnp.int32)


class WarmStart(NamedTuple):
    """A GMM start from a known solution: component 0 at ``mean`` [D] with standard deviation ``std``
    [] in every dimension; the other components are drawn from the prior as in a cold start."""

    mean: Any
    std: Any


class PlanResult(NamedTuple):
    """Planner output (device arrays from ``__call__``, numpy from ``plan``). T = horizon steps."""

    best_z: Any  # [D]
    best_reward: Any  # []
    best_terms: dict  # {name: weighted value}
    best_rel: Any  # [T, 22]
    best_abs: AbsTrajectory  # T steps
    violations: dict  # obstacle_violation_steps, step_obstacle_violation_steps
    component_z: Any  # [K, D] best sample of the final iteration per component
    component_reward: Any  # [K]
    component_abs: AbsTrajectory  # [K, T, ...]
    sample_abs: AbsTrajectory  # [P, T, ...] mixture samples for plots
    gmm: gmmvi.GMM
    trace: dict  # per-iteration arrays (see gmmvi.fit) incl. best_aux = weighted terms of the best sample


def _f32(tree: Any) -> Any:
    """float32 copies on the default device, transferred in one call."""
    return jax.device_put(jax.tree.map(lambda a: np.asarray(a, np.float32), tree))


def _crop(d: Decoded, T: int) -> Decoded:
    if d.rel.shape[0] == T:
        return d
    return d._replace(rel=d.rel[:T], abs=AbsTrajectory(*(a[:T] for a in d.abs)))


class Planner:
    """Callable planner for one latent model and :class:`PlannerSpec`; see the module docstring.

    ``progress``: callable(iteration, best_log_density), called about ``spec.progress_reports`` times a plan.

    The GMMVI iteration count is a runtime input (``iterations=`` of :meth:`plan`, default
    ``spec.iterations``, at most :attr:`max_iterations`): one compilation serves every budget."""

    def __init__(self, model: Any, spec: PlannerSpec, progress: Any = None):
        self.model = model
        self.spec = spec
        self.horizon_steps = int(spec.horizon_steps)
        self.dim = int(model.param_dim(self.horizon_steps))
        self.max_iterations = iteration_capacity(spec.iterations)
        self.trace_count = 0
        self.compile_seconds: list[float] = []
        self._compiled: dict[Any, Any] = {}
        self._jitted = jax.jit(self._impl)
        # plan_batch: the vmap of _impl over a batch, cold and warm-started (two compilations per batch size)
        self._batched = {False: jax.jit(jax.vmap(lambda s, t, k, n: self._impl(s, t, k, n))),
                         True: jax.jit(jax.vmap(lambda s, t, k, n, w: self._impl(s, t, k, n, w)))}
        self._progress = progress
        self.decode_jit = jax.jit(self.decode)
        self._terms_fn = jax.jit(jax.vmap(lambda z, s, t: self.log_density(s, t, z)[1], in_axes=(0, None, None)))

    def _on_iteration(self, i: Any, value: Any) -> None:
        if self._progress is not None:
            self._progress(int(i), float(value))

    # -- the compiled function ---------------------------------------------------------------

    def decode(self, z: Any, start: StartState) -> Decoded:
        return _crop(self.model.decode(z, start, self.horizon_steps), self.horizon_steps)

    def log_density(self, start: StartState, task: Task, z: Any, static: RewardStatic | None = None) -> tuple[Any, dict]:
        """log p~(z) = sum_k w_k r_k(decode(z)) and the weighted terms (Algorithm 2, lines 4-5)."""
        return total_reward(self.decode(z, start), start, task, self.spec.reward if static is None else static)

    def _impl(self, start: StartState, task: Task, key: Any, iterations: Any,
              warm: WarmStart | None = None) -> PlanResult:
        self.trace_count += 1  # runs only while tracing: counts compilations
        sp = self.spec
        K, D = sp.num_components, self.dim
        k_init, k_fit, k_plot = jax.random.split(key, 3)
        gmm = gmmvi.init(k_init, K, D, prior_mean=sp.prior_mean, prior_scale=sp.prior_scale,
                         init_std=sp.init_std, diagonal=sp.diagonal)
        if warm is not None:
            std0 = jnp.broadcast_to(warm.std, (D,))
            gmm = gmm.replace(means=gmm.means.at[0].set(warm.mean),
                              chols=gmm.chols.at[0].set(std0 if sp.diagonal else jnp.diag(std0)))

        # polish-only terms that are computed and can be non-zero here (a scene without holes plans exactly
        # as without the hole-margin stage); without a polish they are off altogether
        only = tuple(t for t in sp.polish_only if t not in sp.reward.skip and not term_is_void(t, task))
        static_fit = dataclasses.replace(sp.reward, skip=tuple(sp.reward.skip) + only) if only else None

        def ld_fit(z):  # the GMMVI run's log density: without the polish-only terms
            return self.log_density(start, task, z, static_fit)

        def ld(z):
            return self.log_density(start, task, z)

        every = jnp.maximum(1, iterations // max(1, sp.progress_reports))
        gmm, trace, (xs, vals, terms) = gmmvi.run(
            ld_fit, gmm, k_fit, self.max_iterations, sp.samples_per_component, sp.gmmvi, has_aux=True,
            callback=self._on_iteration if sp.progress_reports > 0 else None, callback_every=every,
            keep_last_batch=True, iterations=iterations)
        # Algorithm 2 line 9: the best of the final iteration's samples (and the best of each component)
        comp_idx = jnp.argmax(vals, axis=1)
        comp_z = xs[jnp.arange(K), comp_idx]
        comp_reward = vals[jnp.arange(K), comp_idx]
        if sp.polish_steps > 0:
            m = K if sp.polish_components <= 0 else min(int(sp.polish_components), K)
            order = jnp.argsort(-comp_reward)
            top, rest = order[:m], order[m:]
            full = lambda z: ld(z)[0]
            z_top, r_top = polish(lambda z: ld_fit(z)[0], comp_z[top], comp_reward[top], sp.polish_steps, sp.polish_lr)
            if only:  # then on the full reward, the polish-only terms included, where one of them can act
                def refine(carry):
                    z, _, creward = carry
                    r = jax.vmap(full)(z)
                    for steps, lr in ((sp.polish_only_steps, sp.polish_lr), (sp.polish_fine_steps, sp.polish_fine_lr)):
                        if steps > 0:
                            z, r = polish(full, z, r, steps, lr)
                    return z, r, creward.at[rest].set(jax.vmap(full)(comp_z[rest]))  # the unpolished ones too

                # a scene with no shape a polish-only term looks at (padded arrays only: no hole) plans as
                # if the stage did not exist (the term is 0 there, so the rewards are the same)
                acts = jnp.any(jnp.stack([term_active(t, task) for t in only]))
                z_top, r_top, comp_reward = jax.lax.cond(acts, refine, lambda c: c, (z_top, r_top, comp_reward))
            comp_z, comp_reward = comp_z.at[top].set(z_top), comp_reward.at[top].set(r_top)
        zs = jnp.concatenate([comp_z, gmmvi.sample(gmm, k_plot, sp.plot_samples)], 0)
        rels, abss = jax.vmap(lambda z: (lambda d: (d.rel, d.abs))(self.decode(z, start)))(zs)
        pick = lambda tree, idx: jax.tree.map(lambda a: a[idx], tree)
        comp_abs = pick(abss, jnp.arange(K))
        violations_of = lambda rel, ab: violations(Decoded(rel=rel, abs=ab, latents=None, aux={}), task)
        if sp.select == "feasible":
            comp_v = jax.vmap(violations_of)(rels[:K], comp_abs)
            missed = (jax.vmap(lambda ab: goals_missed(ab, task, sp.select_reach))(comp_abs)
                      if sp.select_reach > 0 else None)
            best_k = select_feasible(comp_reward, comp_v["obstacle_violation_steps"] + comp_v["step_obstacle_violation_steps"],
                                     sp.select_band, missed, sp.select_clean_band)
            best_v = pick(comp_v, best_k)
        else:
            best_k = jnp.argmax(comp_reward)
            best_v = violations_of(rels[best_k], pick(abss, best_k))
        # polished samples have no terms from the run; unpolished ones are the run's own final samples
        best_terms = (ld(comp_z[best_k])[1] if sp.polish_steps > 0
                      else jax.tree.map(lambda a: a[best_k, comp_idx[best_k]], terms))
        return PlanResult(comp_z[best_k], comp_reward[best_k], best_terms, rels[best_k], pick(abss, best_k),
                          best_v, comp_z, comp_reward, comp_abs,
                          pick(abss, jnp.arange(K, K + sp.plot_samples)), gmm, trace)

    # -- calling ------------------------------------------------------------------------------

    def _iterations(self, iterations: int | None) -> int:
        n = self.spec.iterations if iterations is None else int(iterations)
        if not 1 <= n <= self.max_iterations:
            raise ValueError(f"iterations must be in [1, {self.max_iterations}] for this planner, got {n}")
        return n

    def _prepare(self, start: StartState, task: Task, key: Any, warm: WarmStart | None = None,
                 iterations: int | None = None) -> tuple:
        args = (_f32(StartState(*start)), _f32(task), jax.device_put(np.asarray(key, np.uint32)),
                jax.device_put(np.int32(self._iterations(iterations))))
        return args if warm is None else (*args, _f32(WarmStart(*warm)))

    @staticmethod
    def _signature(args: tuple) -> Any:
        leaves, tree = jax.tree.flatten(args)
        return tree, tuple((a.shape, str(a.dtype)) for a in leaves)

    def compile(self, start: StartState, task: Task, key: Any, warm: WarmStart | None = None,
                iterations: int | None = None) -> float:
        """Compile for these input shapes (no-op if done); returns the seconds it took (0 if cached).
        Cold and warm-started calls are two compilations; iteration counts are not."""
        args = self._prepare(start, task, key, warm, iterations)
        sig = self._signature(args)
        if sig in self._compiled:
            return 0.0
        t0 = time.perf_counter()
        self._compiled[sig] = self._jitted.lower(*args).compile()
        dt = time.perf_counter() - t0
        self.compile_seconds.append(dt)
        return dt

    def __call__(self, start: StartState, task: Task, key: Any, warm: WarmStart | None = None,
                 iterations: int | None = None) -> tuple[PlanResult, float]:
        """Run one optimisation of ``iterations`` GMMVI iterations (default ``spec.iterations``),
        compiling first if needed. Returns (device result, seconds from the host inputs to the result on
        the device, compilation excluded); the trace has one row per iteration run."""
        return self._run(start, task, key, warm, iterations, jax.block_until_ready)

    def plan(self, start: StartState, task: Task, key: Any, warm: WarmStart | None = None,
             iterations: int | None = None) -> tuple[PlanResult, float]:
        """Like ``__call__`` but the result is numpy arrays: (result, seconds)."""
        return self._run(start, task, key, warm, iterations, jax.device_get)

    def _run(self, start: StartState, task: Task, key: Any, warm: WarmStart | None, iterations: int | None,
             finish: Any) -> tuple[PlanResult, float]:
        self.compile(start, task, key, warm, iterations)
        t0 = time.perf_counter()
        args = self._prepare(start, task, key, warm, iterations)
        out = finish(self._compiled[self._signature(args)](*args))
        seconds = time.perf_counter() - t0
        return _crop_trace(out, self._iterations(iterations)), seconds

    # -- batches -------------------------------------------------------------------------------

    def _prepare_batch(self, starts: Sequence[StartState], tasks: Sequence[Task], keys: Sequence[Any],
                       iterations: Sequence[int], warms: Sequence[WarmStart] | None) -> tuple:
        """Host arrays of one batch stacked along a new leading axis, on the device (one transfer)."""
        sig = None
        for t in tasks:
            leaves, tree = jax.tree.flatten(t)
            s = (tree, tuple(np.shape(a) for a in leaves))
            if sig is not None and s != sig:
                raise ValueError("the tasks of one batch must have the same array shapes (the same obstacle "
                                 "capacities and horizon); plan them in separate batches")
            sig = s

        def stack(trees: Sequence[Any], dtype: Any = np.float32) -> Any:
            return jax.tree.map(lambda *a: np.stack([np.asarray(x, dtype) for x in a]), *trees)

        args = (stack([StartState(*s) for s in starts]), stack(list(tasks)), stack(list(keys), np.uint32),
                np.asarray(iterations, np.int32))
        if warms is not None:
            args = (*args, stack([WarmStart(*w) for w in warms]))
        return jax.device_put(args)

    def compile_batch(self, start: StartState, task: Task, key: Any, batch_size: int, warm: WarmStart | None = None) -> float:
        """Compile :meth:`plan_batch` for batches of ``batch_size`` requests shaped like this one (no-op if
        done); returns the seconds it took (0 if cached). Cold and warm-started batches are two compilations."""
        B = int(batch_size)
        args = self._prepare_batch([start] * B, [task] * B, [key] * B, [self.spec.iterations] * B,
                                   None if warm is None else [warm] * B)
        return self._compile_batched(args, warm is not None)

    def _compile_batched(self, args: tuple, warm: bool) -> float:
        sig = ("batch", warm, self._signature(args))
        if sig in self._compiled:
            return 0.0
        t0 = time.perf_counter()
        self._compiled[sig] = self._batched[warm].lower(*args).compile()
        dt = time.perf_counter() - t0
        self.compile_seconds.append(dt)
        return dt

    def plan_batch(self, starts: Sequence[StartState], tasks: Sequence[Task], keys: Sequence[Any],
                   iterations: Sequence[int | None] | None = None, warms: Sequence[WarmStart | None] | None = None,
                   batch_size: int | None = None) -> tuple[list[PlanResult], float]:
        """Plan many requests at once: the vmap of the planner over (start, task, key, iterations[, warm]).

        Element i is the plan ``plan(starts[i], tasks[i], keys[i], warms[i], iterations[i])`` gives, to
        float tolerance (the same computation, batched; a while loop of per-element iteration counts runs
        until the longest is done, the finished elements masked). The tasks must share their array shapes
        (every scene within the plan config's capacities does). Requests with a :class:`WarmStart` run as
        a batch of their own through the warm-started variant (its own compilation), the rest cold.
        Every call is padded to ``batch_size`` requests (default: the number given; more are split into
        several calls) by repeating the last one, whose copies are dropped, so one compilation per
        ``batch_size`` (and cold / warm) serves every batch. Returns (numpy results in the order given,
        each trace cut to its own iteration count; wall seconds of the whole batch, compilation excluded).
        """
        n = len(starts)
        if not (len(tasks) == len(keys) == n) or (iterations is not None and len(iterations) != n) or (
                warms is not None and len(warms) != n):
            raise ValueError("plan_batch: starts, tasks, keys (and iterations, warms if given) must have one entry per request")
        if self.spec.progress_reports > 0:
            raise ValueError("plan_batch does not report progress: build the planner with progress_reports=0")
        B = int(batch_size or n)
        if B < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        iters = [self._iterations(None if iterations is None else iterations[i]) for i in range(n)]
        warms = list(warms) if warms is not None else [None] * n
        groups = [[i for i in range(n) if warms[i] is None], [i for i in range(n) if warms[i] is not None]]
        out: list[PlanResult | None] = [None] * n
        seconds = 0.0
        for warm, idx in zip((False, True), groups, strict=True):
            for c in range(0, len(idx), B):
                real = idx[c:c + B]
                chunk = real + [real[-1]] * (B - len(real))  # padding: copies of the last request
                t0 = time.perf_counter()
                args = self._prepare_batch([starts[i] for i in chunk], [tasks[i] for i in chunk], [keys[i] for i in chunk],
                                           [iters[i] for i in chunk], [warms[i] for i in chunk] if warm else None)
                compiling = self._compile_batched(args, warm)
                res = jax.device_get(self._compiled[("batch", warm, self._signature(args))](*args))
                seconds += time.perf_counter() - t0 - compiling
                for j, i in enumerate(real):
                    out[i] = _crop_trace(jax.tree.map(lambda a, j=j: a[j], res), iters[i])
        return out, seconds  # type: ignore[return-value]

    @property
    def num_compilations(self) -> int:
        return self.trace_count

    def terms(self, zs: Any, start: StartState, task: Task) -> dict[str, np.ndarray]:
        """Weighted reward terms of a batch of samples zs [B, D] (numpy dict of [B] arrays)."""
        s, t = _f32(StartState(*start)), _f32(task)
        return jax.device_get(self._terms_fn(jnp.asarray(zs, jnp.float32), s, t))


#: compiled planners of this process, by (model, spec): runs in one process (``gmmloco eval`` workers, a
#: planner service) compile each planner once. The iteration count is a runtime input of a planner, so
#: specs that differ only in it share one (callers pass ``iterations=`` to every plan; see Planner.plan)
_PLANNERS: dict[tuple[int, Any], Planner] = {}


def shared_planner(model: Any, spec: PlannerSpec) -> Planner:
    """This process's :class:`Planner` for ``model`` and ``spec`` (made on first use, then reused)."""
    key = (id(model), dataclasses.replace(spec, iterations=iteration_capacity(spec.iterations)))
    if key not in _PLANNERS:
        _PLANNERS[key] = Planner(model, spec)
    return _PLANNERS[key]


def _crop_trace(res: PlanResult, n: int) -> PlanResult:
    """The result with its per-iteration trace cut to the ``n`` iterations that ran."""
    return res._replace(trace=jax.tree.map(lambda a: a[:n], res.trace))


def polish(value: Any, zs: Any, values: Any, steps: int, lr: float) -> tuple[Any, Any]:
    """Local refinement (ours): ``steps`` Adam steps of gradient ascent on ``value`` from each of zs [K, D]
    (all K at once), keeping the best point each run has visited. GMMVI finds the basin; the final
    samples are still a few hundred reward units below its optimum, which a few gradient steps recover at
    the cost of K single samples per step. Returns (z [K, D], value [K]), never worse than the inputs."""
    opt = optax.adam(lr)
    grad = jax.vmap(jax.value_and_grad(value))

    def body(carry, _):
        z, state, best_z, best_v = carry
        v, g = grad(z)
        better = v > best_v
        best_z = jnp.where(better[:, None], z, best_z)
        best_v = jnp.where(better, v, best_v)
        upd, state = opt.update(-g, state, z)
        return (optax.apply_updates(z, upd), state, best_z, best_v), None

    (z, _, best_z, best_v), _ = jax.lax.scan(body, (zs, opt.init(zs), zs, values), None, length=int(steps))
    v = jax.vmap(value)(z)  # the last step's point too
    better = v > best_v
    return jnp.where(better[:, None], z, best_z), jnp.where(better, v, best_v)


# ----------------------------------------------------------------------------------------------
# runtime task from a scenario and the resolved plan config
# ----------------------------------------------------------------------------------------------


def empty_reference(T: int) -> AbsTrajectory:
    return AbsTrajectory(np.zeros((T, 3), np.float32), np.zeros((T, 3), np.float32),
                         np.zeros((T, 4, 3), np.float32), np.zeros((T, 4), np.float32))


def moving_obstacles(scenario: Any, t0: float = 0.0, capacity: tuple[int, int] | None = None) -> Any:
    """The scenario's obstacles as the planner sees them for a plan that starts at time ``t0`` (s): each
    moving one linearised there (:meth:`stages.motion.Motion.linearised`: centre + velocity x time, exact
    for constant velocity; a waypoint motion's current segment extended over the whole horizon)."""
    cm, rm = scenario.motions
    circles, rects, cv, rv = [], [], [], []
    for (c, r), m in zip(scenario.circles, cm, strict=True):
        c, v = (c, (0.0, 0.0)) if m is None else m.linearised(c, t0)
        circles.append((c, r))
        cv.append(v)
    for (c, size, yaw), m in zip(scenario.rectangles, rm, strict=True):
        c, v = (c, (0.0, 0.0)) if m is None else m.linearised(c, t0)
        rects.append((c, size, yaw))
        rv.append(v)
    return make_obstacles(circles, rects, capacity, circle_velocity=cv, rect_velocity=rv)


def build_task(scenario: Any, config: dict, horizon_steps: int, *, capacities: dict | None = None,
               old_ref: AbsTrajectory | None = None, old_ref_mask: Any = None, t0: float = 0.0) -> Task:
    """The runtime :class:`Task` for a scenario (its goals and obstacles) and a resolved plan config
    (its ``weights``, ``tolerances``, ``collision`` sections). ``capacities`` fixes the padded obstacle
    array sizes ({"obstacles": (C, R), "step_obstacles": (C, R)}) so that MPC replans never recompile.
    ``t0``: the time (s) of the plan's start state, for moving obstacles (:func:`moving_obstacles`); the
    path-distance goal field is computed on the static obstacles only (the obstacle rewards keep the plan
    off the moving ones)."""
    cap = config.get("capacity", {})
    caps = capacities or {
        "obstacles": (capacity_for(len(scenario.circles), cap.get("circles", 0)),
                      capacity_for(len(scenario.rectangles), cap.get("rectangles", 0))),
        "step_obstacles": (capacity_for(len(scenario.step_circles), cap.get("step_circles", 0)),
                           capacity_for(len(scenario.step_rectangles), cap.get("step_rectangles", 0)))}
    weights = {k: np.float32(config["weights"][k]) for k in REWARD_NAMES}
    tol = {k: np.float32(config["tolerances"][k]) for k in DEFAULT_TOLERANCES}
    col = config.get("collision", {})
    end = scenario.active_end_goal
    f = np.float32
    return Task(
        weights=weights,
        tol=tol,
        goal_mid=np.asarray(scenario.goal_mid or (0.0, 0.0), f),
        goal_mid_active=f(scenario.goal_mid is not None),
        goal_end=np.asarray(end or (0.0, 0.0), f),
        goal_end_active=f(end is not None),
        goal_yaw=f(scenario.goal_end_yaw or 0.0),
        goal_yaw_active=f(scenario.goal_end_yaw is not None),
        obstacles=moving_obstacles(scenario, t0, caps.get("obstacles")),
        step_obstacles=make_obstacles(scenario.step_circles, scenario.step_rectangles, caps.get("step_obstacles")),
        base_points=np.asarray(col.get("base_points", DEFAULT_BASE_POINTS), f),
        knee_offset=np.asarray(col.get("knee_offset", DEFAULT_KNEE_OFFSET), f),
        old_ref=empty_reference(horizon_steps) if old_ref is None else AbsTrajectory(*(np.asarray(a, f) for a in old_ref)),
        old_ref_mask=np.zeros(horizon_steps, f) if old_ref_mask is None else np.asarray(old_ref_mask, f),
        goal_field=goal_field(end, scenario.static_only() if scenario.moving else scenario,
                              config.get("goal_distance", DEFAULT_GOAL_DISTANCE)),
        t0=f(t0),
    )


# ----------------------------------------------------------------------------------------------
# MPC helpers (3.4.6): the old reference for the match-old-reference reward
# ----------------------------------------------------------------------------------------------


def align_old_reference(old_abs: AbsTrajectory, elapsed_steps: int, T: int) -> tuple[AbsTrajectory, np.ndarray]:
    """Align an old plan with a new one that starts ``elapsed_steps`` control steps later.

    old_abs: the old plan (step k = k + 1 steps after *its* start). The new plan's step k is at the old
    plan's step elapsed_steps + k. Returns (reference [T], valid [T] 0/1); steps past the old plan's
    end repeat its last step and are marked invalid.
    """
    old = [np.asarray(a, np.float32) for a in old_abs]
    n = old[0].shape[0]
    idx = np.clip(np.arange(T) + int(elapsed_steps), 0, n - 1)
    valid = ((np.arange(T) + int(elapsed_steps)) < n).astype(np.float32)
    return AbsTrajectory(*(a[idx] for a in old)), valid


def delay_mask(T: int, delay_steps: int, valid: np.ndarray | None = None) -> np.ndarray:
    """The steps the match-old-reference reward compares: the expected delay window, new-plan steps
    0..delay (the old reference plays until the new plan is applied at step ``delay``), times ``valid``."""
    m = (np.arange(T) <= int(delay_steps)).astype(np.float32)
    return m if valid is None else m * np.asarray(valid, np.float32)
