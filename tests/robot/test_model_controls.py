"""The driver cuts a command to ``max_step`` from the last one: what the model learns from.

From setup 1's shared start, B2's target pulses are 0.96 ms away on the elbow, so a policy
that asks for them is cut for three steps. The policy search predicts with the policy's
outputs; a model that learned from the commands as sent has never seen those outputs."""

import numpy as np
import pytest

from server.headless import next_trial, start_run
from server.pilco_rig import holding_policy, trial
from server.robot import kinematics
from server.robot.config import EpisodeSettings
from server.robot.episode import run_trial
from server.robot.tasks import Task


def test_a_command_the_driver_cuts_is_recorded_as_sent_and_as_wanted(seeded):
    sim, tracker, start = seeded
    far = start + np.array([0.0, 0.0, 0.7, -0.5])
    rec = run_trial(
        sim.arm, sim.camera, sim.clock, tracker, start, EpisodeSettings(), lambda x: far
    )
    step = sim.arm.limits.max_step
    np.testing.assert_allclose(rec.wanted, np.tile(far, (len(rec.wanted), 1)))
    np.testing.assert_allclose(rec.controls[0], start + np.array([0, 0, step, -step]))
    np.testing.assert_allclose(rec.controls[-1], far)
    assert rec.clamped == 2  # 0.7 ms on the elbow: cut twice, there at the third
    assert rec.model_controls("wanted") is rec.wanted
    assert rec.model_controls("sent") is rec.controls


def _prediction_error(which: str) -> float:
    """The model's predicted mean against the tracked states of a new trial of a policy that
    asks for B2's target pulses from setup 1's start, after two trials of it (cm, mean)."""
    episode = EpisodeSettings(model_controls=which)
    run = start_run(Task(2, 1), 0, episode=episode)
    try:
        s = run.robot.settings
        goal = kinematics.degrees_to_pulses(
            kinematics.inverse(run.task.target_position(s), s.arm), s.servo
        )
        policy = holding_policy(goal, 3, s.limits.u_min, s.limits.u_max)
        next_trial(run)  # the random trial
        for _ in range(2):
            rec = trial(run.robot, run.tracker, run.task, episode, policy, rng=run.rng)
            assert rec.clamped >= 3
            run.learner.add_trial(rec.states, rec.model_controls(which))
        run.learner.policy = policy
        run.learner.fit_model()
        means, _, _ = run.learner.predict()
        rec = trial(run.robot, run.tracker, run.task, episode, policy, rng=run.rng)
    finally:
        run.robot.__exit__(None, None, None)
    ok = np.all(np.isfinite(rec.states[1:]), 1)
    return 100 * float(np.mean(np.linalg.norm(means[ok] - rec.states[1:][ok], axis=1)))


@pytest.mark.slow
def test_the_model_learns_the_drivers_step_limit_from_the_policys_outputs():
    """Learned from the policy's outputs, the model predicts a policy whose commands the driver
    cuts to within the noise; learned from the commands as sent, it has to extrapolate to
    outputs it never saw, and misses by centimetres, unless the prediction cuts them as the
    driver does ("cut"). Measured: 3.18 (sent), 0.48 (wanted), 0.49 cm (cut)."""
    sent, wanted = _prediction_error("sent"), _prediction_error("wanted")
    cut = _prediction_error("cut")
    assert wanted < 1.0, wanted
    assert cut < 1.0, cut
    assert sent > 2 * max(wanted, cut), (sent, wanted, cut)


def test_a_session_stored_before_keeps_learning_from_the_commands_as_sent():
    """A stored episode without ``model_controls`` (made before it existed) resumes with the
    model it had; one made now learns from the commands as sent and predicts the cut."""
    now = EpisodeSettings().model_dump()
    before = {k: v for k, v in now.items() if k != "model_controls"}
    assert EpisodeSettings.from_snapshot(before).model_controls == "sent"
    assert EpisodeSettings.from_snapshot(now).model_controls == "cut"
    assert EpisodeSettings.from_snapshot({**now, "model_controls": "wanted"}).model_controls == (
        "wanted"
    )
