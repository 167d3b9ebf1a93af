"""jax set-up shared by the learner: float64 everywhere, and the persistent compilation cache.

Importing this module switches jax to 64-bit floats (PILCO's moment matching and Cholesky solves
are not accurate enough in float32). The compilation cache is opt-in because writing to disk is
the caller's business: the command line and the service point it under ``data/``.
"""

from __future__ import annotations

import os
from functools import partial

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

#: XLA's CPU backend vectorises for 256-bit registers by default (to spare older chips the
#: clock drop of AVX-512). Moment matching is bound by the O(n^2) exponentials, whose fused
#: loops run about 25% faster with 512-bit vectors where the CPU has them (and as before where
#: it has not): J + gradient 6-9% faster, with bit-identical results (`pilco-lab bench learner`).
COMPILER_OPTIONS = {"xla_cpu_prefer_vector_width": 512}

#: ``jax.jit`` with the learner's compiler options; every compiled function here uses it.
jit = partial(jax.jit, compiler_options=COMPILER_OPTIONS)


def enable_compilation_cache(path: str | os.PathLike[str]) -> None:
    """Keep jax's compiled functions in ``path`` so a new process compiles a shape in ~0.3 s."""
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", os.fspath(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
