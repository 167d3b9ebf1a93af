"""Fits that once hung: jaxlib 0.10's batched LAPACK kernels deadlock XLA's CPU thread pool.

A batched Cholesky or triangular solve splits its batch over the pool and blocks its own pool
thread until the pieces finish; two such calls at once on a two-thread pool wait for each other
for ever. The FITC evidence, vmapped over outputs, hung on its second evaluation at m = 200 on
every unpinned run on two cores. The evidences now factorise one output at a time.

Each fit runs in a fresh process (the pool is sized from the CPUs the process may use, so it
needs at least two) under a time limit far above its normal time (about 10 s here).
"""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign

FIT = """
import numpy as np
from learner import SparseGP
rng = np.random.default_rng(0)
X = rng.standard_normal((400, 7))
Y = np.sin(X[:, :3]) + 0.05 * rng.standard_normal((400, 3))
gp = SparseGP.fit(X, Y, n_inducing=200, maxiter=5)
print(np.isfinite(gp.log_evidence()))
"""


@pytest.mark.skipif(
    len(os.sched_getaffinity(0)) < 2, reason="a one-thread pool cannot deadlock this way"
)
def test_fitc_fit_with_200_pseudo_inputs_finishes_on_a_multithreaded_pool():
    out = subprocess.run(
        [sys.executable, "-c", FIT],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "True"
