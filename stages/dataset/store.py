"""Resumable storage of a gen-dataset run and the final dataset artifact.

While a run is in progress every finished trajectory (kept or filtered) is saved as its own file in a
*parts folder* next to the output, ``<out>.parts/traj_NNNNN.npz`` (numpy archive, no pickle), written
atomically (temporary name, fsync, rename), plus ``run.json`` holding the config fingerprint. An
interrupted run therefore loses at most the trajectories being simulated; ``--resume`` reloads the parts
(and, if the output already exists with the same config, its trajectories) and simulates only the rest.
When all trajectories are done the dataset artifact is written atomically (``stages.artifact.create``)
and the parts folder is removed.

Storage in the artifact (layout in :mod:`stages.dataset.layout`): float fields as float32 with HDF5's
scale-offset filter keeping a number of decimal digits per field class (config ``storage``; defaults:
positions, angles and commands 4 digits = 0.1 mm / 0.1 mrad; base velocities 3 = 1 mm/s / 1 mrad/s;
joint velocities 2 = 0.01 rad/s; torques 1 = 0.1 N m; quaternions 5), i.e. values are rounded to that quantum (max error half a quantum), then
shuffle + gzip; ``time`` float64 and ``contact`` bool, gzip, both exact. HDF5 1.10 file format. The float datasets get
fill value NaN: with HDF5's default fill value 0, the scale-offset filter decodes values within one
quantum of 0 as exactly 0 (errors up to 1e-4, and re-encoding decoded data is not idempotent); with a
fill value that never occurs the error is at most half a quantum and rewriting is exact.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from stages import artifact
from stages.dataset.layout import FIELDS, FPS, traj_name, validate_trajectory
from stages.dataset.rollout import TrajectoryResult
from stages.errors import ArtifactError, UsageError, disk_full, is_disk_full


def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


class PartStore:
    """The parts folder of one output path."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.dir = parts_dir(self.out)

    def exists(self) -> bool:
        return self.dir.is_dir()

    def begin(self, fingerprint: str, config: dict[str, Any]) -> None:
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create {self.dir}: {exc.strerror}; choose a writable --out") from exc
        self._write_atomic(self.dir / "run.json", json.dumps({"fingerprint": fingerprint, "config": config}).encode())

    def fingerprint(self) -> str | None:
        p = self.dir / "run.json"
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())["fingerprint"]
        except (OSError, ValueError, KeyError):
            return None

    def _write_atomic(self, path: Path, data: bytes) -> None:
        self._atomic(path, lambda f: f.write(data))

    def _atomic(self, path: Path, write: Any) -> None:
        """Write ``path`` through a temporary file (fsync, rename); a full disk is a DiskFullError."""
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=path.parent)
            with os.fdopen(fd, "wb") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except OSError as exc:
            if is_disk_full(exc):  # the parts saved so far are complete; --resume continues from them
                raise disk_full(path, exc) from exc
            raise
        finally:
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)

    def save(self, r: TrajectoryResult) -> None:
        meta = {"index": r.index, "seed": r.seed, "fell": r.fell, "reason": r.reason, "sim_time": r.sim_time,
                "wall_time": r.wall_time, "cpu_time": r.cpu_time, "stats": r.stats}
        arrays = {f"a_{k}": v for k, v in (r.arrays or {}).items()}
        self._atomic(self.part_path(r.index),
                     lambda f: np.savez(f, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays))

    def part_path(self, index: int) -> Path:
        return self.dir / f"{traj_name(index)}.npz"

    def indices(self) -> list[int]:
        out = []
        for p in self.dir.glob("traj_*.npz"):
            try:
                out.append(int(p.stem.split("_")[1]))
            except ValueError:
                continue
        return sorted(out)

    def load(self, index: int) -> TrajectoryResult | None:
        """A saved trajectory, or None if its file is unreadable: truncated, not a numpy archive, or lacking
        a field (the caller then deletes it and simulates that trajectory again)."""
        p = self.part_path(index)
        try:
            with np.load(p, allow_pickle=False) as z:
                meta = json.loads(z["meta"].tobytes().decode())
                arrays = {k[2:]: z[k] for k in z.files if k.startswith("a_")} or None
            r = TrajectoryResult(meta["index"], meta["seed"], meta["fell"], meta["reason"], arrays,
                                 meta["sim_time"], meta["wall_time"], meta["cpu_time"], meta.get("stats", {}))
            if r.index != index or (not r.fell and arrays is None):
                return None
            if arrays is not None:
                validate_trajectory(arrays, p.name)
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
            return None
        return r

    def drop(self, index: int) -> None:
        """Delete an unreadable part file (so that trajectory is simulated again)."""
        with contextlib.suppress(FileNotFoundError):
            self.part_path(index).unlink()

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def load_existing(out: Path, fingerprint: str) -> dict[int, TrajectoryResult]:
    """Trajectories of a finished dataset at ``out`` made with the same config (for ``--resume``)."""
    from stages.dataset.layout import open_dataset

    try:
        ds = open_dataset(out)
    except ArtifactError as exc:
        raise UsageError(f"--resume: {out} exists but cannot be read as a dataset ({exc}); use --force") from exc
    with ds:
        fp = ds.manifest.metrics.get("config_fingerprint")
        if fp != fingerprint:
            raise UsageError(
                f"--resume: {out} was made with a different configuration; rerun with its settings or use --force"
            )
        done: dict[int, TrajectoryResult] = {}
        for name in ds.names():
            a = ds.attrs(name)
            done[int(a["index"])] = TrajectoryResult(
                int(a["index"]), int(a["seed"]), False, "", ds.load(name), float(a.get("sim_time", 0.0)),
                float(a.get("wall_time", 0.0)), float(a.get("cpu_time", 0.0)),
                {k: a[k].item() for k in ("sole_slip_sum", "sole_slip_n") if k in a},
            )
        for item in ds.manifest.metrics.get("filtered_trajectories", []):
            done[int(item["index"])] = TrajectoryResult(int(item["index"]), int(item["seed"]), True, item["reason"],
                                                        None, 0.0, 0.0, 0.0, {})
    return done


#: Decimal digits kept per field (see the module docstring); ``time`` and ``contact`` are stored exactly.
FIELD_CLASS = {
    "base_pos": "position", "base_rpy": "position", "feet_pos": "position", "joint_pos": "position",
    "command": "position", "base_linvel": "velocity", "base_angvel": "velocity", "joint_vel": "joint_velocity",
    "joint_torque": "torque", "base_quat": "quaternion",
}


@contextlib.contextmanager
def _create_compact(out: Path, manifest: artifact.Manifest, force: bool) -> Iterator[h5py.File]:
    """Like :func:`stages.artifact.create` (atomic, same manifest attributes) but with the HDF5 1.10 file
    format, whose single-chunk datasets need no chunk B-tree: about 40 KB less per trajectory."""
    with artifact.atomic_path(out, force=force) as tmp:
        with h5py.File(tmp, "w", libver=("v110", "latest")) as h5:
            yield h5
            artifact.finish(h5, manifest)


def write_dataset(
    out: Path,
    manifest: artifact.Manifest,
    results: list[TrajectoryResult],
    *,
    valid_every: int,
    decimals: dict[str, int],
    force: bool,
) -> None:
    """Write the kept trajectories of ``results`` (sorted by index) as a dataset artifact, atomically.
    ``decimals`` maps a field class of :data:`FIELD_CLASS` to its number of decimal digits."""
    kept = sorted((r for r in results if not r.fell), key=lambda r: r.index)
    names = [traj_name(r.index) for r in kept]
    valid = [n for n, r in zip(names, kept, strict=True) if valid_every > 0 and r.index % valid_every == valid_every - 1]
    if not valid and valid_every > 0 and len(names) >= 2:  # small datasets: keep one for validation
        valid = names[-1:]
    train = [n for n in names if n not in set(valid)]
    with _create_compact(out, manifest, force) as h5:
        h5.attrs["fps"] = FPS
        data = h5.create_group("data")
        for name, r in zip(names, kept, strict=True):
            validate_trajectory(r.arrays, name)
            g = data.create_group(name)
            for field in FIELDS:
                a = np.asarray(r.arrays[field])
                if a.dtype == bool:
                    g.create_dataset(field, data=a, compression="gzip", shuffle=True, chunks=a.shape)
                elif field == "time":
                    g.create_dataset(field, data=a.astype(np.float64), compression="gzip", chunks=a.shape)
                else:
                    g.create_dataset(field, data=a.astype(np.float32), scaleoffset=int(decimals[FIELD_CLASS[field]]),
                                     shuffle=True, compression="gzip", compression_opts=6, chunks=a.shape,
                                     fillvalue=np.nan)
            g.attrs["seed"] = r.seed
            g.attrs["fell"] = False
            g.attrs["index"] = r.index
            g.attrs["sim_time"] = r.sim_time  # s simulated, warm-up included
            g.attrs["wall_time"] = r.wall_time  # s of the worker that simulated it
            g.attrs["cpu_time"] = r.cpu_time  # s of that worker's process CPU time
            for key in ("sole_slip_sum", "sole_slip_n"):  # sliding speed sums at the feet soles (quality)
                if key in r.stats:
                    g.attrs[key] = r.stats[key]
        mask = h5.create_group("mask")
        mask.create_dataset("train", data=np.array(train, dtype="S"))
        mask.create_dataset("valid", data=np.array(valid, dtype="S"))
