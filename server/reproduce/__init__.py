"""``pilco-lab reproduce``: the paper's experiments on the simulated arm (Tables I-III, Fig. 5).

Runs (each one process on the local pool or one Ray task with ``--ray``, stored as JSON by the
command's process the moment it comes back, so an interrupted reproduction resumes;
``server/experiments/executor.py``):

- independent (block, seed), setup 1: the seed's shared random trial, then ``iterations``
  learning iterations; after each, ``test_runs`` test runs of the current policy;
- sequential (seed): each block learns until the test runs after an iteration meet the
  criterion (``Plan.meets``; at most ``iterations``), B2 from the shared random trial, each
  next block from the previous block's data, model and policy (``Learner.transfer``);
- collision (block, seed, with/without obstacles), setup 2: the shared random trial, then
  ``collision_trials`` training trials, planning with or without the tower's Gaussian penalties;
  test runs of the final policy.

The shared random trial of a seed is the random trial at B2's start pose of the setup, the same
data for every block. Table I is measured: the trials each block needed until its tests first
met the criterion, independently (from the independent runs) and sequentially. Interaction
time counts 5 s per trial, as the paper does.
"""

from .plan import EXPERIMENTS, Plan, run_name
from .report import aggregate, main, write_report
from .runs import execute, run_one

__all__ = [
    "EXPERIMENTS",
    "Plan",
    "aggregate",
    "execute",
    "main",
    "run_name",
    "run_one",
    "write_report",
]
