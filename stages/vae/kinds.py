"""The registry of VAE kinds (as MuJoCo Playground's environment registry): name -> :class:`VaeKind`.

Everything that differs between the autoregressive and the spline VAE (configs, training, statistics,
the planner view, evaluation, figures, kind-specific ``train-vae`` options) is one :class:`VaeKind`
value, defined by the kind's wiring module (:mod:`stages.vae.ar_kind`, :mod:`stages.vae.spline_kind`).
Code that handles any kind asks :func:`get` instead of testing the name. A new kind is one module that
defines ``KIND`` plus one line in ``_MODULES``.

:data:`NAMES` needs no JAX: the kind modules (JAX, Flax, Optax) are imported by the first :func:`get`
of their kind, so the artifact store, the scenario schema and option parsing can list the names cheaply.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stages.errors import UsageError

if TYPE_CHECKING:  # pragma: no cover
    from stages.vae.api import LatentModel
    from stages.vae.data import TrajectorySet
    from stages.vae.training import TrainResult

#: kind name (``train-vae --model``, the vae artifact's ``model`` attribute) -> module defining ``KIND``
_MODULES = {
    "autoregressive": "stages.vae.ar_kind",
    "spline": "stages.vae.spline_kind",
}
NAMES: tuple[str, ...] = tuple(_MODULES)


@dataclass(frozen=True)
class VaeKind:
    """One VAE kind. ``cfg`` below is a resolved ``train-vae`` config of this kind.

    name: the registry name. unit: what a training step is (``epoch`` or ``iteration``); also the key of
    the step count in a checkpoint, and ``train.<unit>s`` is the total. options: the ``train-vae``
    options only this kind takes.
    default_config() -> the full train-vae config; default_model_config() -> its ``model`` part (the
    architecture); init_params(model_config, key) -> fresh parameters; validate(cfg) raises UsageError.
    train_data(cfg, dataset) -> the training TrajectorySet (train split, trajectories long enough).
    train(cfg, data, *, resume, progress, checkpoint, time_budget_s) -> TrainResult.
    model_stats(params, norm, cfg, data) -> the statistics stored with a finished model ({} if none).
    latent_model(stored) -> the LatentModel of a :func:`stages.vae.store.read_vae`-shaped dict.
    evaluate(model, heldout, train, cfg) -> (metrics, plot data).
    plots(curves, plot, folder) -> paths of the PNGs written into ``folder``.
    """

    name: str
    unit: str
    options: tuple[str, ...]
    default_config: Callable[[], dict[str, Any]]
    default_model_config: Callable[[], dict[str, Any]]
    init_params: Callable[[dict, Any], Any]
    validate: Callable[[dict], None]
    train_data: Callable[[dict, str | Path], TrajectorySet]
    train: Callable[..., TrainResult]
    model_stats: Callable[[Any, Any, dict, TrajectorySet], dict[str, Any]]
    latent_model: Callable[[dict], LatentModel]
    evaluate: Callable[[LatentModel, TrajectorySet, TrajectorySet, dict], tuple[dict, dict]]
    plots: Callable[[dict, dict, Path], list[Path]]

    def total_steps(self, cfg: dict) -> int:
        """Training steps a run of ``cfg`` makes (``train.epochs`` or ``train.iterations``)."""
        return int(cfg["train"][f"{self.unit}s"])


def get(name: str) -> VaeKind:
    """The kind called ``name``; UsageError naming the known kinds otherwise."""
    if name not in _MODULES:
        raise UsageError(f"--model must be one of {', '.join(NAMES)}, got {name!r}")
    kind = importlib.import_module(_MODULES[name]).KIND
    if kind.name != name:
        raise RuntimeError(f"{_MODULES[name]}.KIND is named {kind.name!r}, registered as {name!r}")
    return kind


def check_stored(stored: dict) -> None:
    """ArtifactError unless a :func:`stages.vae.store.read_vae` dict's ``model_config`` is an architecture of
    its kind (the kind's keys, of their types) whose parameters have exactly the stored shapes: an edited
    ``model_config`` (a latent size, a layer width) is refused here, before Flax fails deep in a plan."""
    import jax

    from stages.config import merge
    from stages.errors import ArtifactError

    path, kind = stored.get("path", "the VAE artifact"), get(stored["model"])
    where = f"{path}: its model_config"
    fix = "the file is corrupt or was edited; restore it from a copy or retrain it with `gmmloco train-vae`"
    given, default = stored["model_config"], kind.default_model_config()
    if not isinstance(given, dict):
        raise ArtifactError(f"{where} is not a mapping of architecture keys; {fix}")
    missing, unknown = sorted(set(default) - set(given)), sorted(set(given) - set(default))
    if missing or unknown:
        which = f"lacks '{missing[0]}'" if missing else f"has the unknown key '{unknown[0]}'"
        raise ArtifactError(f"{where} {which} (a {kind.name} VAE has {', '.join(sorted(default))}); {fix}")
    try:
        model_config = merge(default, given)
    except UsageError as exc:
        raise ArtifactError(f"{where}: {exc}; {fix}") from None
    try:
        shapes = jax.eval_shape(lambda: kind.init_params(model_config, jax.random.PRNGKey(0)))
    except Exception as exc:  # noqa: BLE001 - whatever Flax raises for an impossible architecture
        raise ArtifactError(f"{where} describes no valid {kind.name} network ({type(exc).__name__}); {fix}") from None
    want = {jax.tree_util.keystr(k): tuple(v.shape) for k, v in jax.tree_util.tree_flatten_with_path(shapes)[0]}
    have = {jax.tree_util.keystr(k): tuple(getattr(v, "shape", ()))
            for k, v in jax.tree_util.tree_flatten_with_path(stored["params"])[0]}
    for name in sorted(set(want) | set(have)):
        if want.get(name) != have.get(name):
            raise ArtifactError(f"{where} does not match its parameters: params{name} is "
                                f"{have.get(name, 'missing')}, the model_config needs {want.get(name, 'none')}; {fix}")


def check_options(name: str, given: Iterable[str]) -> None:
    """UsageError if ``given`` (kind-specific ``train-vae`` options the user passed) has one that kind
    ``name`` does not take; the message names the kind that takes it."""
    kind = get(name)
    for option in given:
        if option not in kind.options:
            owners = [k for k in NAMES if option in get(k).options]
            takes = ", ".join(kind.options) or "no kind-specific option"
            raise UsageError(f"{option} is for --model {' or '.join(owners) or '(no kind)'}; "
                             f"the {name} model takes {takes}")
