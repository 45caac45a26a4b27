"""Opting into JAX's persistent compilation cache (explicitly: the library never does it on import).

The highway planner's first call compiles for tens of seconds; with the cache on, later processes
load the compiled code from disk instead:

    import ard_pp
    ard_pp.enable_compilation_cache()  # ~/.cache/ard-pp/jax (or $XDG_CACHE_HOME/ard-pp/jax)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any


def default_cache_dir() -> str:
    """`$XDG_CACHE_HOME/ard-pp/jax`, or `~/.cache/ard-pp/jax` when XDG_CACHE_HOME is unset."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "ard-pp", "jax")


def enable_compilation_cache(path: str | os.PathLike[str] | None = None, min_compile_seconds: float = 0.2) -> str:
    """Keep JAX's compiled functions in `path` across processes; returns the folder used.

    This changes JAX's process-wide configuration (`jax_compilation_cache_dir` and the thresholds
    for what is stored), so only an application calls it, once, before planning; a library
    importing ard_pp is left alone.

    Args:
      path: the cache folder (created if missing; `~` expanded); `default_cache_dir()` when None.
      min_compile_seconds: compilations faster than this are not stored (JAX's default is 1 s; the
        planner's many small buckets compile in less).

    Returns:
      The absolute folder the cache lives in.
    """
    import jax

    folder = os.path.abspath(os.path.expanduser(os.fspath(path))) if path is not None else default_cache_dir()
    os.makedirs(folder, exist_ok=True)
    # JAX's `config.update` is unannotated: (option name, value) -> None.
    update: Callable[[str, Any], None] = jax.config.update
    update("jax_compilation_cache_dir", folder)
    update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
