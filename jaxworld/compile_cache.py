"""JAX's persistent compilation cache for the command lines: a second run of the same command loads its
compiled programs from disk instead of compiling them again.

On by default for `jaxworld`, `agents` and `llawco`, in `$XDG_CACHE_HOME/jaxworld/jax` (or
`~/.cache/jaxworld/jax`); `JAXWORLD_COMPILE_CACHE=DIR` moves it, `JAXWORLD_COMPILE_CACHE=off` turns it off.
"""

from __future__ import annotations

import os

ENV = "JAXWORLD_COMPILE_CACHE"


def cache_dir() -> str | None:
    """Where compiled programs are kept (None when the cache is off)."""
    value = os.environ.get(ENV, "")
    if value.lower() in ("off", "0", "false", "no"):
        return None
    if value:
        return value
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxworld", "jax")


def enable() -> str | None:
    """Turn the persistent cache on (unless switched off); returns its folder. Call before compiling."""
    path = cache_dir()
    if path is None:
        return None
    import jax

    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache rather than fail
    jax.config.update("jax_compilation_cache_dir", path)
    # Cache every program that took a noticeable time to compile (the default skips those under 1 s).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    return path
