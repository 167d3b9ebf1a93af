"""The service's compile-ahead (server/warmup.py) compiles what a session then uses: a fresh
process learning on a session's learner, built as the worker builds it, adds nothing to the
warmed cache (it finds every compiled shape there)."""

import json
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
    # (its prediction alone, a new cost shape, is enough to show it)
    other = SESSION.replace("[target + [0, 0.04, 0]]", "[]").replace(
        "learner.improve_policy()\n", ""
    )
    assert other.count("improve_policy") == 0
    subprocess.run(
        [sys.executable, "-c", textwrap.dedent(other), str(cache)], check=True, timeout=900
    )
    assert _entries(cache) > warmed


REHEARSAL = """
import json, os, sys
import numpy as np
from learner import enable_compilation_cache
enable_compilation_cache(os.environ["PILCO_JAX_CACHE"])  # the suite's: compiles load from it
import learner.cost, learner.gp, learner.policies, learner.sparse, learner.trajectory
from server.pilco_rig import make_learner
from server.robot.config import EpisodeSettings, RigSettings
from server.robot.tasks import Task
from server.warmup import quick, rehearse

def traced():
    mods = (learner.cost, learner.gp, learner.policies, learner.sparse, learner.trajectory)
    return sum(f._cache_size() for m in mods for f in vars(m).values() if hasattr(f, "_cache_size"))

task, settings, episode = Task(2, 2), RigSettings(), EpisodeSettings()
x0, target = np.array([-0.02, 0.08, 1.2]), np.array([0.01, 0.06, 1.23])
def session(obstacles, config=None):
    return make_learner(task, settings, x0, target, obstacles, 7, episode, config)
real = session([target + [0, 0.04, 0]])
rehearse(session([target + [0, 0.04, 0]], quick(real.config)), task, settings, 10)
rng = np.random.default_rng(7)
u = task.start_pulses(settings) + 0.05 * rng.standard_normal((10, 4))
x = x0 + np.cumsum(0.004 * rng.standard_normal((11, 3)), 0)
counts = [traced()]
for learner_ in (real, session([])):  # the rehearsed shapes, then another
    learner_.add_trial(x, u)
    learner_.fit_model()
    learner_.improve_policy()
    learner_.predict()
    learner_.predict(observed=True)
    counts.append(traced())
print(json.dumps(counts))
"""


def test_a_rehearsal_traces_what_the_first_learning_iteration_calls():
    """The worker's background warm-up (``Worker._warm``): a throwaway learner of the
    session's structure rehearses one iteration, and the session's own first iteration then
    traces nothing new in that process; a learner of another shape does (the check can fail)."""
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(REHEARSAL)],
        check=True,
        timeout=900,
        capture_output=True,
        text=True,
    )
    rehearsed, first, other = json.loads(out.stdout.strip().splitlines()[-1])
    assert rehearsed > 0 and first == rehearsed and other > first
