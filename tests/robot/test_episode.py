"""One trial on the simulated arm: shapes, limits, honest times, stop within a period."""

import threading

import numpy as np
import pytest

from server.robot.config import EpisodeSettings
from server.robot.episode import run_trial
from server.robot.tasks import SHARED_FROM, START_OFFSETS, Task


def test_random_trial(seeded):
    sim, tracker, start = seeded
    ep = EpisodeSettings()
    rec = run_trial(
        sim.arm,
        sim.camera,
        sim.clock,
        tracker,
        start,
        ep,
        None,
        rng=np.random.default_rng(0),
        truth=sim,
    )
    T = ep.horizon
    assert rec.kind == "random" and rec.complete
    assert rec.states.shape == (T + 1, 3) and rec.controls.shape == (T, 4)
    lim = sim.arm.limits
    assert np.all(rec.controls >= lim.u_min) and np.all(rec.controls <= lim.u_max)
    steps = np.abs(np.diff(np.vstack([start, rec.controls]), axis=0))
    assert steps.max() <= lim.max_step + 1e-12 and steps.max() > 0.01  # random, and moving
    # honest times: commands every control period; each state from a frame taken before the
    # command that acts on it
    assert np.allclose(np.diff(rec.control_times), 1 / ep.rate, atol=0.011)
    assert np.all(rec.state_times[:-1] <= rec.control_times)
    assert np.all(np.diff(rec.state_times) > 0)
    assert not sim.world.held  # the gripper opened at T
    assert rec.deposit is not None and rec.collisions is not None
    assert rec.true_states.shape == rec.states.shape


def test_policy_acts_on_the_tracked_state(seeded):
    sim, tracker, start = seeded
    seen = []

    def policy(x):
        seen.append(np.array(x))
        return start + 0.05

    rec = run_trial(
        sim.arm, sim.camera, sim.clock, tracker, start, EpisodeSettings(), policy, truth=sim
    )
    assert rec.kind == "policy"
    ok = np.all(np.isfinite(rec.states[:-1]), 1)
    np.testing.assert_allclose(np.array(seen), rec.states[:-1][ok])
    np.testing.assert_allclose(rec.controls[-1], start + 0.05)


def test_stop_ends_the_trial_within_one_control_period(seeded):
    sim, tracker, start = seeded
    stop = threading.Event()
    calls = []

    def policy(x):
        calls.append(sim.clock.now())
        if len(calls) == 4:
            stop.set()  # as if the operator pressed stop now
        return start

    ep = EpisodeSettings()
    rec = run_trial(
        sim.arm, sim.camera, sim.clock, tracker, start, ep, policy, stop=stop, truth=sim
    )
    assert not rec.complete and len(rec.controls) == 4 and len(rec.states) == 5
    assert rec.end_time - calls[-1] <= 1 / ep.rate + 1e-9
    assert sim.world.held  # the arm holds the block where it is; nothing is dropped
    held = sim.world.block_centre()
    sim.clock.sleep_until(sim.clock.now() + 1.0)
    assert np.linalg.norm(sim.world.block_centre() - held) < 0.02


def test_the_random_walk_goes_on_while_the_block_is_hidden():
    """A random trial needs no state: when the arm hides the block (here at step 2, seen from
    the camera behind the hand, from B2's own setup-1 start) the walk goes on, and the block
    comes back into view."""
    from server.headless import start_run
    from server.pilco_rig import trial
    from server.robot.config import RigSettings, ServoModel

    servo = ServoModel(jerk=0.6, repeatable=1.5)  # the defaults
    settings = RigSettings(servo=servo, shared_start=())
    run = start_run(Task(2, 1), 0, settings=settings)
    try:
        rec = trial(run.robot, run.tracker, run.task, run.episode, None, rng=run.rng)
    finally:
        run.robot.__exit__(None, None, None)
    hidden = [k for k in range(len(rec.states)) if not np.all(np.isfinite(rec.states[k]))]
    assert hidden and len(hidden) <= 3  # a random walk that stopped there stays hidden
    moves = np.linalg.norm(np.diff(rec.controls[hidden[0] :], axis=0), axis=1)
    assert np.all(moves > 0)  # every command after the block was lost is a new one


class _HidingTracker:
    """The real tracker, but the block counts as hidden (as behind the hand) at some steps."""

    def __init__(self, tracker, hidden):
        self.tracker, self.hidden, self.step = tracker, set(hidden), 0

    def forget(self):
        self.step = 0
        self.tracker.forget()

    def track(self, frame):
        from server.robot.tracker import Observation

        obs = self.tracker.track(frame)
        self.step += 1
        if self.step - 1 in self.hidden:
            return Observation(False, None, None, 0, frame.timestamp, "hidden (test)")
        return obs


@pytest.mark.parametrize("when_lost", ["hold", "model"])
def test_a_policy_trial_acts_on_the_models_estimate_while_the_block_is_hidden(seeded, when_lost):
    """Where the block is lost, ``when_lost = "model"`` has the policy act on the estimate
    one step on from the last state acted on (dead reckoning; here the arm's exact kinematics
    as the model), so the commands go on and the estimate follows the block, nearer the
    simulation's truth than the last tracked state; ``"hold"`` holds the last command. The
    policy walks the pulses 0.04 ms a step whatever the state, and records what it got."""
    from learner.gp import prior_mean
    from server.pilco_rig import kinematic_prior, trial

    sim, tracker, start = seeded
    task = Task(2, 1)
    prior = kinematic_prior(task, sim.settings, 1.0, "exact")

    class Kinematics:  # a dynamics model whose mean step is the exact kinematics
        def predict(self, z):
            return prior_mean(prior, z), np.zeros((len(z), 3))

    seen, step = [], np.array([0.04, 0.04, 0.04, -0.04])

    def policy(x):
        seen.append(np.array(x))
        return start + step * len(seen)

    ep = EpisodeSettings(when_lost=when_lost)
    hiding = _HidingTracker(tracker, hidden=(3, 4, 5))
    rec = trial(sim, hiding, task, ep, policy, model=Kinematics())
    assert [k for k in range(len(rec.states)) if np.isnan(rec.states[k]).any()] == [3, 4, 5]
    if when_lost == "hold":
        assert len(seen) == ep.horizon - 3
        np.testing.assert_allclose(rec.controls[3:6], [start + 3 * step] * 3)
        return
    assert len(seen) == ep.horizon
    np.testing.assert_allclose(rec.controls, start + step * np.arange(1, 11)[:, None])
    for k in (3, 4, 5):  # acted on the estimate, near where the block truly was (0.5-2.7
        # cm: the servos' sag and landing error), the last tracked state 5-10 cm behind it
        off = np.linalg.norm(seen[k] - rec.true_states[k])
        stale = np.linalg.norm(rec.states[2] - rec.true_states[k])
        assert off < 0.03 and off < stale / 2


def test_a_session_stored_before_the_aim_coordinate_resumes_with_the_cost_it_had():
    """The worker reads a stored session's episode with ``EpisodeSettings.from_snapshot``: a
    snapshot without the aim settings (stored before they existed) keeps the cost of the
    block's position and tilt alone; a snapshot made now keeps the aim coordinate."""
    from server.pilco_rig import control_coordinates
    from server.robot.config import RigSettings

    now = EpisodeSettings().model_dump()
    before = {k: v for k, v in now.items() if k not in ("aim_scale", "aim_clearance")}
    task, rig = Task(3, 1), RigSettings()
    old = EpisodeSettings.from_snapshot(before)
    assert old.aim_scale == 0.0 and control_coordinates(task, rig, old)[0].shape == (1, 4)
    new = EpisodeSettings.from_snapshot(now)
    assert new == EpisodeSettings() and control_coordinates(task, rig, new)[0].shape == (2, 4)


def test_a_session_stored_before_the_shared_start_resumes_from_its_own_start():
    """``RigSettings.from_snapshot`` (the worker, the 3-D view, the limits route, the import):
    a rig stored before ``shared_start`` existed starts each block at its own offset, as it
    did, and one stored before ``start_clearance`` its lowest start as low as it was; a rig
    stored now starts every block of a setup at one pose."""
    from server.robot.config import RigSettings

    now = RigSettings().model_dump(mode="json")
    before = {k: v for k, v in now.items() if k not in ("shared_start", "start_clearance")}
    old, new = RigSettings.from_snapshot(before), RigSettings.from_snapshot(now)
    assert new == RigSettings() and old.shared_start == ()
    assert Task(2, 2).start_position(old)[2] == pytest.approx(old.block.edge / 2 + 0.012)
    old = old.model_copy(update={"start_clearance": new.start_clearance})
    for setup in (1, 2):
        task = Task(4, setup)
        own = task.target_position(old) + np.array(START_OFFSETS[setup])
        assert np.allclose(task.start_position(old), own)
        assert np.allclose(
            task.start_position(new), Task(SHARED_FROM[setup], setup).start_position(old)
        )


def test_a_snapshot_with_a_removed_setting_reads_as_today_only_where_today_runs_its_value():
    """``EpisodeSettings.REMOVED``: a session (or report folder) stored while ``path_combine``
    existed, with the mean that today's cost computes, reads as today's settings; one that ran
    the removed soft maximum cannot be resumed, and its views still read it."""
    from server.robot.config import RemovedSetting

    now = EpisodeSettings().model_dump(mode="json")
    assert EpisodeSettings.from_snapshot({**now, "path_combine": "mean"}) == EpisodeSettings()
    peak = {**now, "path_combine": "peak", "tower_penalty": "solid"}
    with pytest.raises(RemovedSetting, match="path_combine='peak'"):
        EpisodeSettings.from_snapshot(peak)
    assert EpisodeSettings.from_snapshot(peak, strict=False).tower_penalty == "solid"
