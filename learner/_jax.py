"""jax set-up shared by the learner: float64 everywhere, and the persistent compilation cache.

Importing this module switches jax to 64-bit floats (PILCO's moment matching and Cholesky solves
are not accurate enough in float32). The compilation cache is opt-in because writing to disk is
the caller's business: the command line and the service point it under ``data/``.
"""

from __future__ import annotations

import os

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")


def enable_compilation_cache(path: str | os.PathLike[str]) -> None:
    """Keep jax's compiled functions in ``path`` so a new process compiles a shape in ~0.3 s."""
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", os.fspath(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
