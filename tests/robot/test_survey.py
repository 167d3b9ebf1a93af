"""The camera survey (server/robot/survey.py): the rigid fit against closed forms, the
clearance against the tower's geometry, and whole surveys of the simulated arm against the
simulation's ground truth (its camera's pose, its contacts with the tower)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from server.robot import kinematics, survey
from server.robot.config import EpisodeSettings, RigSettings
from server.robot.sim import SimRobot
from server.robot.tasks import Task
from server.robot.tracker import Tracker

SETTINGS = RigSettings()


def test_the_fit_recovers_a_rigid_transform_exactly():
    rng = np.random.default_rng(0)
    R = Rotation.random(random_state=1).as_matrix()
    c = np.array([1.0, -0.5, 0.6])
    for x in (rng.normal(size=(8, 3)), np.c_[rng.normal(size=(8, 2)), np.zeros(8)]):
        pose = survey.fit_pose(x @ R.T + c, x)  # the second set is coplanar: still determined
        assert np.allclose(pose.rotation, R, atol=1e-10) and np.allclose(pose.centre, c)
        assert np.isclose(np.linalg.det(pose.rotation), 1.0)
        assert survey.CameraPose(R, c).difference(pose)[0] < 1e-5


def test_the_fit_errors_shrink_as_the_points_spread_and_multiply():
    """Monte Carlo: with 1 cm of noise on the arm's points, the rotation's error falls as the
    survey's box widens and as it has more points, roughly as 1 / (width sqrt(n))."""
    rng = np.random.default_rng(2)
    R, c = Rotation.random(random_state=3).as_matrix(), np.array([1.0, -0.5, 0.6])
    truth = survey.CameraPose(R, c)

    def error(width: float, n: int) -> float:
        errs = []
        for _ in range(200):
            x = width * rng.uniform(-0.5, 0.5, (n, 3)) + (0, 0, 1.2)
            p = x @ R.T + c + 0.01 * rng.normal(size=(n, 3))
            errs.append(survey.fit_pose(p, x).difference(truth)[0])
        return float(np.median(errs))

    assert error(0.3, 12) < 0.6 * error(0.15, 12)
    assert error(0.15, 48) < 0.6 * error(0.15, 12)


def _at(p) -> np.ndarray:
    return kinematics.degrees_to_pulses(kinematics.inverse(p, SETTINGS.arm), SETTINGS.servo)


def test_clear_keeps_the_held_block_off_the_tower_and_the_table():
    task = Task(4, 2)
    e, target = SETTINGS.block.edge, task.target_position(SETTINGS)
    assert not survey.clear(_at(target - (0, 0, e)), task, SETTINGS)  # in the top block
    assert not survey.clear(_at(target), task, SETTINGS)  # resting on it
    assert not survey.clear(_at(target + (0.03, 0, 0)), task, SETTINGS)  # beside its top
    assert survey.clear(_at(target + (0, 0, 1.5 * e)), task, SETTINGS)
    assert survey.clear(task.start_pulses(SETTINGS), task, SETTINGS)
    assert not survey.clear(_at((0.2, -0.1, e / 2)), task, SETTINGS)  # on the table


def test_clear_allows_for_the_servos_sag(monkeypatch):
    """A held block 2.5 cm beside B2's tower and 5.4 cm above its top clears it by the
    kinematics, but the simulated arm holds it about 2 cm lower there, and touched the tower
    on the way in (a survey over a wider box than the default)."""
    task = Task(2, 2)
    beside = _at((0.195, 0.03, 0.094))
    assert not survey.clear(beside, task, SETTINGS)
    monkeypatch.setattr(survey, "SAG", 0.0)
    assert survey.clear(beside, task, SETTINGS)


def test_every_command_of_the_route_is_clear_and_within_the_limits():
    lim = SETTINGS.limits
    for block in range(2, 7):
        for setup in (1, 2):
            task = Task(block, setup)
            route = survey.survey_route(task, SETTINGS)
            pulses = np.array([u for u, _ in route])
            assert np.all(pulses >= lim.u_min) and np.all(pulses <= lim.u_max)
            assert np.allclose(pulses[0], pulses[-1])  # from the start pose and back
            assert sum(m for _, m in route) >= survey.MIN_POSES + 2, (block, setup)
            for a, b in zip(pulses[:-1], pulses[1:]):
                s = np.linspace(0, 1, 11)[:, None]
                assert survey.clear(a + s * (b - a), task, SETTINGS), (block, setup)


def _surveyed(task: Task, seed: int):
    episode = EpisodeSettings()
    robot = SimRobot(SETTINGS, task.n_tower, seed).__enter__()
    robot.arm.close_gripper()
    robot.arm.move_to(task.start_pulses(SETTINGS), episode.ramp)
    robot.rebuild_tower()
    robot.clock.sleep_until(robot.clock.now() + episode.observe)
    tracker = Tracker(SETTINGS.block.edge)
    tracker.seed(robot.camera.latest(), *robot.block_pixel())
    t0 = robot.clock.now()
    found = survey.run_survey(
        robot.arm, robot.camera, robot.clock, tracker, task, SETTINGS, episode.ramp, 0.5
    )
    return robot, found, t0


@pytest.mark.parametrize("block,setup", [(2, 2), (6, 2), (4, 1)])
def test_a_survey_of_the_simulated_arm_touches_nothing_and_finds_its_camera(block, setup):
    """The simulation's camera is where the fit puts it to within a few degrees (the servos'
    sag and landing error, 1-2 cm, are the residuals); no link, finger or the held block
    touched the tower, which stands as built."""
    robot, found, t0 = _surveyed(Task(block, setup), seed=0)
    with robot:
        truth = survey.CameraPose(*robot.world.camera_pose())
        assert robot.collisions_since(t0) == 0 and not robot.tower_displaced()
    angle, offset = found.pose.difference(truth)
    rms = float(np.sqrt(np.mean(found.residuals**2)))
    assert angle < 5.0 and offset < 0.12 and rms < 0.025, (angle, offset, rms)
    assert len(found.residuals) >= survey.MIN_POSES + 2 and found.lost <= 1


def test_without_the_clearance_the_same_survey_hits_the_tower(monkeypatch):
    """The clearance is what keeps the survey off the tower: with every pose and move taken
    as clear, B6's survey from setup 2's start (beside and below the tower's top) runs the arm
    into it."""
    monkeypatch.setattr(survey, "clear", lambda *a, **k: True)
    robot, _, t0 = _surveyed(Task(6, 2), seed=0)
    with robot:
        assert robot.collisions_since(t0) > 0 or robot.tower_displaced()


def test_a_headless_run_with_the_survey_sees_the_kinematics_through_the_fitted_pose():
    from server.headless import start_run
    from server.pilco_rig import kinematic_prior

    task = Task(2, 1)
    episode = EpisodeSettings(kinematic_prior=1.0, prior_camera="survey")
    run = start_run(task, 0, episode=episode)
    with run.robot:
        fitted = survey.CameraPose.from_dict(run.survey)
        assert run.survey["poses"] >= survey.MIN_POSES and 0 < run.survey["from_settings_deg"]
        want = kinematic_prior(task, SETTINGS, 1.0, episode.kinematic_prior_form, fitted)
        nominal = kinematic_prior(task, SETTINGS, 1.0, episode.kinematic_prior_form)
        assert all(np.allclose(a, b) for a, b in zip(run.learner.prior, want))
        assert not np.allclose(run.learner.prior[1], nominal[1])


def test_a_block_that_does_not_follow_the_arm_is_refused():
    """A tracker on something that stays put (or a camera that moved during the survey)."""
    rng = np.random.default_rng(4)
    p = rng.uniform(-0.1, 0.1, (10, 3))
    with pytest.raises(ValueError, match="does not follow the arm"):
        survey.fit_survey(p, np.full((10, 3), 1.2) + 0.002 * rng.normal(size=(10, 3)))
    with pytest.raises(ValueError, match="a fit needs"):
        survey.fit_survey(p[:5], p[:5])
    assert survey.fit_survey(p, p).residuals.max() < 1e-12
