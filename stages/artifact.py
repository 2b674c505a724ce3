"""Artifact I/O used by every stage: one HDF5 file per artifact, with a manifest.

Kinds and the stage that writes them: ``dataset`` (gen-dataset), ``vae`` (train-vae), ``policy``
(train-policy), ``plan`` (plan), ``rollout`` (execute). Parameters are stored as trees of HDF5
datasets (:func:`save_tree` / :func:`load_tree`), never pickled, so loading runs no code.

The manifest is JSON in the root attribute ``gmmloco_manifest`` (``kind`` and ``schema_version`` are
also plain root attributes so ``h5ls``/``h5dump`` users see them). It records the kind, schema version,
creation time, package version, git commit, the resolved config, the command line, the seed, the
sha256 of every input artifact, summary metrics, the machine (architecture, CPU count and model) and the
library versions.

Writes are atomic: the file is written under a temporary name in the target folder, flushed, fsynced
and renamed over the target, so a reader never sees a half-written artifact and an interrupted write
leaves an existing file intact. An existing output is only replaced with ``force=True``; a full disk
is a :class:`~stages.errors.DiskFullError` naming the device and the file.

Payload checksums: the manifest's ``payload`` records the sha256 of every HDF5 dataset in the file
(``entries``: path -> sha256 of dtype, shape and the decoded values) and one ``sha256`` over those
entries, and (``attributes``, in artifacts written since issue #38) the sha256 of every root attribute
but the manifest itself (``model_config``, ``scenario``, ``kind`` ...), so a manifest can still be amended
without touching the data. :func:`open_artifact` verifies them: the root attributes and every dataset at
open for the small kinds, and for ``dataset`` artifacts each dataset when it is read (plus the list of
entries and the root attributes at open), so opening a large dataset to read one trajectory stays cheap.
A mismatch, a missing or an unlisted entry is an :class:`~stages.errors.ArtifactError` naming the file and
the entry. Artifacts written before checksums existed (no ``payload``, or no ``attributes`` in it) load as
before, unverified where nothing is recorded and without a warning; ``gmmloco info --verify`` reports them
as "no checksum" / "root attributes not covered". Attributes of groups and datasets are not covered.

Every open also checks the manifest's schema (the type of each field, the keys of ``inputs`` and
``payload``; :func:`check_manifest`) and that the file holds hard links only: soft, external and
dangling links (which gmmloco never writes, and which would let a checked file read data from elsewhere)
are an :class:`~stages.errors.ArtifactError`.

Output locks (:func:`output_lock`, from :mod:`stages.locks`) keep a second process from writing the
same output while a stage runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import json
import os
import platform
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
from stages.config import nesting_depth
from stages.errors import (
    ArtifactError,
    DiskFullError,
    GmmlocoError,
    OutputExistsError,
    UsageError,
    disk_full,
    is_disk_full,
)
from stages.locks import lock_path, output_lock  # noqa: F401 - re-exported: stages use artifact.output_lock
from stages.paths import Folder, check_io, check_output, output_problem, what_is  # noqa: F401 - re-exported

MANIFEST_ATTR = "gmmloco_manifest"
PAYLOAD_SCHEME = "sha256-datasets-v1"
#: kinds whose payload is verified dataset by dataset as it is read (large files), not all at open
LAZY_VERIFY_KINDS = frozenset({"dataset"})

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
    #: payload checksums (see the module docstring); None for artifacts written before they existed
    payload: dict[str, Any] | None = None

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), default=_json_default, sort_keys=False)

    @classmethod
    def from_json(cls, text: str) -> Manifest:
        """Parse and check (:func:`check_manifest`) a manifest; ValueError saying what is wrong."""
        try:
            data = json.loads(text)
        except RecursionError:
            raise ValueError("it is nested too deeply to be a manifest") from None
        check_manifest(data)
        return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data})


#: the manifest's fields and their JSON types (``None``: null allowed); ``payload`` may be absent
_MANIFEST_TYPES: dict[str, tuple[type, ...]] = {
    "kind": (str,), "schema_version": (int,), "created_at": (str,), "package_version": (str,),
    "git_commit": (str, type(None)), "git_dirty": (bool, type(None)), "command": (str,), "seed": (int, type(None)),
    "config": (dict,), "inputs": (list,), "metrics": (dict,), "environment": (dict,), "payload": (dict, type(None)),
}
_INPUT_TYPES = {"role": (str,), "path": (str,), "sha256": (str,)}
_INPUT_OPTIONAL = {"kind": (str,), "payload_sha256": (str, type(None))}
_PAYLOAD_TYPES = {"scheme": (str,), "sha256": (str,), "datasets": (int,), "entries": (dict,)}
_PAYLOAD_OPTIONAL = {"attributes": (dict,), "added": (dict,)}
#: deeper JSON than this is no manifest (and would overflow recursive readers such as ``info``)
MAX_MANIFEST_DEPTH = 100


def _json_type(value: Any) -> str:
    for t, name in ((bool, "a boolean"), (int, "an integer"), (float, "a number"), (str, "a string"),
                    (list, "a list"), (dict, "an object"), (type(None), "null")):
        if isinstance(value, t):
            return name
    return type(value).__name__


def _check_fields(data: dict, types: Mapping[str, tuple[type, ...]], where: str, *, required: bool = True) -> None:
    for key, allowed in types.items():
        if key not in data:
            if required:
                raise ValueError(f"{where or 'it'} lacks '{key}'")
            continue
        v = data[key]
        ok = isinstance(v, allowed) and not (isinstance(v, bool) and bool not in allowed)
        if not ok:
            want = " or ".join(_json_type(t()) if t is not type(None) else "null" for t in allowed)
            raise ValueError(f"{where + ' ' if where else ''}'{key}' must be {want}, got {_json_type(v)}")


def check_manifest(data: Any) -> None:
    """The one schema check of a manifest as read from a file: every field present with its JSON type,
    every input with role, path and sha256, a payload (if any) with scheme, sha256, datasets and string
    entries, and no deeper nesting than :data:`MAX_MANIFEST_DEPTH`. ValueError saying what is wrong."""
    if not isinstance(data, dict):
        raise ValueError(f"it is {_json_type(data)}, not a JSON object")
    if nesting_depth(data, MAX_MANIFEST_DEPTH) > MAX_MANIFEST_DEPTH:
        raise ValueError(f"it is nested more than {MAX_MANIFEST_DEPTH} levels deep")
    _check_fields(data, {k: v for k, v in _MANIFEST_TYPES.items() if k != "payload"}, "")
    _check_fields(data, {"payload": _MANIFEST_TYPES["payload"]}, "", required=False)
    for i, entry in enumerate(data["inputs"]):
        where = f"inputs[{i}]"
        if not isinstance(entry, dict):
            raise ValueError(f"{where} must be an object, got {_json_type(entry)}")
        _check_fields(entry, _INPUT_TYPES, where)
        _check_fields(entry, _INPUT_OPTIONAL, where, required=False)
    payload = data.get("payload")
    if payload is not None:
        _check_fields(payload, _PAYLOAD_TYPES, "payload")
        _check_fields(payload, _PAYLOAD_OPTIONAL, "payload", required=False)
        for key in ("entries", "attributes"):
            bad = [k for k, v in payload.get(key, {}).items() if not isinstance(v, str)]
            if bad:
                raise ValueError(f"payload {key} '{bad[0]}' must be a sha256 string")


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


def _cpu_model() -> str | None:
    """The CPU's model name (Linux ``/proc/cpuinfo``; None elsewhere)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return None


def _environment() -> dict[str, Any]:
    # the machine (where results were measured: eval tables name it), then the package versions
    env: dict[str, Any] = {"python": sys.version.split()[0], "platform": sys.platform, "machine": platform.machine(),
                           "cpus": os.cpu_count(), "cpu_model": _cpu_model()}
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
    """sha256 of a regular file (ArtifactError for anything else: a FIFO would block, a device never end)."""
    problem = what_is(path)
    if problem is not None:
        raise ArtifactError(f"{path} {problem}, not an artifact file")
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
            m = read_manifest(p)
            entry["kind"] = m.kind
            if m.payload:  # stays valid when only the input's attributes are rewritten
                entry["payload_sha256"] = m.payload.get("sha256")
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
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.tmp-", dir=target.parent)
    except OSError as exc:
        if is_disk_full(exc):
            raise disk_full(target, exc) from exc
        raise UsageError(f"cannot create the folder for {target}: {exc.strerror}") from exc
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
    try:
        try:
            yield tmp
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        except DiskFullError:
            raise
        except OSError as exc:  # h5py's write errors are OSErrors too
            if is_disk_full(exc):
                raise disk_full(target, exc) from exc
            raise
        problem = output_problem(target)  # a device, FIFO or folder that appeared while we worked
        if problem is not None:
            raise UsageError(f"cannot write {target}: it {problem}, not a regular file; nothing was replaced")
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
        # HDF5 1.8 object headers at least: manifests with many payload entries exceed 64 KB
        with h5py.File(tmp, "w", libver=("v108", "latest")) as h5:
            writer = ArtifactWriter(h5, manifest)
            yield writer
            finish(h5, manifest)


def finish(h5: h5py.File, manifest: Manifest) -> None:
    """Record the payload checksums in ``manifest`` and write it (and kind, schema) as root attributes;
    the last step of every artifact writer, when all datasets are written."""
    h5.attrs["kind"] = manifest.kind
    h5.attrs["schema_version"] = manifest.schema_version
    manifest.payload = payload_record(payload_digests(h5), attribute_digests(h5))
    h5.attrs[MANIFEST_ATTR] = manifest.to_json()


# ----------------------------------------------------------------------------------------------
# Payload checksums
# ----------------------------------------------------------------------------------------------


def array_digest(value: Any) -> str:
    """sha256 of an array's dtype, shape and values (as HDF5 returns them when a dataset is read)."""
    h = hashlib.sha256()
    if isinstance(value, h5py.Empty):
        h.update(b"empty:" + str(value.dtype).encode())
        return h.hexdigest()
    a = np.asarray(value)
    h.update(f"{a.dtype.str}|{a.shape}|".encode())
    if a.dtype.kind == "O":  # variable-length strings or bytes
        for item in a.ravel():
            b = item if isinstance(item, bytes) else str(item).encode()
            h.update(len(b).to_bytes(8, "little") + b)
    else:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _dataset_paths(h5: h5py.File) -> list[str]:
    names: list[str] = []
    h5.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
    return sorted(names)


def _read(h5: h5py.File, name: str, path: str | Path, kind: str | None = None) -> Any:
    try:
        return h5[name][()]
    except (OSError, ValueError, RuntimeError, TypeError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ArtifactError(f"{path} is corrupt: '{name}' cannot be read ({first}); {_remedy(path, kind)}") from exc


def payload_digests(h5: h5py.File, path: str | Path | None = None) -> dict[str, str]:
    """{dataset path: sha256} of every dataset in the file (reads them all)."""
    where = path if path is not None else h5.filename
    return {name: array_digest(_read(h5, name, where)) for name in _dataset_paths(h5)}


def payload_root(entries: Mapping[str, str]) -> str:
    h = hashlib.sha256()
    for name in sorted(entries):
        h.update(f"{name}\t{entries[name]}\n".encode())
    return h.hexdigest()


def attribute_digests(h5: h5py.File) -> dict[str, str]:
    """{root attribute name: sha256 of its value} of every root attribute but the manifest."""
    return {name: array_digest(h5.attrs[name]) for name in sorted(h5.attrs) if name != MANIFEST_ATTR}


def payload_record(entries: Mapping[str, str], attributes: Mapping[str, str] | None = None) -> dict[str, Any]:
    record = {"scheme": PAYLOAD_SCHEME, "sha256": payload_root(entries), "datasets": len(entries),
              "entries": dict(sorted(entries.items()))}
    if attributes is not None:
        record["attributes"] = dict(sorted(attributes.items()))
    return record


def verify_attributes(h5: h5py.File, m: Manifest, path: str | Path) -> int | None:
    """Check the root attributes against the manifest's ``payload.attributes``: the number checked, or None
    if the artifact records none (written before they were covered). ArtifactError on a mismatch, a
    missing or an unlisted attribute."""
    record = (m.payload or {}).get("attributes")
    if record is None:
        return None
    names = [n for n in h5.attrs if n != MANIFEST_ATTR]
    for name in sorted(set(record) - set(names)):
        raise ArtifactError(f"{path} is incomplete: it lacks the root attribute '{name}', which its manifest "
                            f"lists; {_remedy(path, m.kind)}")
    for name in sorted(set(names) - set(record)):
        raise ArtifactError(f"{path} has a root attribute '{name}' that its manifest does not list (the file "
                            f"was modified after it was written); {_remedy(path, m.kind)}")
    for name in sorted(names):
        try:
            value = h5.attrs[name]
        except (OSError, ValueError, TypeError, KeyError) as exc:
            raise ArtifactError(f"{path} is corrupt: its root attribute '{name}' cannot be read; "
                                f"{_remedy(path, m.kind)}") from exc
        if array_digest(value) != record[name]:
            raise ArtifactError(f"{path} is corrupt: its root attribute '{name}' does not match its checksum "
                                f"(damaged or edited since it was written); {_remedy(path, m.kind)}")
    return len(names)


def _remedy(path: str | Path, kind: str | None = None) -> str:
    if kind in PRODUCERS:
        return f"restore it from a copy or make it again with `{PRODUCERS[kind]}`"
    return "restore it from a copy or make it again"


def _check_entries(h5: h5py.File, m: Manifest, path: str | Path, names: list[str] | None = None) -> dict[str, str]:
    """The manifest's payload entries after checking their root hash and that the file holds exactly
    those datasets (names only: cheap; ``names``: :func:`hard_links` of the file, if already walked).
    ArtifactError naming a missing or unlisted entry."""
    payload = m.payload or {}
    entries = payload.get("entries")
    if payload.get("scheme") != PAYLOAD_SCHEME or not isinstance(entries, dict):
        raise ArtifactError(f"{path} has a payload checksum of unknown scheme {payload.get('scheme')!r}; "
                            "upgrade gmmloco")
    if payload_root(entries) != payload.get("sha256"):
        raise ArtifactError(f"{path} has a corrupt manifest (its payload entries do not match their checksum); "
                            f"{_remedy(path, m.kind)}")
    if names is None:
        names = hard_links(h5, path, m.kind)
    parents = {n.rsplit("/", 1)[0] for n in names if "/" in n}
    leaves = {n for n in names if n not in parents}
    present = {n for n in leaves if n in entries or h5.get(n, getclass=True) is h5py.Dataset}
    missing = sorted(set(entries) - present)
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        raise ArtifactError(f"{path} is incomplete: it lacks '{missing[0]}'{more}, which its manifest lists; "
                            f"{_remedy(path, m.kind)}")
    extra = sorted(present - set(entries))
    if extra:
        raise ArtifactError(f"{path} holds '{extra[0]}', which its manifest does not list (the file was "
                            f"modified after it was written); {_remedy(path, m.kind)}")
    return entries


def verify_payload(h5: h5py.File, m: Manifest, path: str | Path) -> int | None:
    """Check every dataset against the manifest's checksums. Returns the number of datasets verified, or
    None if the artifact has no checksums (written before they existed). ArtifactError on a mismatch."""
    if m.payload is None:
        return None
    verify_attributes(h5, m, path)
    entries = _check_entries(h5, m, path)
    for name, digest in entries.items():
        _check_value(path, m.kind, name, _read(h5, name, path, m.kind), digest)
    return len(entries)


def _check_value(path: str | Path, kind: str, name: str, value: Any, digest: str | None) -> None:
    if digest is None:
        raise ArtifactError(f"{path} holds '{name}', which its manifest does not list; {_remedy(path, kind)}")
    if array_digest(value) != digest:
        raise ArtifactError(f"{path} is corrupt: '{name}' does not match its checksum (damaged or edited "
                            f"since it was written); {_remedy(path, kind)}")


def add_payload_checksums(path: str | Path) -> dict[str, Any]:
    """Give an artifact written before payload checksums existed its ``payload`` record, in place and
    atomically (a copy is amended, checked and renamed over ``path``). Only the root manifest attribute
    changes: no dataset is rewritten, so the payload (and e.g. a VAE's model_id) stays what it was. The
    record notes the file's sha256 before the change (``added.file_sha256_before``), which is the hash
    that other artifacts' manifests list for it as an input. Returns the payload record."""
    path = Path(path)
    m = read_manifest(path)
    if m.payload is not None:
        raise UsageError(f"{path} already has payload checksums")
    before = sha256_file(path)
    with atomic_path(path, force=True) as tmp:
        import shutil

        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "r+") as h5:
            entries = payload_digests(h5, path)
            record = payload_record(entries, attribute_digests(h5))
            record["added"] = {"at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                               "file_sha256_before": before, "by": "stages.artifact.add_payload_checksums"}
            m.payload = record
            h5.attrs[MANIFEST_ATTR] = m.to_json()
        with h5py.File(tmp, "r") as h5:  # the amended copy reads back with the same payload
            if verify_payload(h5, _manifest_of(h5, tmp), path) != len(entries):
                raise ArtifactError(f"{path}: the amended copy does not verify; the original is unchanged")
    return record


# ----------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------


def _open_h5(path: str | Path) -> h5py.File:
    p = Path(path)
    problem = what_is(p)
    if problem == "does not exist":
        raise ArtifactError(f"{p} does not exist")
    if problem is not None:  # never opened: a FIFO would block, a device be read forever
        raise ArtifactError(f"{p} {problem}, not an artifact file")
    try:
        if not h5py.is_hdf5(p):
            raise ArtifactError(f"{p} is not an HDF5 file (corrupt, truncated or not a gmmloco artifact)")
        return h5py.File(p, "r")
    except ArtifactError:
        raise
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{p} cannot be read as HDF5 (corrupt or truncated?): {exc}") from exc


_LINK_NAMES = {h5py.h5l.TYPE_SOFT: "a soft link", h5py.h5l.TYPE_EXTERNAL: "an external link"}


def hard_links(h5: h5py.File, path: str | Path, kind: str | None = None) -> list[str]:
    """The names of every link in the file (one walk, names only). ArtifactError on a soft, external or
    dangling link: gmmloco writes none, and one would make a checked file read data from elsewhere."""
    names: list[str] = []
    bad: list[tuple[str, int]] = []

    def visit(name: bytes, info: Any) -> None:
        text = name.decode(errors="replace")
        names.append(text)
        if info.type != h5py.h5l.TYPE_HARD:
            bad.append((text, info.type))

    try:
        h5.id.links.visit(visit, info=True)
    except (KeyError, RuntimeError, ValueError, OSError) as exc:
        raise ArtifactError(f"{path} is corrupt: its links cannot be walked ({exc}); {_remedy(path, kind)}") from exc
    if bad:
        name, link_type = bad[0]
        link = h5.get(name, getlink=True)
        target = (f"{link.filename}:{link.path}" if isinstance(link, h5py.ExternalLink) else
                  getattr(link, "path", "?"))
        try:
            dangling = "" if h5.get(name) is not None else ", which does not exist"
        except (KeyError, RuntimeError, ValueError, OSError):
            dangling = ", which cannot be opened"
        what = _LINK_NAMES.get(link_type, "a user-defined link")
        raise ArtifactError(f"{path} holds '{name}', {what} (to {target}{dangling}); gmmloco artifacts hold hard "
                            f"links only (the file was modified after it was written); {_remedy(path, kind)}")
    return names


def _manifest_of(h5: h5py.File, path: str | Path) -> Manifest:
    raw = h5.attrs.get(MANIFEST_ATTR)
    if raw is None:
        raise ArtifactError(f"{path} is an HDF5 file without a gmmloco manifest (not a gmmloco artifact)")
    if isinstance(raw, bytes | np.bytes_):
        raw = bytes(raw).decode(errors="replace")
    if not isinstance(raw, str):
        shape = f" {np.shape(raw)}" if np.ndim(raw) else ""
        raise ArtifactError(f"{path} has a corrupt manifest: it is a{shape} {np.asarray(raw).dtype} value, not a "
                            f"JSON string; {_remedy(path)}")
    try:
        return Manifest.from_json(raw)
    except (ValueError, TypeError) as exc:
        raise ArtifactError(f"{path} has a corrupt manifest: {exc}; {_remedy(path)}") from exc


def read_manifest(path: str | Path) -> Manifest:
    """The manifest of any artifact (no kind check; links and the manifest's schema are checked)."""
    with _open_h5(path) as h5:
        m = _manifest_of(h5, path)
        hard_links(h5, path, m.kind)
        return m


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


#: what a reader raises on a file whose content is not what gmmloco writes (see Artifact.__exit__)
READ_ERRORS = (KeyError, ValueError, TypeError, IndexError, RecursionError)


class _Checked:
    """A group or dataset of a lazily verified artifact: a full read (``d[()]``) of a dataset is checked
    against its payload entry; everything else is delegated to the h5py object."""

    def __init__(self, obj: Any, artifact: Artifact):
        self._obj = obj
        self._artifact = artifact

    def __getattr__(self, name: str) -> Any:
        return getattr(self._obj, name)

    def __contains__(self, key: str) -> bool:
        return key in self._obj

    def __iter__(self) -> Iterator[str]:
        return iter(self._obj)

    def __len__(self) -> int:
        return len(self._obj)

    def __getitem__(self, key: Any) -> Any:
        if isinstance(self._obj, h5py.Dataset):
            name = self._obj.name.lstrip("/")
            whole = isinstance(key, tuple) and key == ()
            a = self._artifact
            value = _read(a.h5, name, a.path, a.manifest.kind) if whole else self._obj[key]
            if whole or key is Ellipsis:
                self._artifact.check(name, value)
            return value
        return _Checked(self._obj[key], self._artifact)


class Artifact:
    """An open artifact: ``.h5`` (read-only h5py.File), ``.manifest``, ``.path``; use as a context manager.

    ``artifact[key]`` reads through the payload check of lazily verified kinds (``dataset``); ``.h5`` is
    the raw file (already verified as a whole for the other kinds)."""

    def __init__(self, path: Path, h5: h5py.File, manifest: Manifest, entries: dict[str, str] | None = None):
        self.path = path
        self.h5 = h5
        self.manifest = manifest
        self._entries = entries  # payload entries to check reads against (lazy kinds), else None

    def check(self, name: str, value: Any) -> None:
        """Verify one dataset's value (as read) against the manifest (no-op without lazy checksums)."""
        if self._entries is not None:
            _check_value(self.path, self.manifest.kind, name, value, self._entries.get(name))

    def __enter__(self) -> Artifact:
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        """Close; a reader's KeyError, ValueError, TypeError, IndexError or RecursionError inside the block
        (an attribute of the wrong type, a missing member, an array of the wrong shape: a file that passed
        its checksums but not what this gmmloco writes) becomes an ArtifactError naming the file (exit 3)."""
        self.close()
        if isinstance(exc, READ_ERRORS) and not isinstance(exc, GmmlocoError):
            raise self._unreadable(exc) from exc

    @contextlib.contextmanager
    def reading(self) -> Iterator[None]:
        """As the ``with`` block of the artifact itself, without closing it: a reader's error is an ArtifactError."""
        try:
            yield
        except READ_ERRORS as exc:
            raise self._unreadable(exc) from exc

    def _unreadable(self, exc: BaseException) -> ArtifactError:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return ArtifactError(f"{self.path} cannot be read as a {self.manifest.kind} artifact ({type(exc).__name__}: "
                             f"{first[:200]}); the file is incomplete or corrupt; {_remedy(self.path, self.manifest.kind)}")

    def close(self) -> None:
        self.h5.close()

    def __getitem__(self, key: str) -> Any:
        try:
            obj = self.h5[key]
        except KeyError as exc:
            raise ArtifactError(f"{self.path} ({self.manifest.kind}) lacks '{key}'; the file is incomplete") from exc
        return _Checked(obj, self) if self._entries is not None else obj

    def __contains__(self, key: str) -> bool:
        return key in self.h5


def open_artifact(path: str | Path, kind: str | tuple[str, ...] | None = None, *, verify: bool = True) -> Artifact:
    """Open an artifact read-only, checking its kind and schema version and (``verify``) its payload
    checksums: all datasets now, or for the kinds in :data:`LAZY_VERIFY_KINDS` the list of datasets now
    and each dataset when it is read through ``artifact[key]``."""
    h5 = _open_h5(path)
    try:
        m = _manifest_of(h5, path)
        _check_kind(m, path, kind)
        names = hard_links(h5, path, m.kind)
        entries = None
        if verify and m.payload is not None:
            if m.kind in LAZY_VERIFY_KINDS:
                verify_attributes(h5, m, path)
                entries = _check_entries(h5, m, path, names)
            else:
                verify_payload(h5, m, path)  # the root attributes too
    except BaseException:
        h5.close()
        raise
    return Artifact(Path(path), h5, m, entries)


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
    """The JSON value of attribute ``key`` (KeyError if absent); ArtifactError if it is not JSON text."""
    raw = obj.attrs[key]
    where = f"{obj.file.filename}: attribute '{key}'" + (f" of {obj.name}" if obj.name != "/" else "")
    if isinstance(raw, bytes | np.bytes_):
        raw = bytes(raw).decode(errors="replace")
    if not isinstance(raw, str):
        raise ArtifactError(f"{where} is a {np.asarray(raw).dtype} value, not JSON text; the file is corrupt or "
                            "was edited; restore it from a copy or make it again")
    try:
        return json.loads(raw)
    except (ValueError, RecursionError) as exc:
        why = "nested too deeply" if isinstance(exc, RecursionError) else "not valid JSON"
        raise ArtifactError(f"{where} is {why}; the file is corrupt or was edited; restore it from a copy or make "
                            "it again") from exc
