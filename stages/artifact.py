"""Artifact I/O used by every stage: one HDF5 file per artifact, with a manifest.

Kinds and the stage that writes them: ``dataset`` (gen-dataset), ``vae`` (train-vae), ``policy``
(train-policy), ``plan`` (plan), ``rollout`` (execute). Parameters are stored as trees of HDF5
datasets (:func:`save_tree` / :func:`load_tree`), never pickled, so loading runs no code.

The manifest is JSON in the root attribute ``gmmloco_manifest`` (``kind`` and ``schema_version`` are
also plain root attributes so ``h5ls``/``h5dump`` users see them). It records the kind, schema version,
creation time, package version, git commit, the resolved config, the command line, the seed, the
sha256 of every input artifact, summary metrics and the library versions.

Writes are atomic: the file is written under a temporary name in the target folder, flushed, fsynced
and renamed over the target, so a reader never sees a half-written artifact and an interrupted write
leaves an existing file intact. An existing output is only replaced with ``force=True``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import json
import os
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from stages import __version__
from stages.errors import ArtifactError, OutputExistsError, UsageError

MANIFEST_ATTR = "gmmloco_manifest"

#: Current schema version per artifact kind. Bump when a kind's layout changes incompatibly.
SCHEMA_VERSIONS: dict[str, int] = {"dataset": 1, "vae": 1, "policy": 1, "plan": 1, "rollout": 1}

#: The command that (re)creates each kind, for error messages.
PRODUCERS: dict[str, str] = {
    "dataset": "gmmloco gen-dataset",
    "vae": "gmmloco train-vae",
    "policy": "gmmloco train-policy",
    "plan": "gmmloco plan",
    "rollout": "gmmloco execute",
}
SCHEMA_VERSIONS["evaluation"], PRODUCERS["evaluation"] = 1, "gmmloco eval"  # kind `evaluation` (stages/eval/store.py)

_ENV_PACKAGES = ("numpy", "jax", "jaxlib", "flax", "optax", "mujoco", "mujoco-mjx", "brax", "drake", "h5py")


# ----------------------------------------------------------------------------------------------
# Manifest
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Manifest:
    kind: str
    schema_version: int
    created_at: str
    package_version: str
    git_commit: str | None
    git_dirty: bool | None
    command: str
    seed: int | None
    config: dict[str, Any]
    inputs: list[dict[str, Any]]
    metrics: dict[str, Any]
    environment: dict[str, Any]

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), default=_json_default, sort_keys=False)

    @classmethod
    def from_json(cls, text: str) -> Manifest:
        data = json.loads(text)
        fields = {f.name for f in dataclasses.fields(cls)}
        missing = fields - set(data)
        if missing:
            raise ValueError(f"manifest lacks {sorted(missing)}")
        return cls(**{k: data[k] for k in fields})


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "__array__"):
        return np.asarray(obj).tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _git_state() -> tuple[str | None, bool | None]:
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=here, capture_output=True, text=True, timeout=5, check=True,
            ).stdout.strip()
        )
        return commit or None, dirty
    except (OSError, subprocess.SubprocessError):
        return None, None


def _environment() -> dict[str, Any]:
    env: dict[str, Any] = {"python": sys.version.split()[0], "platform": sys.platform}
    for name in _ENV_PACKAGES:
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    if "jax" in sys.modules:  # only if already imported: no import cost for simulator-only stages
        try:
            env["jax_devices"] = [str(d) for d in sys.modules["jax"].devices()]
        except Exception:  # noqa: BLE001 - informational only
            pass
    return env


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def make_manifest(
    kind: str,
    *,
    config: Mapping[str, Any],
    seed: int | None = None,
    inputs: Mapping[str, str | Path] | None = None,
    metrics: Mapping[str, Any] | None = None,
    command: str | None = None,
) -> Manifest:
    """Build a manifest for a new artifact of ``kind``. ``inputs`` maps a role name to an artifact path."""
    if kind not in SCHEMA_VERSIONS:
        raise ValueError(f"unknown artifact kind {kind!r}")
    commit, dirty = _git_state()
    input_list = []
    for role, p in (inputs or {}).items():
        entry: dict[str, Any] = {"role": role, "path": str(p), "sha256": sha256_file(p)}
        with contextlib.suppress(ArtifactError):
            entry["kind"] = read_manifest(p).kind
        input_list.append(entry)
    return Manifest(
        kind=kind,
        schema_version=SCHEMA_VERSIONS[kind],
        created_at=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        package_version=__version__,
        git_commit=commit,
        git_dirty=dirty,
        command=command if command is not None else " ".join(shlex.quote(a) for a in sys.argv),
        seed=seed,
        config=json.loads(json.dumps(dict(config), default=_json_default)),
        inputs=input_list,
        metrics=dict(metrics or {}),
        environment=_environment(),
    )


# ----------------------------------------------------------------------------------------------
# Atomic writes
# ----------------------------------------------------------------------------------------------


def check_output(path: str | Path, force: bool) -> Path:
    """Fail early (before any work) if ``path`` exists and ``force`` is false, or cannot be written."""
    p = Path(path)
    if p.exists() and not force:
        raise OutputExistsError(f"{p} already exists; pass --force to overwrite it")
    if p.exists() and p.is_dir():
        raise UsageError(f"{p} is a directory; give a file path for the output")
    parent = p.parent if str(p.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"cannot write {p}: {parent} is not a directory")
    if parent.exists() and not os.access(parent, os.W_OK):
        raise UsageError(f"cannot write {p}: no write permission in {parent}")
    return p


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success fsync it and rename it over ``path``.

    On an exception (or a kill) the temporary file is removed (or left as ``.<name>.tmp-*``, which no
    reader opens) and an existing ``path`` is untouched.
    """
    target = check_output(path, force)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create the folder for {target}: {exc.strerror}") from exc
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.tmp-", dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        if target.exists() and not force:  # appeared while we worked
            raise OutputExistsError(f"{target} already exists; pass --force to overwrite it")
        os.replace(tmp, target)
        _fsync_dir(target.parent)
    finally:
        if tmp.exists():
            tmp.unlink()


class ArtifactWriter:
    """What :func:`create` yields: the open HDF5 file plus the manifest (metrics may be added)."""

    def __init__(self, h5: h5py.File, manifest: Manifest):
        self.h5 = h5
        self.manifest = manifest

    def __getattr__(self, name: str) -> Any:  # delegate create_dataset, create_group, attrs, ...
        return getattr(self.h5, name)

    def __getitem__(self, key: str) -> Any:
        return self.h5[key]


@contextlib.contextmanager
def create(path: str | Path, manifest: Manifest, *, force: bool = False) -> Iterator[ArtifactWriter]:
    """Write an artifact atomically. The manifest (with any metrics added inside the block) is stored
    when the block ends without error."""
    with atomic_path(path, force=force) as tmp:
        with h5py.File(tmp, "w") as h5:
            writer = ArtifactWriter(h5, manifest)
            yield writer
            h5.attrs["kind"] = manifest.kind
            h5.attrs["schema_version"] = manifest.schema_version
            h5.attrs[MANIFEST_ATTR] = manifest.to_json()


# ----------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------


def _open_h5(path: str | Path) -> h5py.File:
    p = Path(path)
    if not p.exists():
        raise ArtifactError(f"{p} does not exist")
    if p.is_dir():
        raise ArtifactError(f"{p} is a directory, not an artifact file")
    try:
        if not h5py.is_hdf5(p):
            raise ArtifactError(f"{p} is not an HDF5 file (corrupt, truncated or not a gmmloco artifact)")
        return h5py.File(p, "r")
    except ArtifactError:
        raise
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{p} cannot be read as HDF5 (corrupt or truncated?): {exc}") from exc


def _manifest_of(h5: h5py.File, path: str | Path) -> Manifest:
    raw = h5.attrs.get(MANIFEST_ATTR)
    if raw is None:
        raise ArtifactError(f"{path} is an HDF5 file without a gmmloco manifest (not a gmmloco artifact)")
    try:
        return Manifest.from_json(raw if isinstance(raw, str) else raw.decode())
    except (ValueError, TypeError) as exc:
        raise ArtifactError(f"{path} has a corrupt manifest: {exc}") from exc


def read_manifest(path: str | Path) -> Manifest:
    """The manifest of any artifact (no kind check)."""
    with _open_h5(path) as h5:
        return _manifest_of(h5, path)


def _check_kind(m: Manifest, path: str | Path, kind: str | tuple[str, ...] | None) -> None:
    if kind is not None:
        kinds = (kind,) if isinstance(kind, str) else tuple(kind)
        if m.kind not in kinds:
            want = " or ".join(kinds)
            raise ArtifactError(
                f"{path} is a {m.kind!r} artifact, expected {want!r} (made by `{PRODUCERS.get(kinds[0], '?')}`)"
            )
    expected = SCHEMA_VERSIONS.get(m.kind)
    if expected is None:
        raise ArtifactError(f"{path} has unknown artifact kind {m.kind!r}")
    if m.schema_version != expected:
        if m.schema_version < expected:
            hint = f"regenerate it with `{PRODUCERS[m.kind]}`"
        else:
            hint = "it was written by a newer gmmloco; upgrade gmmloco"
        raise ArtifactError(
            f"{path} is a {m.kind!r} artifact of schema version {m.schema_version}, this gmmloco reads "
            f"version {expected}; {hint}"
        )


class Artifact:
    """An open artifact: ``.h5`` (read-only h5py.File), ``.manifest``, ``.path``; use as a context manager."""

    def __init__(self, path: Path, h5: h5py.File, manifest: Manifest):
        self.path = path
        self.h5 = h5
        self.manifest = manifest

    def __enter__(self) -> Artifact:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self.h5.close()

    def __getitem__(self, key: str) -> Any:
        try:
            return self.h5[key]
        except KeyError as exc:
            raise ArtifactError(f"{self.path} ({self.manifest.kind}) lacks '{key}'; the file is incomplete") from exc

    def __contains__(self, key: str) -> bool:
        return key in self.h5


def open_artifact(path: str | Path, kind: str | tuple[str, ...] | None = None) -> Artifact:
    """Open an artifact read-only, checking its kind and schema version."""
    h5 = _open_h5(path)
    try:
        m = _manifest_of(h5, path)
        _check_kind(m, path, kind)
    except BaseException:
        h5.close()
        raise
    return Artifact(Path(path), h5, m)


# ----------------------------------------------------------------------------------------------
# Parameter trees
# ----------------------------------------------------------------------------------------------


def save_tree(group: h5py.Group, tree: Any, name: str = "params") -> None:
    """Store a nested dict/list of arrays (e.g. flax params) as HDF5 groups and datasets."""

    def _put(g: h5py.Group, key: str, node: Any) -> None:
        if isinstance(node, Mapping):
            sub = g.create_group(key)
            sub.attrs["__type__"] = "dict"
            for k, v in node.items():
                if not isinstance(k, str) or "/" in k:
                    raise ValueError(f"tree keys must be strings without '/', got {k!r}")
                _put(sub, k, v)
        elif isinstance(node, list | tuple):
            sub = g.create_group(key)
            sub.attrs["__type__"] = "list" if isinstance(node, list) else "tuple"
            sub.attrs["__len__"] = len(node)
            for i, v in enumerate(node):
                _put(sub, str(i), v)
        elif node is None:
            sub = g.create_group(key)
            sub.attrs["__type__"] = "none"
        else:
            g.create_dataset(key, data=np.asarray(node))

    _put(group, name, tree)


def load_tree(group: h5py.Group, name: str = "params") -> Any:
    """Inverse of :func:`save_tree`; arrays come back as numpy arrays (0-d arrays as numpy scalars)."""

    def _get(node: Any) -> Any:
        if isinstance(node, h5py.Dataset):
            value = node[()]
            return value
        kind = node.attrs.get("__type__", "dict")
        if kind == "none":
            return None
        if kind in ("list", "tuple"):
            items = [_get(node[str(i)]) for i in range(int(node.attrs["__len__"]))]
            return items if kind == "list" else tuple(items)
        return {k: _get(node[k]) for k in node.keys()}

    if name not in group:
        raise ArtifactError(f"{group.file.filename} lacks the parameter group '{group.name}/{name}'")
    return _get(group[name])


def save_json_attr(obj: h5py.HLObject, key: str, value: Any) -> None:
    obj.attrs[key] = json.dumps(value, default=_json_default)


def load_json_attr(obj: h5py.HLObject, key: str) -> Any:
    raw = obj.attrs[key]
    return json.loads(raw if isinstance(raw, str) else raw.decode())
