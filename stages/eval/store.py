"""Keeping an evaluation: the finished-runs folder (for ``--resume``) and the ``evaluation`` artifact.

While an eval runs, every finished run is written at once as ``<out>.runs/seed_NNNNN.json`` (temporary
name, fsync, rename: a kill leaves either the whole record or none), next to ``eval.json`` holding the
eval's fingerprint. ``--resume`` reuses the records whose job key matches and runs only the rest; when
all runs are done the artifact is written atomically and the folder removed. A finished artifact's runs
are reused the same way (``--resume`` with more seeds extends it).

The evaluation artifact (kind ``evaluation``), schema version 1::

    /runs      seed [N], success [N] (bool), and one dataset per numeric metric [N] (NaN where a metric
               is undefined, e.g. time_all_goals_s of a run that missed a goal); record [N] (JSON string:
               the whole per-run record: metrics, failures, scene, start, base path, marks)
    /plans     seconds [P] (every plan of every run), run [P] (the index into /runs)
    root attrs aggregate (JSON), settings (JSON), fingerprint, target (JSON)
    manifest   config = the settings, seed = the first seed, inputs = policy / VAE / dataset with
               sha256, metrics = the aggregate
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from stages import artifact
from stages.errors import ArtifactError, UsageError

NUMERIC = ("goals_reached", "goals_total", "goals_visited", "laps", "wrap_around_goals", "time_all_goals_s", "final_goal_error_m", "reference_goal_error_m", "collisions",
           "collision_steps", "step_obstacle_contacts", "step_obstacle_near_contacts", "reference_hole_steps", "base_pos_err_m", "duration_s", "mean_plan_seconds",
           "wall_seconds", "realtime_factor")


def runs_dir(out: str | Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".runs")


class RunStore:
    """The finished-runs folder of one output path."""

    def __init__(self, out: str | Path):
        self.dir = runs_dir(out)

    def exists(self) -> bool:
        return self.dir.is_dir()

    def _write(self, path: Path, text: str) -> None:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=path.parent)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; the records get the usual permissions
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def begin(self, fingerprint: str, settings: Mapping[str, Any]) -> None:
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create {self.dir}: {exc.strerror}; choose a writable --out") from exc
        self._write(self.dir / "eval.json", json.dumps({"fingerprint": fingerprint, "settings": settings}))

    def fingerprint(self) -> str | None:
        try:
            return json.loads((self.dir / "eval.json").read_text())["fingerprint"]
        except (OSError, ValueError, KeyError):
            return None

    def save(self, record: Mapping[str, Any]) -> None:
        self._write(self.dir / f"seed_{int(record['seed']):05d}.json", json.dumps(record))

    def records(self) -> dict[int, dict[str, Any]]:
        """The finished runs by seed (unreadable files, e.g. of another version, are skipped: rerun)."""
        out = {}
        for p in sorted(self.dir.glob("seed_*.json")):
            with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
                rec = json.loads(p.read_text())
                out[int(rec["seed"])] = rec
        return out

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def write_evaluation(path: str | Path, manifest: artifact.Manifest, records: Sequence[Mapping[str, Any]],
                     aggregate: Mapping[str, Any], *, settings: Mapping[str, Any], fingerprint: str,
                     target: Mapping[str, Any], force: bool = False) -> Path:
    recs = sorted(records, key=lambda r: r["seed"])
    manifest.metrics.update(aggregate)
    with artifact.create(path, manifest, force=force) as w:
        h = w.h5
        g = h.create_group("runs")
        g.create_dataset("seed", data=np.asarray([r["seed"] for r in recs], np.int64))
        g.create_dataset("success", data=np.asarray([bool(r["success"]) for r in recs], bool))
        g.create_dataset("fell", data=np.asarray([bool(r["metrics"]["fell"]) for r in recs], bool))
        for k in NUMERIC:
            vals = [r["metrics"].get(k) for r in recs]
            g.create_dataset(k, data=np.asarray([np.nan if v is None else v for v in vals], np.float64))
        g.create_dataset("record", data=[json.dumps(r) for r in recs], dtype=h5py.string_dtype())
        p = h.create_group("plans")
        secs = [(i, s) for i, r in enumerate(recs) for s in r["metrics"]["plan_seconds"]]
        p.create_dataset("seconds", data=np.asarray([s for _, s in secs], np.float64))
        p.create_dataset("run", data=np.asarray([i for i, _ in secs], np.int64))
        for key, value in (("aggregate", aggregate), ("settings", settings), ("target", target)):
            artifact.save_json_attr(h, key, value)
        h.attrs["fingerprint"] = fingerprint
    return Path(path)


def read_evaluation(path: str | Path) -> dict[str, Any]:
    """-> {records, aggregate, settings, target, fingerprint, manifest} (ArtifactError if incomplete)."""
    with artifact.open_artifact(path, "evaluation") as a:
        try:
            recs = [json.loads(s) for s in a["runs"]["record"].asstr()[()]]
            return {"records": recs, "aggregate": artifact.load_json_attr(a.h5, "aggregate"),
                    "settings": artifact.load_json_attr(a.h5, "settings"), "target": artifact.load_json_attr(a.h5, "target"),
                    "fingerprint": str(a.h5.attrs["fingerprint"]), "manifest": a.manifest}
        except (KeyError, ValueError) as exc:
            raise ArtifactError(f"{path} is an incomplete evaluation artifact ({exc}); rerun `gmmloco eval`") from exc
