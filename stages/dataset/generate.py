"""gen-dataset as a library call: simulate N trajectories in worker processes (or Ray tasks), save each as
it finishes (resumable), then write the dataset artifact with its quality report.

``run(cfg, out, force=, resume=, progress=)`` is what ``gmmloco gen-dataset`` calls; ``progress`` is an
optional callback ``progress(done, total, info)`` (no printing happens here).

Scale-out: ``workers`` local processes (``spawn``; each builds one simulator and reuses it), or, with
``ray_address`` set (``auto``, ``local`` or ``ray://host:port``), one Ray task per trajectory. A worker's
real-time factor is measured per trajectory as simulated seconds / wall seconds of that worker. On a Ray
cluster every node needs gmmloco installed (``pip install -e '.[ray]'``) and the Go2 model; the driver's
``MENAGERIE_ROOT`` is forwarded to the tasks, so it must point to the same folder on every node.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from stages import artifact
from stages.config import check_ranges, require
from stages.dataset.defaults import fingerprint
from stages.dataset.quality import summarise, trajectory_sums
from stages.dataset.rollout import TrajectoryResult, Worker
from stages.dataset.sim import BACKENDS
from stages.dataset.store import PartStore, load_existing, write_dataset
from stages.errors import UsageError
from stages.limits import SEED_RULE

Progress = Callable[[int, int, str], None]

_WORKER: Worker | None = None


def _init_worker(cfg: dict[str, Any]) -> None:
    global _WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent stops us
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER = Worker(cfg)


def _run_index(index: int) -> TrajectoryResult:
    assert _WORKER is not None
    return _WORKER.run(index)


def _ray_run(cfg: dict[str, Any], index: int) -> TrajectoryResult:
    """Body of the Ray task: one Worker per Ray worker process, rebuilt if the config changes."""
    global _WORKER
    if _WORKER is None or _WORKER.cfg != cfg:
        _WORKER = Worker(cfg)
    return _WORKER.run(index)


#: Allowed ranges of the numeric config keys (stages.config.check_ranges); lists: every element.
RANGES: dict[str, str] = {
    "seed": SEED_RULE, "valid_every": "int >= 0", "sim.time_step": "> 0", "sim.control_rate": "> 0",
    "record.contact_threshold": ">= 0", "fall.min_height": ">= 0", "fall.max_tilt": "> 0",
    **{f"storage.{k}": "int [0, 10]" for k in ("position", "velocity", "joint_velocity", "torque", "quaternion")},
    "commands.vel_range": ">= 0", "commands.yaw_rate_range": ">= 0", "commands.height_range": "> 0",
    "commands.p_new": "[0, 1]", "commands.interp_ticks": "int >= 1", "commands.wait_ticks": "int >= 0",
    "commands.rate": "> 0",
    "controller.mpc_rate": "> 0", "controller.swing_height": ">= 0", "controller.swing_kp": ">= 0",
    "controller.swing_kd": ">= 0", "controller.swing_touchdown_depth": ">= 0", "controller.base_kp": ">= 0",
    "controller.base_kd": ">= 0", "controller.rot_kp": ">= 0", "controller.rot_kd": ">= 0",
    "controller.raibert_k": ">= 0", "controller.ref_max_yaw_error": "> 0",
    "gait.swing_time": "> 0", "gait.double_support_max": ">= 0", "gait.double_support_min": ">= 0",
    "gait.speed_ref": "> 0", "gait.yaw_lever": ">= 0",
    "mpc.horizon": "int >= 1", "mpc.dt": "> 0", "mpc.mu": "> 0", "mpc.f_max": "> 0", "mpc.q_weights": ">= 0",
    "mpc.r_weight": ">= 0", "mpc.eps": "> 0", "mpc.max_iter": "int >= 1",
    "wbc.w_force": ">= 0", "wbc.w_base": ">= 0", "wbc.w_reg": ">= 0", "wbc.k_stance": ">= 0", "wbc.mu": "> 0",
    "wbc.f_max": "> 0", "wbc.eps": "> 0", "wbc.max_iter": "int >= 1",
}


def validate(cfg: dict[str, Any]) -> None:
    check_ranges(cfg, RANGES)
    require(len(cfg["commands"]["height_range"]) == 2 and cfg["commands"]["height_range"][0] <= cfg["commands"]["height_range"][1],
            f"commands.height_range must be [low, high] (m), got {cfg['commands']['height_range']}")
    require(cfg["gait"]["double_support_min"] <= cfg["gait"]["double_support_max"],
            "gait.double_support_min must be <= gait.double_support_max")
    require(len(cfg["mpc"]["q_weights"]) == 12, "mpc.q_weights must hold 12 weights (the SRBD state)")
    require(int(cfg["num_trajectories"]) >= 1, f"--num-trajectories must be at least 1, got {cfg['num_trajectories']}")
    require(float(cfg["duration"]) > 0, f"--duration must be positive (seconds), got {cfg['duration']}")
    fps = int(cfg["record"]["fps"])
    n = float(cfg["duration"]) * fps
    require(abs(n - round(n)) < 1e-6, f"--duration must be a multiple of 1/{fps} s, got {cfg['duration']}")
    require(int(cfg["workers"]) >= 0, f"--workers must be >= 0 (0: one per CPU core), got {cfg['workers']}")
    require(cfg["backend"] in BACKENDS, f"--backend must be one of {', '.join(BACKENDS)}, got {cfg['backend']!r}")
    require(float(cfg["warmup"]) >= 0, f"warmup must be >= 0 s, got {cfg['warmup']}")
    require(fps == 50, f"record.fps must be 50 (the dataset layout's rate), got {fps}")
    require(float(cfg["sim"]["time_step"]) > 0, "sim.time_step must be positive")
    rate = float(cfg["sim"]["control_rate"])
    require(rate > 0 and abs(rate / fps - round(rate / fps)) < 1e-9, "sim.control_rate must be a multiple of 50 Hz")
    steps = 1.0 / (rate * float(cfg["sim"]["time_step"]))
    require(abs(steps - round(steps)) < 1e-6, "1 / sim.control_rate must be a multiple of sim.time_step")


def simulate(
    cfg: dict[str, Any], indices: Iterable[int], *, workers: int = 1, ray_address: str = ""
) -> Iterator[TrajectoryResult]:
    """Yield the results of ``indices`` as they finish (any order)."""
    indices = list(indices)
    if not indices:
        return
    if ray_address:
        yield from _simulate_ray(cfg, indices, ray_address)
        return
    workers = min(workers or (os.cpu_count() or 1), len(indices))
    if workers == 1:
        worker = Worker(cfg)
        for i in indices:
            yield worker.run(i)
        return
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                             initargs=(cfg,)) as pool:
        pending = {pool.submit(_run_index, i) for i in indices}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        except BaseException:  # Ctrl-C or an error: stop now instead of finishing the running trajectories
            _stop(pool)
            raise
        finally:
            for fut in pending:
                fut.cancel()


def _stop(pool: ProcessPoolExecutor) -> None:
    """Drop the queued trajectories and end the running ones (the saved parts are what an interrupted
    run keeps; ``--resume`` simulates the rest)."""
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in list((getattr(pool, "_processes", None) or {}).values()):  # no public API ends running tasks
        proc.terminate()


def _simulate_ray(cfg: dict[str, Any], indices: list[int], address: str) -> Iterator[TrajectoryResult]:
    try:
        import ray
    except ImportError as exc:
        raise UsageError("--ray-address needs Ray: pip install 'gmmloco[ray]'") from exc
    started = False
    if not ray.is_initialized():
        env = {"env_vars": {k: os.environ[k] for k in ("MENAGERIE_ROOT",) if k in os.environ}}
        try:
            ray.init(address=address, runtime_env=env, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise UsageError(f"--ray-address {address}: cannot connect to Ray ({exc})") from exc
        started = True
    try:
        task = ray.remote(num_cpus=1)(_ray_run)
        cfg_ref = ray.put(cfg)
        pending = [task.remote(cfg_ref, i) for i in indices]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()


def run(
    cfg: dict[str, Any], out: str | Path, *, force: bool = False, resume: bool = False,
    progress: Progress | None = None, command: str | None = None, warn: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Generate the dataset at ``out``; returns the summary (also stored in the manifest's metrics).

    Holds the output's lock (:func:`stages.artifact.output_lock`) for the whole run, so a second run on
    the same ``out`` is refused instead of deleting this run's parts. ``warn(message)`` gets notes such as
    a part file that could not be read on ``--resume`` (it is deleted and simulated again)."""
    validate(cfg)
    out = Path(out)
    artifact.check_output(out, force=True)  # directory / permission problems, before taking the lock
    with artifact.output_lock(out):
        return _run_locked(cfg, out, force=force, resume=resume, progress=progress, command=command, warn=warn)


def _run_locked(
    cfg: dict[str, Any], out: Path, *, force: bool, resume: bool, progress: Progress | None,
    command: str | None, warn: Callable[[str], None] | None,
) -> dict[str, Any]:
    t_start = time.perf_counter()
    fp = fingerprint(cfg)
    store = PartStore(out)
    if out.exists() and not force and not resume:
        artifact.check_output(out, force=False)  # raises OutputExistsError (exit 2)
    artifact.check_output(out, force=True)  # directory / permission problems
    if store.exists() and not store.indices() and not resume:
        store.remove()  # a run that stopped before finishing any trajectory left nothing worth keeping
    if store.exists() and not resume and not force:
        raise UsageError(
            f"{store.dir} holds an unfinished run; pass --resume to continue it or --force to start over"
        )
    if force and not resume:
        store.remove()
    done: dict[int, TrajectoryResult] = {}
    if resume:
        if store.exists():
            if store.fingerprint() != fp:
                raise UsageError(
                    f"--resume: {store.dir} was started with a different configuration; rerun with its "
                    "settings or use --force to start over"
                )
            for i in store.indices():
                r = store.load(i)
                if r is not None:
                    done[i] = r
                    continue
                if warn:
                    warn(f"{store.part_path(i)} is truncated or unreadable; deleted it, trajectory {i} is "
                         "simulated again")
                store.drop(i)
        if out.exists():
            for i, r in load_existing(out, fp).items():
                done.setdefault(i, r)
    n = int(cfg["num_trajectories"])
    if out.exists() and resume and any(i >= n for i in done):
        raise UsageError(
            f"--resume: {out} already holds trajectories beyond --num-trajectories {n}; pass a number at least "
            f"{max(done) + 1} to extend it, or --force to replace it"
        )
    done = {i: r for i, r in done.items() if i < n}
    todo = [i for i in range(n) if i not in done]
    store.begin(fp, cfg)
    # provenance (git commit, environment) as of the start: the code that simulates is the code loaded now
    manifest = artifact.make_manifest("dataset", config=cfg, seed=int(cfg["seed"]), command=command)
    for r in done.values():  # keep what an existing output contributed, in case this run is interrupted
        if not (store.dir / f"traj_{r.index:05d}.npz").exists():
            store.save(r)
    falls = sum(r.fell for r in done.values())
    if progress:
        progress(len(done), n, f"falls {falls}")
    try:
        for r in simulate(cfg, todo, workers=int(cfg["workers"]), ray_address=str(cfg["ray_address"])):
            store.save(r)
            done[r.index] = r
            falls += r.fell
            if progress:
                rtf = r.sim_time / r.wall_time if r.wall_time > 0 else float("nan")
                progress(len(done), n, f"falls {falls}, last RTF {rtf:.2f}")
    finally:
        if not store.indices():
            store.remove()
    results = [done[i] for i in range(n)]
    summary = summary_of(results, cfg)
    summary["config_fingerprint"] = fp
    summary["seconds"] = time.perf_counter() - t_start
    manifest.metrics.update(summary)
    write_dataset(out, manifest, results, valid_every=int(cfg["valid_every"]),
                  decimals=cfg["storage"], force=True)
    store.remove()
    summary["out"] = str(out)
    return summary


def summary_of(results: list[TrajectoryResult], cfg: dict[str, Any]) -> dict[str, Any]:
    fps = int(cfg["record"]["fps"])
    kept = [r for r in results if not r.fell]
    timed = [r for r in results if r.wall_time > 0]
    sim = sum(r.sim_time for r in timed)
    wall = sum(r.wall_time for r in timed)
    cpu = sum(r.cpu_time for r in timed)
    quality = summarise([trajectory_sums(r.arrays, fps) for r in kept])
    sole_n = sum(r.stats.get("sole_slip_n", 0) for r in kept)
    quality["sole_slip_speed"] = (
        sum(r.stats.get("sole_slip_sum", 0.0) for r in kept) / sole_n if sole_n else float("nan")
    )
    return {
        "trajectories": len(results),
        "kept": len(kept),
        "filtered": len(results) - len(kept),
        "filter_rate": (len(results) - len(kept)) / len(results) if results else 0.0,
        "realtime_factor": sim / wall if wall > 0 else float("nan"),
        "cpu_realtime_factor": sim / cpu if cpu > 0 else float("nan"),
        **quality,
        "filtered_trajectories": [
            {"index": r.index, "seed": r.seed, "reason": r.reason} for r in results if r.fell
        ],
    }
