"""A kinematic stand-in for the low-cost arm, for tests, demos and benchmarks of the learner.

Not the simulator (that is server/robot, with MuJoCo, the camera and the tracker): four servo
pulse widths (0.75-2.25 ms, 1.5 ms centre, about 100 degrees per ms) drive an AL5D-like chain
(68 mm base, 146 mm upper arm, 187 mm forearm, 90 mm wrist to block centre); within a 0.5 s
step the servos reach the command up to gear slop, and the observed block centre carries
tracking noise. State x: the block centre (m); control u: the four pulse widths (ms).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .arrays import ArrayLike
from .cost import Cost, block_widths, start_covariance
from .loop import Learner, LearnerConfig
from .policies import LinearPolicy

#: ``policy(state, t) -> pulse widths``
ToyPolicy = Callable[[np.ndarray, int], ArrayLike]

U_MIN, U_MAX = 0.75, 2.25


@dataclass(frozen=True)
class ToyArm:
    base: float = 0.068
    upper: float = 0.146
    fore: float = 0.187
    wrist: float = 0.090
    deg_per_ms: float = 100.0
    joint_noise_deg: float = 0.5  # gear slop per command
    obs_noise: float = 0.007  # tracking noise std per axis (m): about 1 cm in all

    def forward(self, u: ArrayLike) -> np.ndarray:
        """Block centre (..., 3) for pulse widths u (..., 4): all 1.5 ms is upper arm up,
        forearm level, wrist down."""
        q = np.deg2rad((np.asarray(u, float) - 1.5) * self.deg_per_ms)
        a1 = q[..., 1]
        a2 = a1 + q[..., 2] + np.pi / 2
        a3 = a2 + q[..., 3] + np.pi / 2
        r = self.upper * np.sin(a1) + self.fore * np.sin(a2) + self.wrist * np.sin(a3)
        z = self.base + self.upper * np.cos(a1) + self.fore * np.cos(a2) + self.wrist * np.cos(a3)
        return np.stack([r * np.cos(q[..., 0]), r * np.sin(q[..., 0]), z], -1)

    def step(self, u: ArrayLike, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Apply u for one step: (true block centre, observed block centre)."""
        slop = rng.normal(0.0, self.joint_noise_deg / self.deg_per_ms, 4)
        true = self.forward(np.clip(np.asarray(u, float), U_MIN, U_MAX) + slop)
        return true, true + rng.normal(0.0, self.obs_noise, 3)

    def rollout(
        self, policy: ToyPolicy, u_start: ArrayLike, horizon: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One trial from the start pose: observed states (T+1, 3), controls (T, 4), true
        states (T+1, 3). ``policy`` maps a state to pulse widths."""
        true, obs = self.step(np.asarray(u_start, float), rng)
        states, trues, controls = [obs], [true], []
        for t in range(horizon):
            u = np.clip(np.asarray(policy(states[-1], t), float), U_MIN, U_MAX)
            true, obs = self.step(u, rng)
            controls.append(u)
            states.append(obs)
            trues.append(true)
        return np.array(states), np.array(controls), np.array(trues)


def random_walk_policy(
    u_start: ArrayLike, rng: np.random.Generator, step_ms: float = 0.08
) -> ToyPolicy:
    """The random first trial: a gentle random walk of the pulse widths from the start pose."""
    u = np.array(u_start, float)

    def policy(_x: np.ndarray, _t: int) -> np.ndarray:
        nonlocal u
        u = np.clip(u + rng.normal(0.0, step_ms, len(u)), U_MIN, U_MAX)
        return u

    return policy


@dataclass
class ToySession:
    """Result of ``learn_toy``: per trial the true final distance to the target (m)."""

    learner: Learner
    final_distances: list[float]
    predicted_final: list[np.ndarray]  # predicted mean of x_T before each policy trial


def learn_toy(
    trials: int = 10,
    seed: int = 0,
    u_start: tuple[float, ...] = (1.5, 1.5, 1.5, 1.5),
    u_target: tuple[float, ...] = (1.8, 1.7, 1.3, 1.5),
    edge: float = 0.04,
    config: LearnerConfig | None = None,
    on_trial: Callable[[int, float], object] | None = None,
) -> ToySession:
    """Algorithm 1 on the toy arm: one random trial, then learning iterations up to ``trials``
    trials in all. ``on_trial(index, distance)`` is called after each trial."""
    rng = np.random.default_rng(seed)
    arm = ToyArm()
    config = config or LearnerConfig(noise_floor=0.003, seed=seed)
    target = arm.forward(np.asarray(u_target)) + rng.normal(0, arm.obs_noise, 3)  # measured
    true_target = arm.forward(np.asarray(u_target))
    m0 = arm.step(np.asarray(u_start), rng)[1]  # one noisy measurement at the start pose
    policy = LinearPolicy.zeros(3, 4, U_MIN * np.ones(4), U_MAX * np.ones(4))
    learner = Learner(policy, Cost(target, block_widths(edge)), m0, start_covariance(edge), config)
    session = ToySession(learner, [], [])

    def record(states: np.ndarray, controls: np.ndarray, trues: np.ndarray) -> None:
        learner.add_trial(states, controls)
        d = float(np.linalg.norm(trues[-1] - true_target))
        session.final_distances.append(d)
        if on_trial is not None:
            on_trial(len(learner.trials) - 1, d)

    record(*arm.rollout(random_walk_policy(u_start, rng), u_start, config.horizon, rng))
    for _ in range(trials - 1):
        learner.fit_model()
        learner.improve_policy()
        session.predicted_final.append(learner.predict()[0][-1])
        record(*arm.rollout(lambda x, t: learner.policy(x), u_start, config.horizon, rng))
    return session
