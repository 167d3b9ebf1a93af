"""The table plane and the tower found in the simulated depth image, against the simulator's
ground truth (its camera pose and its blocks' positions), with the arm in view."""

import numpy as np
import pytest

from server.robot.config import RigSettings
from server.robot.scene import detect_tower, table_plane
from server.robot.sim import SimRobot
from server.robot.tasks import Task

SETTINGS = RigSettings()


def _at_start(robot: SimRobot, task: Task):
    robot.arm.close_gripper()
    robot.arm.move_to(task.start_pulses(SETTINGS), 1.5)
    robot.rebuild_tower()
    robot.clock.sleep_until(robot.clock.now() + 0.4)
    return robot.camera.latest()


def _true_centres(robot: SimRobot, n: int) -> np.ndarray:
    w = robot.world
    return np.array(
        [robot.to_camera(w.data.xpos[w.model.body(f"tower{j + 1}").id]) for j in range(n)]
    )


@pytest.mark.parametrize("setup", [1, 2])
@pytest.mark.parametrize("block", [2, 3, 4, 5, 6])
def test_each_tower_block_is_found_within_a_centimetre(block, setup):
    task = Task(block, setup)
    with SimRobot(SETTINGS, task.n_tower, seed=0) as robot:
        frame = _at_start(robot, task)
        plane = table_plane(frame)
        up = robot.to_camera([0, 0, 1]) - robot.to_camera([0, 0, 0])
        assert np.degrees(np.arccos(plane.normal @ up)) < 0.5
        assert abs(plane.height(robot.to_camera([0.3, 0.2, 0.0]))) < 0.002  # the table's top
        held = robot.to_camera(robot.world.block_centre())  # as the worker gives the tracker's
        found = detect_tower(frame, SETTINGS.block.edge, plane, held)
        truth = _true_centres(robot, task.n_tower)
    assert len(found) == task.n_tower  # not the held block, the arm or its base
    for c in truth:
        assert min(np.linalg.norm(b.center - c) for b in found) < 0.01
    cov = found[0].cov
    assert np.allclose(cov, SETTINGS.block.edge**2 / 12 * np.eye(3))


def test_a_displaced_block_is_found_where_it_went():
    """The top block pushed 9 mm aside and turned 25 degrees: found there, not where the
    tower was built."""
    task = Task(4, 1)
    with SimRobot(SETTINGS, task.n_tower, seed=0) as robot:
        _at_start(robot, task)
        w = robot.world
        q = w.model.jnt_qposadr[w.model.joint("tower3").id]
        w.data.qpos[q : q + 2] += (0.006, -0.007)
        half = np.deg2rad(25) / 2
        w.data.qpos[q + 3 : q + 7] = (np.cos(half), 0, 0, np.sin(half))
        robot.clock.sleep_until(robot.clock.now() + 0.4)
        frame = robot.camera.latest()
        found = detect_tower(frame, SETTINGS.block.edge)
        truth = _true_centres(robot, 3)
        built = robot.to_camera(task.obstacles(SETTINGS)[2])
    assert np.linalg.norm(truth[2] - built) > 0.008  # it did move
    for c in truth:
        assert min(np.linalg.norm(b.center - c) for b in found) < 0.01


def test_an_empty_table_has_no_tower():
    task = Task(2, 1)
    with SimRobot(SETTINGS, 0, seed=0) as robot:
        frame = _at_start(robot, task)
        assert detect_tower(frame, SETTINGS.block.edge) == []
