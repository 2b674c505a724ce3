"""train-vae: motion VAEs over the relative trajectory representation (thesis 3.2).

``autoregressive`` (3.2.2): conditional VAE, one 16-d latent per 20 steps given a 2-step context
(:mod:`stages.vae.ar_model`, training :mod:`stages.vae.ar_train`, planner view :mod:`stages.vae.ar_latent`).
``spline`` (3.2.3): latent trajectories as cubic B-splines with two polar dimensions
(:mod:`stages.vae.splines`, :mod:`stages.vae.spline_model`, :mod:`stages.vae.spline_train`,
:mod:`stages.vae.spline_latent`).
The planner uses both only through :mod:`stages.vae.api` and :func:`load_latent_model`. The library
entry points are :func:`stages.vae.run.run` (train + evaluate) and :func:`stages.vae.run.evaluate`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def load_latent_model(path: str | Path) -> Any:
    """Load a VAE artifact (kind ``vae``) as a :class:`stages.vae.api.LatentModel`.

    Returns an :class:`~stages.vae.ar_latent.ArLatentModel` or a
    :class:`~stages.vae.spline_latent.SplineLatentModel` (by the artifact's ``model`` attribute); both
    carry ``model_id`` (also in the artifact manifest's metrics) and ``path``. ArtifactError if the file
    is missing, not a vae artifact, or incomplete.
    """
    from stages.vae.store import read_vae

    stored = read_vae(path)
    if stored["model"] == "autoregressive":
        from stages.vae.ar_latent import from_stored
    else:
        from stages.vae.spline_latent import from_stored
    return from_stored(stored)


__all__ = ["load_latent_model"]
