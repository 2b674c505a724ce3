"""train-vae: motion VAEs over the relative trajectory representation (thesis 3.2).

``autoregressive`` (3.2.2): conditional VAE, one 16-d latent per 20 steps given a 2-step context
(:mod:`stages.vae.ar_model`, training :mod:`stages.vae.ar_train`, planner view :mod:`stages.vae.ar_latent`).
``spline`` (3.2.3): latent trajectories as cubic B-splines with two polar dimensions
(:mod:`stages.vae.splines`, :mod:`stages.vae.spline_model`, :mod:`stages.vae.spline_train`,
:mod:`stages.vae.spline_latent`).
Each kind is one entry of the registry :mod:`stages.vae.kinds` (wired in :mod:`stages.vae.ar_kind`,
:mod:`stages.vae.spline_kind`); the training loop both share is :mod:`stages.vae.training`.
The planner uses the VAEs only through :mod:`stages.vae.api` and :func:`load_latent_model`. The library
entry points are :func:`stages.vae.run.run` (train + evaluate) and :func:`stages.vae.run.evaluate`.
Nothing here needs MuJoCo or Drake.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stages.vae import kinds
from stages.vae.store import read_vae


def load_latent_model(path: str | Path) -> Any:
    """Load a VAE artifact (kind ``vae``) as a :class:`stages.vae.api.LatentModel`.

    Returns the artifact's kind's model (by its ``model`` attribute: an
    :class:`~stages.vae.ar_latent.ArLatentModel` or a :class:`~stages.vae.spline_latent.SplineLatentModel`);
    it carries ``model_id`` (also in the artifact manifest's metrics) and ``path``. ArtifactError if the
    file is missing, not a vae artifact, or incomplete.
    """
    stored = read_vae(path)
    return kinds.get(stored["model"]).latent_model(stored)


__all__ = ["load_latent_model"]
