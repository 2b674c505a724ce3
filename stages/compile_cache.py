"""JAX's persistent compilation cache for every gmmloco command: the planners, the policy and the MJX
training step take from tens of seconds to minutes to compile on a CPU, and a second run of the same
command (same shapes, same JAX) loads them from disk instead. ``JAX_COMPILATION_CACHE_DIR`` chooses the
folder (default ``$XDG_CACHE_HOME/gmmloco/jax``, else ``~/.cache/gmmloco/jax``); set it to an empty
string to switch the cache off."""

from __future__ import annotations

import os
import sys
from pathlib import Path


def compile_cache_dir() -> str:
    if "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return str(base / "gmmloco" / "jax")


def use_compile_cache() -> None:
    """Point this process's JAX at the cache (JAX reads the variable when imported; updated if it was)."""
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", compile_cache_dir())
    if "jax" in sys.modules and os.environ["JAX_COMPILATION_CACHE_DIR"]:
        sys.modules["jax"].config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
