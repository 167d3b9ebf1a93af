"""pilco-lab's learner: PILCO (Deisenroth & Rasmussen 2011) as applied to the low-cost arm
(Deisenroth, Rasmussen & Fox, RSS 2011). Pure numerics (numpy, scipy, jax in float64): no I/O
beyond ``Learner.save``/``load``, no web, no robot. The math and its conventions: docs/learner.md.
"""

from ._jax import enable_compilation_cache
from .cost import Cost, block_widths, start_covariance
from .gp import GP
from .loop import Learner, LearnerConfig
from .policies import LinearPolicy, Policy, RBFPolicy
from .search import PolicySearchResult, optimize_policy
from .sparse import SparseGP, fit_dynamics
from .trajectory import StepLimit, expected_return, predict_costs, predict_trajectory

__all__ = [
    "GP",
    "SparseGP",
    "LinearPolicy",
    "RBFPolicy",
    "Policy",
    "Cost",
    "block_widths",
    "start_covariance",
    "predict_trajectory",
    "predict_costs",
    "expected_return",
    "StepLimit",
    "optimize_policy",
    "PolicySearchResult",
    "fit_dynamics",
    "Learner",
    "LearnerConfig",
    "enable_compilation_cache",
]
