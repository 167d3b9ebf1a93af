"""The learning loop of the paper's Algorithm 1 as one object.

``Learner`` keeps the trials (observed states x_0..x_T and the controls u_0..u_{T-1}: the
policy's outputs, so that whatever the arm's driver does with them is part of the dynamics the
model learns, or the commands as the driver sent them; the caller chooses),
fits the GP dynamics model on all non-excluded trials (inputs (x_{t-1}, u_{t-1}), targets
x_t - x_{t-1}), improves the policy against the model, and predicts the trajectory. ``transfer``
starts a related task from this learner's data, model and policy (the paper's sequential
controllers). ``save``/``load`` keep the whole state in one ``.npz`` file.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from .arrays import ArrayLike
from .cost import Cost
from .gp import GP, Mean
from .policies import Policy, policy_from_dict
from .search import PolicySearchResult, Progress, optimize_policy, saturated, stalled
from .sparse import SparseGP, fit_dynamics
from .trajectory import StepLimit, predict_costs, predict_trajectory

FORMAT_VERSION = 1
#: the stored prior mean's arrays, in ``gp.Mean``'s order (a linear one has the first two)
_PRIOR_KEYS = ("prior_W", "prior_w", "prior_B", "prior_Omega", "prior_phi")


@dataclass(frozen=True)
class LearnerConfig:
    """Settings of the learning loop (snapshotted with every saved learner)."""

    horizon: int = 10  # T: prediction and episode length in steps (the arm: 5 s at 2 Hz)
    policy_maxiter: int = 150  # L-BFGS-B iterations per policy search run
    restarts: int = 0  # extra policy-search runs from perturbed starts (best J kept)
    # std of the perturbation of every policy parameter, for the restarts and the rescue;
    # 1.5 (0.5 before) freed 3 of 4 setup-2 runs held beside the tower, docs/experiments.md
    restart_scale: float = 1.5
    gp_maxiter: int = 300  # L-BFGS-B iterations of evidence maximisation
    noise_floor: float | None = None  # lower bound on the GP noise std (target units)
    sparse_threshold: int = 400  # FITC from this many training points on (the paper: 400)
    n_inducing: int = 200  # FITC pseudo-inputs
    bucket: int = 64  # pad training sets to multiples of this (one compile per bucket)
    seed: int = 0  # restarts and pseudo-input initialisation
    # searches from the initial policy (and perturbations of it) when the search from the
    # current policy stalls (search.stalled); the lowest predicted J wins; 0: no rescue.
    # 4 rescued every stalled run of docs/experiments.md's stall sweep and changed no other.
    stall_restarts: int = 4
    # a search also counts as stalled when its policy holds an output beyond this fraction of
    # its half range at the predicted mean of x_{T-1} (search.saturated): a servo kept at its
    # limit, where the squashing's gradient vanishes; None: only searches that end early.
    saturation_stall: float | None = 0.95
    # with penalties along the moves (Cost.path): also search on the cost at the states only
    # from the current policy, then on the whole cost from where that ended (a continuation:
    # the states' cost lets a move jump over an obstacle that the path's cost walls off); the
    # lower J of the whole cost wins. No effect without path penalties.
    path_continuation: bool = False

    def __post_init__(self) -> None:
        at_least = {
            "horizon": 1,
            "policy_maxiter": 1,
            "restarts": 0,
            "gp_maxiter": 1,
            "sparse_threshold": 1,
            "n_inducing": 1,
            "bucket": 0,
            "stall_restarts": 0,
        }
        for name, low in at_least.items():
            if getattr(self, name) < low:
                raise ValueError(f"{name} must be >= {low}, got {getattr(self, name)}")
        if self.restart_scale < 0:
            raise ValueError(f"restart_scale must be >= 0, got {self.restart_scale}")
        if self.saturation_stall is not None and not 0 < self.saturation_stall <= 1:
            raise ValueError(
                f"saturation_stall must be in (0, 1] (or None), got {self.saturation_stall}"
            )
        if self.noise_floor is not None and not self.noise_floor > 0:
            raise ValueError(f"noise_floor must be > 0 (or None), got {self.noise_floor}")


@dataclass
class Trial:
    states: np.ndarray  # (T+1, D): x_0 .. x_T
    controls: np.ndarray  # (T, U): u_0 .. u_{T-1}
    excluded: bool = False


class Learner:
    """PILCO's Algorithm 1: add trials, fit the model, improve the policy, predict."""

    def __init__(
        self,
        policy: Policy,
        cost: Cost,
        m0: ArrayLike,
        S0: ArrayLike,
        config: LearnerConfig | None = None,
        cut: StepLimit | None = None,
        prior: Mean | None = None,
    ):
        self.policy = policy
        # the dynamics model's fixed prior mean of x_t - x_{t-1} at (x, u) (gp.Mean: linear,
        # or linear plus sinusoids); None: zero, as the paper
        self.prior = prior
        # the driver's cut of the commands, predicted (trajectory.StepLimit); None: the
        # controls the model learns from are taken as what the arm executes
        self.cut = cut
        self.initial_policy = policy  # where a stalled search starts again
        self.cost = cost
        self.m0 = np.asarray(m0, float).reshape(-1)
        D = len(self.m0)
        self.S0 = np.asarray(S0, float).reshape(D, D)
        self.config = config or LearnerConfig()
        self.trials: list[Trial] = []
        self.model: GP | None = None
        self.last_search: PolicySearchResult | None = None

    @property
    def state_dim(self) -> int:
        return len(self.m0)

    # -- data --------------------------------------------------------------------------------
    def add_trial(self, states: ArrayLike, controls: ArrayLike, excluded: bool = False) -> int:
        """Store a trial (x_0..x_T, u_0..u_{T-1}); returns its index. Nothing is renumbered."""
        x = np.asarray(states, float).reshape(-1, self.state_dim)
        u = np.asarray(controls, float).reshape(len(x) - 1, self.policy.control_dim)
        self.trials.append(Trial(x.copy(), u.copy(), excluded))
        return len(self.trials) - 1

    def exclude(self, index: int, excluded: bool = True) -> None:
        """Keep a trial but leave it out of (or put it back into) the training data."""
        self.trials[index].excluded = excluded

    def training_data(self) -> tuple[np.ndarray, np.ndarray]:
        """Inputs (x_{t-1}, u_{t-1}) and targets x_t - x_{t-1} of all included trials; steps
        with a non-finite value (a lost track) are left out."""
        D, U = self.state_dim, self.policy.control_dim
        used = [t for t in self.trials if not t.excluded]
        if not used:
            return np.zeros((0, D + U)), np.zeros((0, D))
        X = np.vstack([np.hstack([t.states[:-1], t.controls]) for t in used])
        Y = np.vstack([np.diff(t.states, axis=0) for t in used])
        ok = np.all(np.isfinite(X), 1) & np.all(np.isfinite(Y), 1)
        return X[ok], Y[ok]

    # -- Algorithm 1 -------------------------------------------------------------------------
    def fit_model(self) -> GP:
        """Line 4: learn the GP dynamics model on all data (warm start from the last model)."""
        X, Y = self.training_data()
        if len(X) < 2:
            raise ValueError("need at least one trial with two steps to fit a model")
        c = self.config
        init = self.model.log_hyp if self.model is not None else None
        self.model = fit_dynamics(
            X,
            Y,
            sparse_threshold=c.sparse_threshold,
            n_inducing=c.n_inducing,
            init=init,
            noise_floor=c.noise_floor,
            maxiter=c.gp_maxiter,
            seed=c.seed,
            bucket=c.bucket,
            mean=self.prior,
        )
        return self.model

    def improve_policy(self, progress: Progress | None = None) -> PolicySearchResult:
        """Lines 5-10: policy search on the current model, from the current policy. If that
        search stalls (``search.stalled``: it ended early; ``search.saturated``: its policy
        holds an output at a limit) and ``stall_restarts`` > 0, searches from the initial
        policy and perturbations of it follow; the lowest predicted J wins. With
        ``path_continuation``, ``_continue`` runs after them."""
        if self.model is None:
            raise RuntimeError("fit the model before improving the policy")
        c = self.config
        result = self._search(self.policy, c.restarts, c.seed + len(self.trials), progress)
        result.stall = stalled(result, c.policy_maxiter) or self._saturated(result)
        if result.stall and c.stall_restarts and not result.stopped:
            offset = len(result.runs)
            again = self._search(
                self.initial_policy,
                c.stall_restarts - 1,
                c.seed + len(self.trials) + 7919,  # other perturbations than the first search's
                None if progress is None else lambda r, i, J: progress(offset + r, i, J),
            )
            if again.J < result.J:
                again.runs = result.runs + again.runs
                again.best_run += offset
                again.initial_J, again.stall, again.rescued = result.initial_J, result.stall, True
                result = again
            else:
                result.runs += again.runs
        with_path = self.cost.path.size and self.cost.obstacles
        if c.path_continuation and with_path and not result.stopped:
            result = self._continue(result, progress)
        self.last_search = result
        self.policy = result.policy
        return result

    def _saturated(self, result: PolicySearchResult) -> str | None:
        """``search.saturated`` for the searched policy at the predicted mean of x_{T-1}."""
        limit = self.config.saturation_stall
        if limit is None or not result.policy.squashed or result.stopped:
            return None
        assert self.model is not None
        c = self.config
        means, _ = predict_trajectory(
            self.model, result.policy, self.m0, self.S0, c.horizon, self.cut
        )
        state = means[-2] if len(means) > 1 else self.m0
        why = saturated(result.policy, state, limit)
        return None if why is None else f"{why}, J = {result.J:.3g}"

    def _continue(
        self, result: PolicySearchResult, progress: Progress | None
    ) -> PolicySearchResult:
        """``path_continuation``: from the current policy, a search on the cost at the states
        only, then one on the whole cost from its end; the lower whole-cost J wins."""
        seed = self.config.seed + len(self.trials)
        offset = len(result.runs)

        def shifted(k: int) -> Progress | None:
            return None if progress is None else lambda r, i, J: progress(offset + k + r, i, J)

        states = self._search(self.policy, 0, seed, shifted(0), self.cost.at_states_only())
        if states.stopped:  # the caller asked to stop: no second search
            result.runs += states.runs
            return result
        whole = self._search(states.policy, 0, seed, shifted(1))
        runs = result.runs + states.runs + whole.runs
        if whole.J < result.J:
            whole.runs, whole.best_run = runs, len(runs) - 1
            whole.initial_J, whole.stall, whole.rescued = result.initial_J, result.stall, False
            whole.continued = True
            return whole
        result.runs = runs
        return result

    def _search(
        self,
        start: Policy,
        restarts: int,
        seed: int,
        progress: Progress | None,
        cost: Cost | None = None,
    ) -> PolicySearchResult:
        assert self.model is not None
        c = self.config
        return optimize_policy(
            self.model,
            start,
            cost or self.cost,
            self.m0,
            self.S0,
            c.horizon,
            maxiter=c.policy_maxiter,
            restarts=restarts,
            restart_scale=c.restart_scale,
            seed=seed,
            progress=progress,
            cut=self.cut,
        )

    def predict(self, observed: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predicted p(x_1..x_T) under the current policy and model: means, covs, E[c(x_t)];
        ``observed``: the costs of the observed states (the model's noise added)."""
        if self.model is None:
            raise RuntimeError("no model yet")
        noise = self.model.noise_std**2 if observed else None
        return predict_costs(
            self.model,
            self.policy,
            self.cost,
            self.m0,
            self.S0,
            self.config.horizon,
            noise,
            self.cut,
        )

    # -- transfer ----------------------------------------------------------------------------
    def transfer(
        self,
        cost: Cost | None = None,
        m0: ArrayLike | None = None,
        S0: ArrayLike | None = None,
        config: LearnerConfig | None = None,
        initial_policy: Policy | None = None,
        cut: StepLimit | None = None,
        prior: Mean | None = None,
    ) -> Learner:
        """A learner for a related task that starts from this one's data, model and policy;
        ``initial_policy``: where its stalled searches start again (default: this learner's
        policy), e.g. the new task's holding policy, as a transferred session has it;
        ``cut`` and ``prior``: the new task's (default: this learner's)."""
        new = Learner(
            self.policy,
            cost or self.cost,
            self.m0 if m0 is None else m0,
            self.S0 if S0 is None else S0,
            config or self.config,
            self.cut if cut is None else cut,
            self.prior if prior is None else prior,
        )
        if initial_policy is not None:
            new.initial_policy = initial_policy
        new.trials = [Trial(t.states.copy(), t.controls.copy(), t.excluded) for t in self.trials]
        new.model = self.model
        return new

    # -- persistence -------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """The whole state (settings, trials, model, policy, cost, p(x0)) in one .npz file."""
        meta = {
            "format": FORMAT_VERSION,
            "config": asdict(self.config),
            "cost": jsonable(self.cost.to_dict()),
            "policy_kind": self.policy.kind,
            "control_dim": self.policy.free_dim,
            "excluded": [t.excluded for t in self.trials],
            "model": None if self.model is None else type(self.model).__name__,
        }
        arrays: dict[str, Any] = {"m0": self.m0, "S0": self.S0}
        if self.cut is not None:
            arrays["cut_start"], arrays["cut_max_step"] = map(np.asarray, self.cut)
        if self.prior is not None:
            arrays.update(zip(_PRIOR_KEYS, self.prior))
        for i, t in enumerate(self.trials):
            arrays[f"trial{i}_states"], arrays[f"trial{i}_controls"] = t.states, t.controls
        pol = self.policy.to_dict()
        for k in ("u_min", "u_max", "map_E", "map_e", *self.policy.param_names):
            if pol[k] is not None:
                arrays[f"policy_{k}"] = pol[k]
        if self.model is not None:
            arrays.update(
                model_X=self.model.X, model_Y=self.model.Y, model_log_hyp=self.model.log_hyp
            )
            if isinstance(self.model, SparseGP):
                arrays["model_inducing"] = self.model.inducing
        with open(path, "wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Learner:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta["format"] != FORMAT_VERSION:
                raise ValueError(f"unsupported learner file format {meta['format']}")
            a = {k: z[k] for k in z.files}
        config = replace(LearnerConfig(), **meta["config"])
        pol = {
            "kind": meta["policy_kind"],
            "control_dim": meta["control_dim"],
            "u_min": a.get("policy_u_min"),
            "u_max": a.get("policy_u_max"),
        }
        pol.update({k[len("policy_") :]: v for k, v in a.items() if k.startswith("policy_")})
        cut = StepLimit.of(a["cut_start"], a["cut_max_step"]) if "cut_start" in a else None
        prior = tuple(a[k] for k in _PRIOR_KEYS if k in a) or None
        learner = cls(
            policy_from_dict(pol),
            Cost.from_dict(meta["cost"]),
            a["m0"],
            a["S0"],
            config,
            cut,
            prior,
        )
        for i, excluded in enumerate(meta["excluded"]):
            learner.add_trial(a[f"trial{i}_states"], a[f"trial{i}_controls"], excluded)
        if meta["model"] == "SparseGP":
            learner.model = SparseGP(
                a["model_X"],
                a["model_Y"],
                a["model_log_hyp"],
                a["model_inducing"],
                bucket=config.bucket,
                mean=prior,
            )
        elif meta["model"] == "GP":
            learner.model = GP(
                a["model_X"], a["model_Y"], a["model_log_hyp"], bucket=config.bucket, mean=prior
            )
        return learner


def jsonable(x: Any) -> Any:
    """Nested dicts, lists and numpy arrays or scalars as plain JSON-ready Python values."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x
