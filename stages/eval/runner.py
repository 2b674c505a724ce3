"""Running eval jobs: one ``execute`` per job, in local worker processes or as Ray tasks.

``run_job(job, settings)`` is what a worker does: parse the job's scene, resolve the execute config,
load the inputs, run open loop or MPC, and return a small JSON-able *record* (metrics, success and
failure reasons, the executed base path for the report's top views, where collisions and hole contacts
happened, the input paths, the JAX device).

Backends (:func:`run_jobs`):

- local (default): ``workers`` processes (``spawn``; default one per CPU core). Without a GPU the
  workers run JAX on the CPU (``JAX_PLATFORMS=cpu``); with one (and no planner service) they share it, each allowed
  ``XLA_PYTHON_CLIENT_MEM_FRACTION`` = 0.9 / workers of its memory and allocating on demand
  (``XLA_PYTHON_CLIENT_PREALLOCATE=false``). ``workers=1`` runs the jobs in this process.
- Ray (``ray_address``: ``auto``, ``local`` or ``ray://host:port``): one task per job (1 CPU, JAX on
  the CPU). The tasks import this checkout (its folder is put on their ``PYTHONPATH``) and get the
  driver's ``MENAGERIE_ROOT``; on a multi-node cluster both must exist on every node.

Planner service (``planner_service``; ``gmmloco eval --planner-service``, default on where a GPU is
present and on CPUs of up to 2 cores: :func:`service_default`): this process runs a
:class:`stages.plan.service.PlannerService` that owns JAX's device and plans for every worker, gathering
the requests of many runs (open-loop plans, MPC first plans, replans, fallbacks) into batches on a GPU
(one at a time on the CPU backend, where batching did not pay: docs/eval.md); the workers (local
processes or Ray tasks, which get its address as an argument) run the simulation and the policy with
JAX on the CPU and wait for their plans. One compilation per planner serves every run
(``bench/plan_batch.py`` measures what a batch costs). It is used when more than one run is asked for
and there is more than one worker (or Ray). Results do not depend on it: a batched plan equals the lone
plan of the same seed to float tolerance (tests/test_plan_batch.py), and an eval gives the same records
with it on or off (tests/test_eval_service.py).

Without the service every worker compiles the planners itself (once: every scene within the plan config's
obstacle capacities has the same array shapes); it keeps loaded models so later runs reuse the compiled
planner (``stages.plan.planner.shared_planner`` caches them per model). JAX's persistent compilation cache (folder
``JAX_COMPILATION_CACHE_DIR``, default ``~/.cache/gmmloco/jax``) lets later workers and later evals load
a compiled planner instead (on the shared 2-core CPU: 110-150 s to compile the MPC planner, 10-25 s to
load it).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import numpy as np

from stages.compile_cache import compile_cache_dir, use_compile_cache
from stages.errors import GmmlocoError, UsageError
from stages.eval.aggregate import failures
from stages.eval.jobs import Job
from stages.execute import stage as execute_stage
from stages.execute.metrics import hole_contacts
from stages.plan import service as planner_service_mod
from stages.plan.scenario import parse_scenario

#: metrics a record keeps (besides plan_seconds), as stages.execute.run.compute_metrics names them
METRIC_KEYS = ("scenario", "mode", "duration_s", "goals_reached", "goals_total", "goals_visited", "laps", "wrap_around_goals", "goals_before_end", "time_all_goals_s",
               "final_goal_error_m", "reference_goal_error_m", "fell", "collisions", "collision_steps", "step_obstacle_contacts", "step_obstacle_near_contacts",
               "reference_hole_steps", "base_pos_err_m", "mean_plan_seconds", "wall_seconds", "realtime_factor", "fallback_replans", "foothold_moves",
               "mean_delay_steps", "p95_delay_steps", "max_delay_steps", "missed_replans")
PATH_EVERY = 5  # control steps between stored base path points (0.1 s)
MAX_MARKS = 200  # collision / hole-contact points stored per run
_REPO = Path(__file__).resolve().parents[2]


def default_settings() -> dict[str, Any]:
    """What every job of an eval shares (the CLI fills it from its options)."""
    return {"mode": "open_loop", "delay": "15", "sets": [], "config_file": None, "vae": None, "policy": None,
            "dataset": None, "duration_s": None, "rollouts": None}


# ----------------------------------------------------------------------------------------------
# one job
# ----------------------------------------------------------------------------------------------


def delay_options(delay: str) -> dict[str, Any]:
    """``--delay N | auto | realtime`` -> execute options (as ``gmmloco execute --delay`` / ``--realtime``)."""
    if delay in ("auto", "realtime"):
        return {"mpc.delay_mode": delay}
    return {"mpc.delay": int(delay), "mpc.delay_mode": "fixed"}


def resolve(sc: Any, seed: int, start: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """The execute + plan config of one job (UsageError for bad settings; the CLI checks the first job early)."""
    options = {"seed": seed, "duration_s": settings["duration_s"], "vae": settings["vae"], "start": start,
               **delay_options(settings["delay"])}
    return execute_stage.resolve_config(sc, mode=settings["mode"], config_file=settings["config_file"],
                                        sets=list(settings["sets"]), options=options)


def input_paths(jobs: Sequence[Job], settings: Mapping[str, Any]) -> dict[str, Path]:
    """The artifacts the runs read (for the fingerprint; the records carry what each run loaded)."""
    from stages import shipped

    job = jobs[0]
    sc = parse_scenario(job.scenario, f"seed {job.seed}")
    ex = resolve(sc, job.seed, job.start, settings)["execute"]
    paths = {"policy": shipped.policy_path(settings["policy"]), "vae": shipped.vae_path(execute_stage.vae_choice(ex, sc))[0]}
    if any(j.start != "standing" for j in jobs):
        paths["dataset"] = Path(settings["dataset"]) if settings["dataset"] else shipped.shipped(shipped.DATASET)
    return paths


#: models loaded by this process, by path: runs reuse them, and with them the compiled planners
#: that stages.execute.planning caches per model
_MODELS: dict[str, Any] = {}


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
    base = np.asarray(lg["base_pos"], float)[:, :2]
    metrics = _jsonable(metrics)
    hit = np.asarray(lg["collisions"]) > 0
    holes = hole_contacts(out.scene, np.asarray(lg["feet_pos"], float))
    why = failures(metrics, mode, sc.reach_tolerance)
    return {
        "seed": int(job["seed"]), "key": job["key"], "start": job["start"], "scenario": job["scenario"],
        "success": not why, "failures": why, "metrics": metrics,
        "base_xy": np.round(base[::PATH_EVERY], 3).tolist() + [np.round(base[-1], 3).tolist()],
        "collision_xy": _marks(base[hit]),
        "hole_xy": _marks(np.asarray(lg["feet_pos"], float)[..., :2][holes]),
        "inputs": {k: str(v) for k, v in paths.items()},
        "device": run_device(),
    }


def run_device() -> str:
    """The device the run's plans ran on, e.g. ``cpu`` or ``NVIDIA H100 80GB HBM3`` (the machine in the
    eval's provenance: the manifest names the main process's CPU, a worker may have used a GPU): the
    worker's JAX device, or the planner service's."""
    client = planner_service_mod.current_client()
    return client.info["device"] if client is not None else planner_service_mod.device_name()


def rollout_name(seed: int) -> str:
    return f"seed{seed:05d}.h5"


def save_rollout(path: Path, out: Any, cfg: Mapping[str, Any], sc: Any, paths: Mapping[str, Any]) -> None:
    """The run's rollout artifact, as ``gmmloco execute`` writes it (for bench/rollout_report.py, replays)."""
    from stages import artifact
    from stages.execute.store import write_rollout

    manifest = artifact.make_manifest("rollout", config=dict(cfg), seed=int(cfg["execute"]["seed"]), inputs=dict(paths))
    write_rollout(path, out, manifest, sc.raw, force=True)


def run_job(job: Mapping[str, Any], settings: Mapping[str, Any], service: str | None = None) -> dict[str, Any]:
    """One eval run (in a worker): ``job`` is :meth:`Job.to_dict`, ``settings`` as :func:`default_settings`;
    ``service``: the address of a planner service to plan on (:mod:`stages.plan.service`), else plan here."""
    seed = int(job["seed"])
    try:
        planner_service_mod.use_service(service)
        sc = parse_scenario(job["scenario"], f"{job['scenario'].get('name', '?')} (seed {seed})")
        cfg = resolve(sc, seed, job["start"], settings)
        inputs = execute_stage.load_inputs(sc, cfg, policy=settings["policy"], dataset=settings["dataset"])
        if getattr(inputs, "model", None) is not None:
            inputs.model = _MODELS.setdefault(str(inputs.paths["vae"]), inputs.model)
        out = execute_stage.run(cfg, inputs)
        if settings.get("rollouts"):
            save_rollout(Path(settings["rollouts"]) / rollout_name(seed), out, cfg, sc, inputs.paths)
        return record_of(out, job, sc, settings["mode"], inputs.paths)
    except GmmlocoError as exc:  # keep the kind (exit code), say which run
        raise type(exc)(f"seed {seed}: {exc}") from exc
    except Exception as exc:
        raise RuntimeError(f"seed {seed}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from exc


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


def worker_env(workers: int, gpu: bool, *, ray: bool = False, service: bool = False) -> dict[str, str]:
    """Environment of the worker processes / Ray tasks (set before they import JAX). With the planner
    ``service`` the workers plan there and run only the policy, on the CPU."""
    env = {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"), "JAX_COMPILATION_CACHE_DIR": compile_cache_dir(),
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    if gpu and not ray and not service:
        env.update(XLA_PYTHON_CLIENT_PREALLOCATE="false", XLA_PYTHON_CLIENT_MEM_FRACTION=f"{min(0.9 / workers, 0.75):.3f}")
    else:
        env["JAX_PLATFORMS"] = "cpu"
    if ray:
        env["PYTHONPATH"] = os.pathsep.join([str(_REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
        for k in ("MENAGERIE_ROOT", "MPLBACKEND"):
            if k in os.environ:
                env[k] = os.environ[k]
    return env


def _init_worker(env: Mapping[str, str]) -> None:
    os.environ.update(env)


def _ray_task(job: Mapping[str, Any], settings: Mapping[str, Any], service: str | None = None) -> dict[str, Any]:
    return run_job(job, settings, service)


OnRecord = Callable[[dict[str, Any]], None]


#: CPU-only machines with at most this many cores plan on the planner service by default (measured on the
#: 2-core CPU: not slower than per-process workers with a warm compilation cache, faster with a cold one,
#: docs/eval.md); larger ones keep per-process workers (not measured: the service plans one request at a
#: time there, which may not use their cores)
SERVICE_MAX_CPUS = 2


def service_default() -> bool:
    """Whether ``gmmloco eval`` plans on a planner service when not told: where a GPU is present (checked
    without starting JAX here), or on a CPU of at most :data:`SERVICE_MAX_CPUS` cores."""
    return gpu_available() or cpu_count() <= SERVICE_MAX_CPUS


def start_service(batch_size: int) -> planner_service_mod.PlannerService:
    """A planner service in this process for ``batch_size`` workers (JAX's compilation cache on)."""
    use_compile_cache()
    return planner_service_mod.PlannerService(batch_size).start()


def run_jobs(jobs: Sequence[Job], settings: Mapping[str, Any], on_record: OnRecord, *, workers: int | None = None,
             ray_address: str | None = None, planner_service: bool | None = None) -> dict[str, Any] | None:
    """Run ``jobs``; ``on_record(record)`` is called in this process as each finishes (any order).
    ``planner_service``: plan on a planner service in this process (None: :func:`service_default`); used
    with more than one job and more than one worker (or Ray). Returns the service's stats, or None."""
    if not jobs:
        return None
    use = (service_default() if planner_service is None else bool(planner_service)) and len(jobs) > 1
    if ray_address:
        return _run_ray(jobs, settings, on_record, ray_address, workers, use)
    workers = min(workers or cpu_count(), len(jobs))
    if workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    if workers == 1:
        use_compile_cache()
        for job in jobs:
            on_record(run_job(job.to_dict(), settings))
        return None
    svc = start_service(workers) if use else None
    address = svc.address if svc is not None else None
    env = worker_env(workers, gpu_available(), service=svc is not None)
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker, initargs=(env,))
    try:
        pending = {pool.submit(run_job, job.to_dict(), dict(settings), address) for job in jobs}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_record(fut.result())
    except BaseException:
        # stop now (Ctrl-C, a failed run): the finished runs are saved; running ones are lost
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
        if svc is not None:
            svc.close()
    return svc.stats() if svc is not None else None


def _run_ray(jobs: Sequence[Job], settings: Mapping[str, Any], on_record: OnRecord, address: str,
             num_cpus: int | None, use_service: bool = False) -> dict[str, Any] | None:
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
    # the service's batches: at most one request per task running at a time
    svc = start_service(min(len(jobs), int(ray.cluster_resources().get("CPU", 1)))) if use_service else None
    service = svc.address if svc is not None else None
    pending = [task.remote(job.to_dict(), dict(settings), service) for job in jobs]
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
        if svc is not None:
            svc.close()
    return svc.stats() if svc is not None else None
