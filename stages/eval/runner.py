"""Running eval jobs: one ``execute`` per job, in local worker processes or as Ray tasks.

``run_job(job, settings)`` is what a worker does: parse the job's scene, resolve the execute config,
load the inputs, run open loop or MPC, and return a small JSON-able *record* (metrics, success and
failure reasons, the executed base path for the report's top views, where collisions and hole contacts
happened, the input paths).

Backends (:func:`run_jobs`):

- local (default): ``workers`` processes (``spawn``; default one per CPU core). Without a GPU the
  workers run JAX on the CPU (``JAX_PLATFORMS=cpu``); with one they share it, each allowed
  ``XLA_PYTHON_CLIENT_MEM_FRACTION`` = 0.9 / workers of its memory and allocating on demand
  (``XLA_PYTHON_CLIENT_PREALLOCATE=false``). ``workers=1`` runs the jobs in this process.
- Ray (``ray_address``: ``auto``, ``local`` or ``ray://host:port``): one task per job (1 CPU, JAX on
  the CPU). The tasks import this checkout (its folder is put on their ``PYTHONPATH``) and get the
  driver's ``MENAGERIE_ROOT``; on a multi-node cluster both must exist on every node.

Every worker compiles the planner once per scene shape; JAX's persistent compilation cache (folder
``JAX_COMPILATION_CACHE_DIR``, default ``~/.cache/gmmloco/jax``) lets later workers and later evals load
the compiled planner instead (on the 2-core CPU: about 110 s to compile the MPC planner, 20 s to load it).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import numpy as np

from stages.errors import GmmlocoError, UsageError
from stages.eval.aggregate import failures
from stages.eval.jobs import Job
from stages.execute.metrics import in_step_obstacle
from stages.plan.scenario import parse_scenario

#: metrics a record keeps (besides plan_seconds); the execute contract's names
METRIC_KEYS = ("scenario", "mode", "duration_s", "goals_reached", "goals_total", "goals_visited", "time_all_goals_s",
               "final_goal_error_m", "fell", "collisions", "collision_steps", "step_obstacle_contacts", "base_pos_err_m",
               "mean_plan_seconds", "wall_seconds", "realtime_factor")
PATH_EVERY = 5  # control steps between stored base path points (0.1 s)
MAX_MARKS = 200  # collision / hole-contact points stored per run
_REPO = Path(__file__).resolve().parents[2]


def default_settings() -> dict[str, Any]:
    """What every job of an eval shares (the CLI fills it from its options)."""
    return {"mode": "open_loop", "delay": "15", "sets": [], "config_file": None, "vae": None, "policy": None,
            "dataset": None, "duration_s": None}


# ----------------------------------------------------------------------------------------------
# one job
# ----------------------------------------------------------------------------------------------


def _stage() -> Any:
    """The execute stage API (``stages.execute.stage``), or the temporary adapter until it exists."""
    try:
        from stages.execute import stage
    except ImportError:
        return _legacy_stage()
    return stage


def _legacy_stage() -> Any:
    """TEMPORARY adapter over the current execute code (gmmloco_cli/execute.py's logic) with the API of
    ``stages.execute.stage`` (resolve_config / load_inputs / run); delete when that module lands."""
    from types import SimpleNamespace

    from stages import shipped
    from stages.config import merge, parse_set
    from stages.execute import run as X
    from stages.plan import stage as plan_stage
    from stages.plan.planner import Planner
    from stages.plan.start import make_start, parse_start
    from stages.policy.store import load_policy
    from stages.vae import load_latent_model

    def resolve_config(sc, mode, config_file=None, sets=(), options=None):
        o = options or {}
        delay = -1 if str(o.get("delay", "15")) == "auto" else int(o.get("delay", 15))
        cfg = merge(X.default_config(), {"mode": mode, "seed": int(o.get("seed", 0)),
                                         "duration_s": float(o.get("duration_s") or 0.0), "mpc": {"delay": delay}})
        if "iterations" in parse_set(sets):
            cfg["mpc"]["iterations"] = int(parse_set(sets)["iterations"])
        X.check_config(cfg)
        return {**cfg, "sets": list(sets), "config_file": config_file}

    def load_inputs(sc, cfg, policy=None, vae=None, dataset=None, start="standing"):
        mpc = cfg["mode"] == "mpc"
        vae_file, _ = shipped.vae_path(vae or ("autoregressive-nocontact" if mpc else (sc.vae or "autoregressive")))
        paths = {"policy": shipped.policy_path(policy), "vae": vae_file}
        model = load_latent_model(vae_file)
        opts = {"seed": cfg["seed"], **({"horizon_s": cfg["mpc"]["horizon_s"], "iterations": cfg["mpc"]["iterations"]} if mpc else {})}
        pcfg = plan_stage.resolve_config(sc, model.kind, config_file=cfg["config_file"], sets=cfg["sets"], options=opts)
        joint0, ds = None, Path(dataset) if dataset else shipped.shipped(shipped.DATASET)
        st, _ = make_start(start, sc.start_xy, sc.start_yaw, ds if start != "standing" else None)
        if start != "standing":
            from stages.dataset.layout import open_dataset

            paths["dataset"] = ds
            _, name, step = parse_start(start)
            with open_dataset(ds) as d:
                joint0 = d.load(name, ("joint_pos",))["joint_pos"][step]
        return SimpleNamespace(scenario=sc, policy=load_policy(paths["policy"]), model=model, plan_cfg=pcfg, start=st,
                               joint0=joint0, paths=paths)

    def run(cfg, inputs, progress=None):
        sc, m = inputs.scenario, inputs.model
        if cfg["mode"] == "mpc":
            planner = Planner(m, plan_stage.planner_spec(inputs.plan_cfg, m.kind, plan_stage.horizon_steps(inputs.plan_cfg, m.dt)))
            out = X.run_mpc(inputs.policy, sc, inputs.start, planner, inputs.plan_cfg, cfg, joint_pos0=inputs.joint0)
        else:
            res = plan_stage.run(inputs.plan_cfg, {"model": m, "scenario": sc, "start": inputs.start})
            out = X.run_open_loop(inputs.policy, sc, inputs.start, res.result.best_abs, cfg, joint_pos0=inputs.joint0,
                                  plan_seconds=res.metrics["plan_seconds"])
        goals, idx, inside, seen, t_all = out.scene.goals, 0, False, set(), None
        for k, xy in enumerate(out.log["base_pos"][1:, :2]):  # the execute bookkeeping, replayed
            before = idx
            idx, inside, hit = X.goal_step(goals, idx, inside, xy, sc.reach_tolerance) if goals else (0, False, False)
            seen |= {before} if hit else set()
            t_all = (k + 1) * 0.02 if t_all is None and goals and len(seen) == len(goals) else t_all
        end = sc.active_end_goal
        out.metrics.update(goals_visited=len(seen), time_all_goals_s=t_all, plan_seconds=[r.plan_seconds for r in out.replans],
                           final_goal_error_m=None if end is None else float(np.linalg.norm(out.log["base_pos"][-1, :2] - end)))
        return out

    return SimpleNamespace(resolve_config=resolve_config, load_inputs=load_inputs, run=run)


def resolve(sc: Any, job_seed: int, settings: Mapping[str, Any]) -> Any:
    """The execute config of one job (UsageError for bad settings; the CLI checks the first job early)."""
    return _stage().resolve_config(sc, mode=settings["mode"], config_file=settings["config_file"], sets=list(settings["sets"]),
                                   options={"seed": job_seed, "delay": settings["delay"], "duration_s": settings["duration_s"]})


def _jsonable(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def _marks(xy: np.ndarray) -> list:
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) > MAX_MARKS:
        xy = xy[np.linspace(0, len(xy) - 1, MAX_MARKS).astype(int)]
    return np.round(xy, 3).tolist()


def record_of(out: Any, job: Mapping[str, Any], sc: Any, mode: str, paths: Mapping[str, Any]) -> dict[str, Any]:
    """The small per-run record kept for the aggregate, the artifact and the report."""
    lg, m = out.log, out.metrics
    metrics = {k: m.get(k) for k in METRIC_KEYS}
    metrics["plan_seconds"] = [float(s) for s in m.get("plan_seconds") or [r.plan_seconds for r in out.replans]]
    metrics = _jsonable(metrics)
    base = np.asarray(lg["base_pos"], float)[:, :2]
    hit = np.asarray(lg["collisions"]) > 0
    holes = in_step_obstacle(out.scene, np.asarray(lg["feet_pos"], float)) & (np.asarray(lg["contact"]) > 0.5)
    why = failures(metrics, mode, sc.reach_tolerance)
    return {
        "seed": int(job["seed"]), "key": job["key"], "start": job["start"], "scenario": job["scenario"],
        "success": not why, "failures": why, "metrics": metrics,
        "base_xy": np.round(base[::PATH_EVERY], 3).tolist() + [np.round(base[-1], 3).tolist()],
        "collision_xy": _marks(base[hit]),
        "hole_xy": _marks(np.asarray(lg["feet_pos"], float)[..., :2][holes]),
        "inputs": {k: str(v) for k, v in paths.items()},
    }


def run_job(job: Mapping[str, Any], settings: Mapping[str, Any]) -> dict[str, Any]:
    """One eval run (in a worker): ``job`` is :meth:`Job.to_dict`, ``settings`` as :func:`default_settings`."""
    sc = parse_scenario(job["scenario"], f"{job['scenario'].get('name', '?')} (seed {job['seed']})")
    stage = _stage()
    cfg = resolve(sc, int(job["seed"]), settings)
    inputs = stage.load_inputs(sc, cfg, policy=settings["policy"], vae=settings["vae"], dataset=settings["dataset"],
                               start=job["start"])
    out = stage.run(cfg, inputs)
    return record_of(out, job, sc, settings["mode"], inputs.paths)


# ----------------------------------------------------------------------------------------------
# backends
# ----------------------------------------------------------------------------------------------


def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def gpu_available() -> bool:
    """Whether JAX in a worker would find an NVIDIA GPU (checked without starting JAX here)."""
    plats = os.environ.get("JAX_PLATFORMS", "")
    if plats and not any(p in plats for p in ("cuda", "gpu")):
        return False
    plugin = any(find_spec(m) is not None for m in ("jax_cuda12_plugin", "jax_cuda13_plugin"))
    return plugin and (Path("/dev/nvidia0").exists() or shutil.which("nvidia-smi") is not None)


def compile_cache_dir() -> str:
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return str(base / "gmmloco" / "jax")


def worker_env(workers: int, gpu: bool, *, ray: bool = False) -> dict[str, str]:
    """Environment of the worker processes / Ray tasks (set before they import JAX)."""
    env = {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"), "JAX_COMPILATION_CACHE_DIR": compile_cache_dir(),
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    if gpu and not ray:
        env.update(XLA_PYTHON_CLIENT_PREALLOCATE="false", XLA_PYTHON_CLIENT_MEM_FRACTION=f"{min(0.9 / workers, 0.75):.3f}")
    else:
        env["JAX_PLATFORMS"] = "cpu"
    if ray:
        env["PYTHONPATH"] = os.pathsep.join([str(_REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
        for k in ("MENAGERIE_ROOT", "MPLBACKEND"):
            if k in os.environ:
                env[k] = os.environ[k]
    return env


def _use_compile_cache() -> None:
    """The persistent compilation cache for runs in this process (JAX reads the variable when imported)."""
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", compile_cache_dir())
    if "jax" in sys.modules:
        sys.modules["jax"].config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])


def _init_worker(env: Mapping[str, str]) -> None:
    os.environ.update(env)


def _ray_task(job: Mapping[str, Any], settings: Mapping[str, Any]) -> dict[str, Any]:
    return run_job(job, settings)


OnRecord = Callable[[dict[str, Any]], None]


def run_jobs(jobs: Sequence[Job], settings: Mapping[str, Any], on_record: OnRecord, *, workers: int | None = None,
             ray_address: str | None = None) -> None:
    """Run ``jobs``; ``on_record(record)`` is called in this process as each finishes (any order)."""
    if not jobs:
        return
    if ray_address:
        _run_ray(jobs, settings, on_record, ray_address, workers)
        return
    workers = min(workers or cpu_count(), len(jobs))
    if workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    if workers == 1:
        _use_compile_cache()
        for job in jobs:
            on_record(run_job(job.to_dict(), settings))
        return
    env = worker_env(workers, gpu_available())
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker, initargs=(env,))
    try:
        pending = {pool.submit(run_job, job.to_dict(), dict(settings)) for job in jobs}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_record(fut.result())
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _run_ray(jobs: Sequence[Job], settings: Mapping[str, Any], on_record: OnRecord, address: str,
             num_cpus: int | None) -> None:
    try:
        import ray
        from ray.exceptions import RayTaskError
    except ImportError as exc:
        raise UsageError("--ray-address needs Ray: pip install 'gmmloco[ray]'") from exc
    started = False
    if not ray.is_initialized():
        kw = {"num_cpus": num_cpus} if address == "local" and num_cpus else {}
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False, **kw)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise UsageError(f"--ray-address {address}: cannot connect to Ray ({str(exc).splitlines()[0]})") from exc
        started = True
    task = ray.remote(num_cpus=1)(_ray_task).options(runtime_env={"env_vars": worker_env(1, False, ray=True)})
    pending = [task.remote(job.to_dict(), dict(settings)) for job in jobs]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    rec = ray.get(ref)
                except RayTaskError as exc:  # re-raise the task's own error (one line, its exit code)
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, GmmlocoError):
                        raise type(cause)(str(cause)) from None
                    raise RuntimeError(f"a Ray task failed: {str(cause or exc).splitlines()[0]}") from None
                on_record(rec)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
