"""The rig's first policy (``pilco_rig.initial_policy``) holds the start pose in either form
(``episode.policy``), and the RBF one learns: a policy search on it lowers the predicted J."""

from dataclasses import replace

import numpy as np
import pytest

from learner import LinearPolicy, RBFPolicy
from server.pilco_rig import default_learner_config, initial_policy, make_learner
from server.robot.config import EpisodeSettings, RigSettings
from server.robot.tasks import Task

SETTINGS = RigSettings()
TASK = Task(5, 2)
X0 = np.array([0.0, 0.05, 1.1])  # camera frame (m), as tracked
TARGET = X0 + [0.04, -0.12, 0.05]


def test_the_linear_policy_holds_the_start_pulses_everywhere():
    policy = initial_policy(TASK, SETTINGS, EpisodeSettings(), X0, TARGET, 0)
    assert isinstance(policy, LinearPolicy)
    for x in (X0, TARGET, X0 + 1.0):
        np.testing.assert_allclose(policy(x), TASK.start_pulses(SETTINGS), atol=1e-6)


@pytest.mark.parametrize("form", ["linear", "rbf"])
def test_a_level_wrist_holds_the_start_and_commands_no_tilt_anywhere(form):
    """``episode.wrist = "level"``: three outputs; the wrist's pulse follows so that the hand's
    pitch (``kinematics.tilt_map``) is zero for every output the policy can give, and the
    level start pose is held."""
    from server.robot import kinematics

    episode = EpisodeSettings(wrist="level", policy=form)
    policy = initial_policy(TASK, SETTINGS, episode, X0, TARGET, 0)
    assert (policy.free_dim, policy.control_dim) == (3, 4)
    held = 1e-6 if form == "linear" else 0.03  # the RBF's interpolation, as below
    np.testing.assert_allclose(policy(X0), TASK.start_pulses(SETTINGS), atol=held)
    p, q = kinematics.tilt_map(SETTINGS.servo)
    rng = np.random.default_rng(0)
    others = policy.perturbed(rng, 1.0)
    for x in (X0, TARGET, X0 + rng.standard_normal(3)):
        assert abs(p @ others(x) + q) < 1e-9


def test_the_upright_initial_pose_holds_setup_ones_start_above_the_tower():
    """``episode.initial_pose = "upright"``: setup 2's first policy holds setup 1's start (B6's,
    above the whole tower), not its own start beside the tower."""
    episode = EpisodeSettings(initial_pose="upright")
    policy = initial_policy(TASK, SETTINGS, episode, X0, TARGET, 0)
    up = Task(TASK.block, 1).start_pulses(SETTINGS)
    assert not np.allclose(up, TASK.start_pulses(SETTINGS), atol=0.1)
    for x in (X0, TARGET):
        np.testing.assert_allclose(policy(x), up, atol=1e-6)


def test_the_rbf_policy_holds_the_start_pulses_from_the_start_to_the_target():
    """Within 0.02 ms (about 2 degrees of a servo) at x_0, the target and between them; its
    centres are the seed's draws."""
    episode = EpisodeSettings(policy="rbf", rbf_basis=12)
    policy = initial_policy(TASK, SETTINGS, episode, X0, TARGET, 0)
    assert isinstance(policy, RBFPolicy) and policy.params["centres"].shape == (12, 3)
    way = X0 + np.linspace(0, 1, 5)[:, None] * (TARGET - X0)
    np.testing.assert_allclose(policy(way), np.tile(TASK.start_pulses(SETTINGS), (5, 1)), atol=0.02)
    np.testing.assert_allclose(policy.u_min, [SETTINGS.limits.u_min] * 4)
    again = initial_policy(TASK, SETTINGS, episode, X0, TARGET, 0)
    other = initial_policy(TASK, SETTINGS, episode, X0, TARGET, 1)
    np.testing.assert_array_equal(again.params["centres"], policy.params["centres"])
    assert not np.allclose(other.params["centres"], policy.params["centres"])


@pytest.mark.slow
def test_a_search_on_the_rbf_policy_lowers_the_predicted_cost():
    """One trial of a random walk towards the target; the model fitted, the search from the
    holding RBF policy ends with a lower J than it started with, and the policy stays RBF."""
    episode = EpisodeSettings(policy="rbf", rbf_basis=8)
    config = replace(default_learner_config(episode, 3), policy_maxiter=20, stall_restarts=0)
    learner = make_learner(TASK, SETTINGS, X0, TARGET, [TARGET - [0, -0.04, 0]], 3, episode, config)
    rng = np.random.default_rng(3)
    u = TASK.start_pulses(SETTINGS) + 0.1 * rng.standard_normal((10, 4)).cumsum(0)
    x = X0 + np.linspace(0, 1, 11)[:, None] * (TARGET - X0) + 0.005 * rng.standard_normal((11, 3))
    learner.add_trial(x, u)
    learner.fit_model()
    result = learner.improve_policy()
    assert isinstance(learner.policy, RBFPolicy)
    assert result.J < result.initial_J - 0.05, (result.initial_J, result.J)


def test_the_rigs_learner_explores_only_when_asked():
    """``episode.exploration`` reaches the learner's cost (and its saved form); the default, and
    a session stored before the setting, keep the paper's objective (no spread term)."""
    from learner import Cost

    plain = make_learner(TASK, SETTINGS, X0, TARGET, [], 0, EpisodeSettings())
    assert plain.cost.exploration == 0.0 and plain.cost.arrays.exploration.shape == (0,)
    stored = {k: v for k, v in EpisodeSettings().model_dump().items() if k != "exploration"}
    assert EpisodeSettings.from_snapshot(stored).exploration == 0.0
    eager = make_learner(TASK, SETTINGS, X0, TARGET, [], 0, EpisodeSettings(exploration=-0.5))
    assert (
        eager.cost.exploration == -0.5 and Cost.from_dict(eager.cost.to_dict()).exploration == -0.5
    )
    with pytest.raises(ValueError):  # optimism only: a positive b would avoid the unknown
        EpisodeSettings(exploration=0.2)
