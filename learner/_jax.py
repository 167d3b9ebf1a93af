"""jax set-up shared by the learner: float64, the XLA options of every jit, and the compile cache.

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

#: XLA CPU options for every compiled learner function, each measured on J + gradient (`pilco-lab
#: bench learner`, README "Benchmarks"):
#: - 512-bit vectors where the CPU has them (XLA prefers 256 bits by default, to spare older
#:   chips the AVX-512 clock drop): the O(n^2) fused exponentials of moment matching run ~25%
#:   faster, J + gradient 6-9%, with bit-identical results;
#: - YNNPACK for single matrix products only: by default it also takes over small fused
#:   reductions (the n x D x D einsums of each step), which it runs at ~10 ns per element;
#:   without them J + gradient is another ~6% faster (results equal to 2e-10).
#: These are XLA flags of jax 0.10 (pyproject pins it): an unknown option fails the compile.
COMPILER_OPTIONS = {
    "xla_cpu_prefer_vector_width": 512,
    "xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT",
}

#: ``jax.jit`` with the learner's compiler options; every compiled function here uses it.
jit = partial(jax.jit, compiler_options=COMPILER_OPTIONS)


def enable_compilation_cache(path: str | os.PathLike[str]) -> None:
    """Keep jax's compiled functions in ``path`` so a new process compiles a shape in ~0.3 s."""
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", os.fspath(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
