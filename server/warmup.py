"""Compile ahead, into jax's persistent cache, what a session's learning iterations will need,
so that a fresh service's first learn job starts its policy search in seconds instead of
compiling first (``pilco-lab warmup``; ``pilco-lab serve`` runs it in the background at
start unless the cache already holds it).

A compiled learner function is keyed by its shapes, not by the numbers of a session (the
target, the obstacles' centres and the data are traced arguments, ``learner/trajectory.py``):
the training-set bucket, the horizon, the number of obstacle penalties and the cost's control
coordinate. A session of the default episode needs, per number of tower penalties (0: setup 1;
1-5: setup 2 on B2-B6), the GP's evidence, J with its gradient and the predicted trajectory
and costs, for the buckets of its first iterations. The warm-up runs exactly these on
synthetic data of those shapes: one short model fit, a two-iteration policy search and a
prediction per case. A marker file in the cache, named after the jax version, the learner's
source and the cases, says it is done.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

BUCKETS = (64, 128)  # the first six learning iterations, then up to twelve
PENALTIES = (0, 1, 2, 3, 4, 5)  # setup 1, and setup 2 on B2..B6


LEARNER = Path(__file__).resolve().parent.parent / "learner"


def _fingerprint() -> str:
    """The jax version, the learner's source, the default episode and the cases: what the
    cache entries depend on (read without importing jax: the web process does not load it)."""
    from importlib.metadata import version

    from .robot.config import EpisodeSettings

    h = hashlib.sha256(f"{version('jax')} {BUCKETS} {PENALTIES}".encode())
    for path in sorted(LEARNER.glob("*.py")):
        h.update(path.read_bytes())
    h.update(EpisodeSettings().model_dump_json().encode())
    return h.hexdigest()[:16]


def marker(cache: Path) -> Path:
    return Path(cache) / f"warmup-{_fingerprint()}.json"


def quick(config):
    """The learner ``config`` cut to a warm-up's budget: one short model fit and a
    two-iteration policy search trace and compile every function a full one calls."""
    return replace(config, gp_maxiter=3, policy_maxiter=2, restarts=0, stall_restarts=0)


def rehearse(learner, task, settings, points: int, seed: int = 0) -> None:
    """One learning iteration's calls (fit, search, predict) on ``points`` synthetic
    transitions near ``learner``'s start, for a fresh ``learner`` of a session's structure:
    its functions are compiled, or loaded from jax's cache, and traced in this process. The
    learner's data and policy are thrown away with it."""
    rng = np.random.default_rng(seed)
    x0, T = learner.m0, learner.config.horizon
    for _ in range(-(-points // T)):
        u = task.start_pulses(settings) + 0.05 * rng.standard_normal((T, 4))
        x = x0 + np.cumsum(0.005 * rng.standard_normal((T + 1, 3)), 0)
        learner.add_trial(x, u)
    learner.fit_model()
    learner.improve_policy()
    learner.predict()
    learner.predict(observed=True)


def _learner(penalties: int, seed: int = 0):
    """A fresh learner of a default session's structure with ``penalties`` obstacle
    penalties, and its task and rig settings."""
    from .pilco_rig import default_learner_config, make_learner
    from .robot.config import EpisodeSettings, RigSettings
    from .robot.tasks import Task

    episode, settings = EpisodeSettings(), RigSettings()
    task = Task(max(2, penalties + 1), 2 if penalties else 1)
    x0 = np.array([0.0, 0.05, 1.1])
    target = x0 + [0.03, -0.02, 0.05]
    centres = [target - [0, -0.04 * (j + 1), 0] for j in range(penalties)]
    config = quick(default_learner_config(episode, seed))
    learner = make_learner(task, settings, x0, target, centres, seed, episode, config)
    return learner, task, settings


CASES = [(p, b) for b in BUCKETS for p in PENALTIES]  # the first iterations' bucket first


def compile_ahead(cases=CASES, progress: bool = True) -> list[dict]:
    """Fit, search and predict once for every (penalties, bucket); returns their seconds."""
    from tqdm import tqdm

    done = []
    for penalties, bucket in tqdm(cases, desc="warmup", unit="case", disable=not progress):
        t0 = time.perf_counter()
        rehearse(*_learner(penalties), bucket - 4)  # in the bucket, not at its edge
        done.append({"penalties": penalties, "bucket": bucket, "seconds": time.perf_counter() - t0})
    return done


def main(cache: Path, cases=CASES) -> Path | None:
    """Compile every case into ``cache`` and write the marker; None where another warm-up
    holds the cache's lock (several services started at once)."""
    import fcntl

    cache.mkdir(parents=True, exist_ok=True)
    lock = open(cache / "warmup.lock", "w")  # noqa: SIM115 - held until the process ends
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return None
    path = marker(cache)
    if path.exists():
        return path
    from learner import enable_compilation_cache

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    enable_compilation_cache(cache)
    done = compile_ahead(cases)
    path.write_text(json.dumps({"cases": done}, indent=1))
    return path


def start_in_background(cache: Path) -> subprocess.Popen | None:
    """``pilco-lab warmup`` in a low-priority process that ends with the service, unless the
    cache holds it already."""
    from .experiments.executor import _die_with_parent

    if marker(cache).exists():
        return None

    def child_setup() -> None:
        os.nice(10)  # below the workers: a trial's control loop comes first
        _die_with_parent()  # it ends with the service; what it compiled stays in the cache

    log = open(Path(cache) / "warmup.log", "w")  # noqa: SIM115 - the child owns it
    return subprocess.Popen(
        [sys.executable, "-m", "server.cli", "warmup", "--cache", str(cache)],
        stdout=log,
        stderr=subprocess.STDOUT,
        preexec_fn=child_setup,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
    )
