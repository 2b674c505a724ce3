"""Untrained VAEs for tests and benchmarks (test doubles: random weights, not trained models).

They are the real VAE classes of :mod:`stages.vae` with randomly initialised parameters and a plausible
normalisation (standing-pose means, typical trotting spreads), so the planner runs its real code path
and benchmark timings match trained models of the same architecture ("thesis" sizes). Plans made with
them are not meaningful motions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages import artifact
from stages.plan.start import standing_history
from stages.robot.representation import CTX_DIM, REL_DIM, abs_to_rel
from stages.vae import kinds

#: the "tiny" size of every kind's networks
TINY = {"encoder_hidden": [32, 16], "decoder_hidden": [16, 32]}


def _typical() -> tuple[np.ndarray, np.ndarray]:
    """Mean and spread of the 35 context-form columns around the standing pose."""
    rel = abs_to_rel(standing_history(3))[-1]
    mean = np.zeros(CTX_DIM)
    mean[:REL_DIM] = rel
    mean[18:22] = 0.6  # contact frequency of a trot
    std = np.array([0.3, 0.15, 0.02, 0.03, 0.03, 0.4] + [0.05] * 12 + [0.5] * 4 + [0.05] + [0.3] * 12)
    return mean, std


def _model_config(kind: str, size: str) -> dict:
    cfg = kinds.get(kind).default_model_config()
    if size == "tiny":
        cfg.update(TINY)
    elif size != "thesis":
        raise ValueError(f"size must be 'thesis' or 'tiny', got {size!r}")
    return cfg


def untrained_stored(kind: str, *, seed: int = 0, size: str = "thesis") -> dict[str, Any]:
    """What :func:`stages.vae.store.read_vae` would return for an untrained model."""
    import jax

    cfg = _model_config(kind, size)
    key = jax.random.PRNGKey(seed)
    mean, std = _typical()
    if kind == "autoregressive":  # a plausible normalisation and statistics of each kind's own form
        norm = {"mean": mean.astype(np.float32), "std": std.astype(np.float32)}
        stats: dict[str, Any] = {}
    elif kind == "spline":
        norm = {"lo": (mean[:REL_DIM] - 2 * std[:REL_DIM]).astype(np.float32),
                "hi": (mean[:REL_DIM] + 2 * std[:REL_DIM]).astype(np.float32)}
        stats = {"dphase_mean": np.float32(0.25), "dphase_std": np.float32(0.05),
                 "logr_mean": np.float32(0.0), "logr_std": np.float32(0.5)}
    else:
        raise ValueError(f"kind must be 'autoregressive' or 'spline', got {kind!r}")
    params = jax.tree.map(np.asarray, kinds.get(kind).init_params(cfg, key))
    return {"model": kind, "model_config": cfg, "params": params, "norm": norm, "stats": stats,
            "curves": {}, "model_id": f"untrained-{kind}-{size}-{seed}", "manifest": None, "path": ""}


def untrained_model(kind: str, *, seed: int = 0, size: str = "thesis") -> Any:
    """An untrained LatentModel (autoregressive or spline)."""
    return kinds.get(kind).latent_model(untrained_stored(kind, seed=seed, size=size))


def write_untrained_vae(path: str | Path, kind: str, *, seed: int = 0, size: str = "tiny", force: bool = False) -> Path:
    """Write an untrained VAE artifact (kind ``vae``) that ``load_latent_model`` reads."""
    from stages.vae.store import write_vae

    st = untrained_stored(kind, seed=seed, size=size)
    m = artifact.make_manifest("vae", config={"untrained": True, "model": kind, "size": size}, seed=seed,
                               command="stages.plan.testing.write_untrained_vae")
    write_vae(path, m, model=kind, model_config=st["model_config"], params=st["params"], norm=st["norm"],
              stats=st["stats"], force=force)
    return Path(path)
