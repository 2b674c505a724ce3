"""Compatibility shims between brax 0.14.2 and JAX >= 0.10. Install with :func:`install` before brax trains.

brax 0.14.2 (the newest release) replicates its training state with ``jax.device_put_replicated``,
which JAX removed in 0.10, so ``brax.training.agents.ppo.train`` stops with an AttributeError. The
replacement below keeps brax's pmap layout (a leading device axis, one shard per device): it maps a
constant function over a dummy array with ``jax.pmap``. Drop this module once brax no longer calls the
removed function (``grep -rn device_put_replicated site-packages/brax`` comes back empty).

The replicas carry brax's pmap axis name in their sharding and have no weak types, exactly like the
states brax's own pmapped functions return, so brax's jitted training and evaluation functions compile
once (measured: with an anonymous axis name every evaluation recompiled).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp

#: brax.training.agents.ppo.train._PMAP_AXIS_NAME; replicated arrays carry it in their sharding, and a
#: different name would make every jitted brax function recompile on its second call.
BRAX_PMAP_AXIS = "i"


def device_put_replicated(x: Any, devices: Sequence[Any]) -> Any:
    """Replicate the pytree ``x`` onto ``devices``: every leaf gets a leading axis of len(devices)."""
    devices = list(devices)
    # strong types, as brax's _strip_weak_type gives later states (a weak leaf means one more compile)
    x = jax.tree.map(lambda leaf: jnp.asarray(leaf).astype(jnp.asarray(leaf).dtype), x)
    return jax.pmap(lambda _: x, axis_name=BRAX_PMAP_AXIS, devices=devices)(jnp.zeros(len(devices)))


def install() -> bool:
    """Provide ``jax.device_put_replicated`` if this JAX lacks it. Returns True if the shim was installed."""
    if hasattr(jax, "device_put_replicated") and not getattr(jax.device_put_replicated, "_gmmloco_shim", False):
        return False
    device_put_replicated._gmmloco_shim = True  # type: ignore[attr-defined]
    jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]
    return True


def import_mjx() -> Any:
    """Import ``mujoco.mjx`` with its import-time prints sent to stderr.

    mujoco-mjx 3.17 prints "Failed to import warp: ..." to *stdout* when the optional warp backend is
    absent, which would break ``--json`` output; brax imports mjx too, so call this before importing brax.
    """
    with contextlib.redirect_stdout(sys.stderr):
        from mujoco import mjx
    return mjx
