"""JAX's persistent compilation cache, on by default for the command-line tools.

Folder: ``$JAXDMP_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxdmp/jax``, else
``~/.cache/jaxdmp/jax``. Set ``JAXDMP_CACHE_DIR=off`` to disable.

Every compile is kept, the small ones too: building a Brax system from MJCF and
evosax's CMA-ES constants run a few hundred tiny eager ops, each one compile, and a
warm start loads them back. The traced programs themselves are kept beside it
(:mod:`jaxdmp.cli.programs`).
"""

from __future__ import annotations

import os

import jax


def cache_dir() -> str | None:
    path = os.environ.get("JAXDMP_CACHE_DIR")
    if path == "off":
        return None
    if path:
        return path
    base = os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache"))
    return os.path.join(base, "jaxdmp", "jax")


def enable_compilation_cache() -> str | None:
    """Point JAX's persistent compilation cache at :func:`cache_dir`; returns it."""
    path = cache_dir()
    if path is None:
        return None
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # keep all
    return path
