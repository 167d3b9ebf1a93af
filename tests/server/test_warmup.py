"""The service's compile-ahead (server/warmup.py) compiles what a session then uses: a fresh
process learning on a session's learner, built as the worker builds it, adds nothing to the
warmed cache (it finds every compiled shape there)."""

import subprocess
import sys
import textwrap

import pytest

from server.warmup import marker

pytestmark = pytest.mark.slow

SESSION = """
import sys
from pathlib import Path
import numpy as np
from learner import enable_compilation_cache
enable_compilation_cache(Path(sys.argv[1]))
from server.pilco_rig import make_learner
from server.robot.config import EpisodeSettings, RigSettings
from server.robot.tasks import Task

task, settings = Task(2, 2), RigSettings()
x0, target = np.array([-0.02, 0.08, 1.2]), np.array([0.01, 0.06, 1.23])
learner = make_learner(task, settings, x0, target, [target + [0, 0.04, 0]], 7, EpisodeSettings())
rng = np.random.default_rng(7)
u = task.start_pulses(settings) + 0.05 * rng.standard_normal((10, 4))
learner.add_trial(x0 + np.cumsum(0.004 * rng.standard_normal((11, 3)), 0), u)
learner.fit_model()
learner.improve_policy()
learner.predict()
"""


def _entries(cache):
    return {p.name for p in cache.iterdir() if not p.name.startswith("warmup")}


def test_a_session_after_the_warmup_compiles_nothing_new(tmp_path):
    cache = tmp_path / "cache"
    code = f"from pathlib import Path; from server.warmup import main; main(Path({str(cache)!r}), "
    code += "[(1, 64)])"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=900)
    assert marker(cache).exists()
    warmed = _entries(cache)
    assert len(warmed) >= 3  # evidence, J and its gradient, the prediction
    subprocess.run(
        [sys.executable, "-c", textwrap.dedent(SESSION), str(cache)], check=True, timeout=900
    )
    assert _entries(cache) == warmed
    # and a session of another shape (no warm-up for it) does compile: the check can fail
    other = SESSION.replace("[target + [0, 0.04, 0]]", "[]")
    subprocess.run(
        [sys.executable, "-c", textwrap.dedent(other), str(cache)], check=True, timeout=900
    )
    assert _entries(cache) > warmed
