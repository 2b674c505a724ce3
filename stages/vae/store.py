"""The VAE artifact (kind ``vae``) and training checkpoints.

Artifact layout (one HDF5 file, schema version 1)::

    root attrs: model ("autoregressive" | "spline"), model_config (JSON: the network architecture),
                model_id (sha256 of model, model_config, params and normaliser), kind, manifest
    /params        the Flax parameter tree (stages.artifact.save_tree)
    /norm          normaliser arrays (AR: mean, std [35]; spline: lo, hi [22])
    /stats         model statistics (spline: dphase_mean, dphase_std, logr_mean, logr_std)
    /curves/<key>  loss curves, one value per epoch (AR) or per logged iteration (spline)

The manifest's metrics hold ``model_id`` too, so a plan made with one VAE can be checked against
another later without opening the parameters.

A checkpoint (``<out>.ckpt.h5`` next to the output, same atomic writes) holds the resolved config, the
parameters, the optimiser state leaves, the epoch/iteration reached and the loss curves so far.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from stages import artifact
from stages.errors import ArtifactError, UsageError
from stages.vae import kinds
from stages.vae.kinds import NAMES

MODELS = NAMES  # the registry's kinds


def _leaves_sorted(tree: Any, prefix: str = "") -> list[tuple[str, np.ndarray]]:
    if isinstance(tree, Mapping):
        out = []
        for k in sorted(tree):
            out += _leaves_sorted(tree[k], f"{prefix}/{k}")
        return out
    if isinstance(tree, list | tuple):
        out = []
        for i, v in enumerate(tree):
            out += _leaves_sorted(v, f"{prefix}/{i}")
        return out
    return [(prefix, np.asarray(tree))]


def model_id(model: str, model_config: Mapping[str, Any], params: Any, arrays: Mapping[str, Any]) -> str:
    """A stable content hash of a trained model (independent of file metadata and creation time)."""
    h = hashlib.sha256()
    h.update(model.encode())
    h.update(json.dumps(model_config, sort_keys=True).encode())
    for name, a in _leaves_sorted({"params": params, "arrays": dict(arrays)}):
        a = np.ascontiguousarray(a)
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def checkpoint_path(out: str | Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".ckpt.h5")


def write_vae(
    path: str | Path,
    manifest: artifact.Manifest,
    *,
    model: str,
    model_config: Mapping[str, Any],
    params: Any,
    norm: Mapping[str, Any],
    stats: Mapping[str, Any] | None = None,
    curves: Mapping[str, Any] | None = None,
    force: bool = False,
) -> str:
    """Write the VAE artifact atomically; returns its model id (also put into manifest.metrics)."""
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}")
    mid = model_id(model, model_config, params, {**dict(norm), **dict(stats or {})})
    manifest.metrics["model_id"] = mid
    manifest.metrics["model"] = model
    with artifact.create(path, manifest, force=force) as w:
        w.h5.attrs["model"] = model
        w.h5.attrs["model_id"] = mid
        artifact.save_json_attr(w.h5, "model_config", dict(model_config))
        artifact.save_tree(w.h5, params, "params")
        for group, content in (("norm", norm), ("stats", stats or {}), ("curves", curves or {})):
            g = w.h5.create_group(group)
            for k, v in content.items():
                g.create_dataset(k, data=np.asarray(v))
    return mid


def read_vae(path: str | Path, expect_model: str | None = None) -> dict[str, Any]:
    """Read a VAE artifact -> dict(model, model_config, params, norm, stats, curves, model_id, manifest).

    Raises ArtifactError if it is not a vae artifact, lacks the model attribute or is the wrong model.
    """
    with artifact.open_artifact(path, "vae") as a:
        h5 = a.h5
        model = h5.attrs.get("model")
        if isinstance(model, bytes):
            model = model.decode()
        if model not in MODELS:
            raise ArtifactError(f"{path} is a vae artifact without a valid 'model' attribute (got {model!r}); "
                                "retrain it with `gmmloco train-vae`")
        if expect_model is not None and model != expect_model:
            raise ArtifactError(f"{path} holds a {model!r} VAE, expected {expect_model!r}")
        try:
            out = {
                "model": model,
                "model_config": artifact.load_json_attr(h5, "model_config"),
                "params": artifact.load_tree(h5, "params"),
                "norm": {k: np.asarray(v[()]) for k, v in a["norm"].items()},
                "stats": {k: np.asarray(v[()]) for k, v in a["stats"].items()},
                "curves": {k: np.asarray(v[()]) for k, v in a["curves"].items()},
                "model_id": str(h5.attrs.get("model_id", "")),
                "manifest": a.manifest,
                "path": str(path),
            }
        except KeyError as exc:
            raise ArtifactError(f"{path} is an incomplete vae artifact ({exc}); retrain it") from exc
        # the model id covers model, model_config, params and normaliser: it also checks the root attributes of
        # files whose payload checksums do not cover them (written before issue #38, the shipped ones)
        if out["model_id"]:
            try:
                mid = model_id(model, out["model_config"], out["params"], {**out["norm"], **out["stats"]})
            except (TypeError, ValueError):
                mid = None
            if mid != out["model_id"]:
                raise ArtifactError(f"{path} is corrupt or incomplete: its parameters or model_config do not match "
                                    "its model_id (damaged, removed or edited); retrain it with `gmmloco train-vae` "
                                    "or restore a copy")
    kinds.check_stored(out)
    return out


def write_checkpoint(path: str | Path, config: Mapping[str, Any], state: Mapping[str, Any]) -> None:
    """Atomically (over)write a training checkpoint: config + state tree (arrays, lists, dicts, numbers)."""
    with artifact.atomic_path(path, force=True) as tmp:
        import h5py

        with h5py.File(tmp, "w") as h5:
            artifact.save_json_attr(h5, "config", dict(config))
            h5.attrs["gmmloco_checkpoint"] = 1
            artifact.save_tree(h5, _numbers_to_arrays(state), "state")


def _numbers_to_arrays(tree: Any) -> Any:
    if isinstance(tree, Mapping):
        return {k: _numbers_to_arrays(v) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [_numbers_to_arrays(v) for v in tree]
    if isinstance(tree, str):
        return np.bytes_(tree.encode())
    return np.asarray(tree)


def read_checkpoint(path: str | Path) -> tuple[dict, dict]:
    """-> (config, state). UsageError if missing, ArtifactError if unreadable."""
    import h5py

    p = Path(path)
    if not p.exists():
        raise UsageError(f"--resume: no checkpoint at {p}; start without --resume")
    try:
        with h5py.File(p, "r") as h5:
            if "gmmloco_checkpoint" not in h5.attrs:
                raise ArtifactError(f"{p} is not a gmmloco training checkpoint; delete it or start without --resume")
            return artifact.load_json_attr(h5, "config"), artifact.load_tree(h5, "state")
    except (OSError, KeyError, ValueError) as exc:
        raise ArtifactError(f"checkpoint {p} is unreadable ({exc}); delete it and start without --resume") from exc
