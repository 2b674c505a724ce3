"""The eval stage as a library: check the outputs, reuse finished runs (``--resume``), run the rest,
aggregate, and write the evaluation artifact, the markdown summary and the PNG grid.

``run(target, jobs, settings, out, ...)`` is what ``gmmloco eval`` calls after expanding the jobs
(:mod:`stages.eval.jobs`). The fingerprint that ``--resume`` compares covers the target (scenario
mapping or family + parameters), the settings (mode, delay, --set, duration, VAE, policy, start) and the
sha256 of the input artifacts; the seeds are not part of it, so a resumed eval may add seeds.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from stages import artifact
from stages.errors import UsageError
from stages.eval import report
from stages.eval.aggregate import summarise
from stages.eval.jobs import Job, Target
from stages.eval.runner import input_paths, run_jobs
from stages.eval.store import RunStore, read_evaluation, runs_dir, write_evaluation

Progress = Callable[[int, int, str], None]


def outputs(out: str | Path) -> dict[str, Path]:
    out = Path(out)
    return {"out": out, "summary": out.with_suffix(".md"), "plot": out.with_suffix(".png")}


def fingerprint(target: Target, settings: Mapping[str, Any], inputs: Mapping[str, Path]) -> str:
    doc = {"target": target.identity(), "settings": {k: v for k, v in settings.items() if k != "rollouts"},
           "inputs": {k: artifact.sha256_file(p) for k, p in sorted(inputs.items())}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:24]


def check_outputs(out: str | Path, *, resume: bool = False, force: bool = False, rollouts: str | Path | None = None,
                  inputs: Mapping[str, str | Path | None] | None = None,
                  folders: Mapping[str, artifact.Folder | None] | None = None) -> None:
    """Fail before any work if an output exists (without --force / --resume), is not a regular file, is
    the same file as another output or as one of ``inputs`` (the summary is --out with .md: ``--out e.md``
    would write the summary over the artifact), or an input lies in the finished-runs folder (removed at
    the end) or is a rollout the eval writes; or if finished runs of an interrupted eval would be thrown
    away (without --resume / --force)."""
    paths = outputs(out)
    artifact.check_io(
        inputs=inputs, force=force or resume,
        outputs={"--out": paths["out"], "the summary (--out with .md)": paths["summary"],
                 "the grid plot (--out with .png)": paths["plot"]},
        folders={"the finished-runs folder (--out with .runs)": artifact.Folder(runs_dir(out)),
                 "--rollouts": artifact.Folder(rollouts, ("seed*.h5",)) if rollouts else None, **(folders or {})})
    store = RunStore(out)
    folder = Path(rollouts) if rollouts else None
    if folder is not None and folder.is_dir() and any(folder.glob("seed*.h5")) and not (resume or force):
        raise UsageError(f"{folder} already holds rollouts; pass --force to overwrite them (or --resume)")
    if store.exists() and not store.records() and not resume:
        store.remove()  # stopped before finishing a run: nothing worth keeping
    if store.exists() and not (resume or force):
        raise UsageError(f"{store.dir} holds the finished runs of an interrupted eval; pass --resume to continue it "
                         "or --force to start over")


def _reusable(store: RunStore, out: Path, fp: str, resume: bool, force: bool) -> dict[int, dict]:
    """Finished runs to keep (after :func:`check_outputs`)."""
    if force and not resume:
        store.remove()
        return {}
    done: dict[int, dict] = {}
    if resume and store.exists():
        if store.fingerprint() != fp:
            raise UsageError(f"--resume: {store.dir} was started with other settings, scenario or input artifacts; "
                             "rerun with those or pass --force to start over")
        done.update(store.records())
    if resume and out.exists():
        ev = read_evaluation(out)
        if ev["fingerprint"] != fp:
            raise UsageError(f"--resume: {out} was made with other settings, scenario or input artifacts; "
                             "rerun with those or pass --force to replace it")
        for r in ev["records"]:
            done.setdefault(int(r["seed"]), r)
    return done


def run(target: Target, jobs: Sequence[Job], settings: Mapping[str, Any], out: str | Path, *, workers: int | None = None,
        ray_address: str | None = None, resume: bool = False, force: bool = False, progress: Progress | None = None,
        command: str | None = None, planner_service: bool | None = None) -> dict[str, Any]:
    """Run (or resume) the eval; returns {aggregate, records, reused, ran, wall_seconds, out, summary, plot,
    planner_service}. ``planner_service``: plan on a planner service (:func:`stages.eval.runner.run_jobs`;
    None: where a GPU is present); the result's ``planner_service`` holds its stats (None: not used)."""
    t0 = time.perf_counter()
    paths = outputs(out)
    out = paths["out"]
    check_outputs(out, resume=resume, force=force, rollouts=settings.get("rollouts"))
    if settings.get("rollouts"):
        Path(settings["rollouts"]).mkdir(parents=True, exist_ok=True)
    inputs = input_paths(jobs, settings)
    fp = fingerprint(target, settings, inputs)
    store = RunStore(out)
    old = _reusable(store, out, fp, resume, force)
    done = {j.seed: old[j.seed] for j in jobs if j.seed in old and old[j.seed].get("key") == j.key}
    todo = [j for j in jobs if j.seed not in done]
    store.begin(fp, dict(settings))
    for rec in done.values():
        store.save(rec)
    reused = len(done)
    if progress:
        progress(len(done), len(jobs), "")

    def on_record(rec: dict[str, Any]) -> None:
        store.save(rec)
        done[rec["seed"]] = rec
        if progress:
            ok = sum(bool(r["success"]) for r in done.values())
            progress(len(done), len(jobs), f"success {ok}/{len(done)}, seed {rec['seed']}: "
                                           + ("ok" if rec["success"] else "; ".join(rec["failures"])))

    service = run_jobs(todo, settings, on_record, workers=workers, ray_address=ray_address, planner_service=planner_service)
    records = [done[j.seed] for j in jobs]
    agg = summarise(records, settings["mode"])
    used = {k: v for r in records for k, v in r.get("inputs", {}).items()}
    manifest = artifact.make_manifest("evaluation", config=dict(settings), seed=jobs[0].seed,
                                      inputs={**inputs, **used}, command=command)
    title = f"eval {target.name} ({settings['mode']})"
    write_evaluation(out, manifest, records, agg, settings=dict(settings), fingerprint=fp,
                     target={"kind": target.kind, **target.identity()}, force=True)
    report.write_markdown(paths["summary"], report.markdown(title, manifest.command, agg, records), force=True)
    report.plot_grid(paths["plot"], records, title=title, force=True)
    store.remove()
    return {"aggregate": agg, "records": records, "reused": reused, "ran": len(todo),
            "wall_seconds": time.perf_counter() - t0, "planner_service": service, **{k: str(v) for k, v in paths.items()}}
