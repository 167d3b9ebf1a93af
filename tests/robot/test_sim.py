"""The MuJoCo world against its own ground truth and the closed forms it should follow."""

import time

import numpy as np
import pytest

from server.robot import kinematics
from server.robot.config import CameraSettings, RigSettings, ServoModel
from server.robot.sim import SimRobot
from server.robot.sim.camera import degrade_depth
from server.robot.tasks import Task

QUIET = RigSettings(
    servo=ServoModel(jerk=0.0, repeatable=0.0, sway=0.0, backlash=0.0, deadband=0.0)
)


def test_kinematics_inverse_is_forward_inverse():
    arm = RigSettings().arm
    for p in [(0.15, 0.03, 0.06), (0.12, -0.03, 0.28), (0.09, -0.03, 0.032)]:
        assert np.allclose(kinematics.forward(kinematics.inverse(p, arm), arm), p, atol=1e-9)
    with pytest.raises(ValueError, match="reach"):
        kinematics.inverse((0.5, 0.0, 0.3), arm)


def test_noise_free_arm_follows_the_kinematics():
    """With the servo imperfections off, the block sits where the chain puts it (up to the
    sag of the soft servo loops under gravity, up to about 1 cm at the end)."""
    with SimRobot(QUIET, seed=0) as robot:
        for u in ([1.5, 1.5, 1.5, 1.5], [1.7, 1.4, 1.7, 1.4], [1.3, 1.6, 1.3, 1.6]):
            robot.arm.move_to(u, 1.0)
            robot.clock.sleep_until(robot.clock.now() + 1.0)
            q = kinematics.pulses_to_degrees(u, robot.settings.servo)
            want = kinematics.forward(q, robot.settings.arm)
            err = robot.world.block_centre() - want
            assert np.linalg.norm(err[:2]) < 0.005 and -0.012 < err[2] < 0.002  # sags down


def test_arm_noise_is_about_a_centimetre_and_mostly_vertical():
    """Repeating the same two moves: the block's spread is of the order of 1 cm, larger
    vertically than sideways (the paper: the arm is noisy, most of all when moving up and
    down)."""
    a = np.array([1.36, 1.244, 1.724, 1.532])
    b = a + [0.1, 0.1, -0.1, 0.05]
    with SimRobot(seed=3) as robot:
        robot.arm.move_to(a, 1.0)
        ends = []
        for _ in range(30):
            for u in (a, b):
                robot.arm.send(u, 0.35)
                robot.clock.sleep_until(robot.clock.now() + 0.5)
            ends.append(robot.world.block_centre())
    spread = np.std(ends, axis=0)
    assert 0.003 < np.linalg.norm(spread) < 0.03
    assert spread[2] > spread[1]  # vertical vs sideways (the tangent of the base yaw here)


def test_same_seed_same_trial():
    from server.headless import start_run
    from server.pilco_rig import trial

    def one(seed):
        run = start_run(Task(2, 1), seed)
        r = run.robot
        rec = trial(r, run.tracker, run.task, run.episode, None, rng=run.rng)
        r.__exit__(None, None, None)
        return rec

    a, b, c = one(5), one(5), one(6)
    for key in ("states", "controls", "true_states", "state_times", "control_times"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert a.collisions == b.collisions and a.deposit == b.deposit
    assert not np.allclose(a.true_states, c.true_states)


def test_deposit_success_is_the_truth_of_where_the_block_rests():
    task = Task(3, 1)
    with SimRobot(n_tower=task.n_tower, seed=0) as robot:
        target = task.target_position(robot.settings)
        robot.world.place_block(target + [0.003, -0.004, 0.01])  # dropped from 1 cm, centred
        robot.clock.sleep_until(robot.clock.now() + 1.5)
        assert robot.deposit_success()
        robot.world.place_block(target + [0.035, 0.0, 0.01])  # mostly off the edge: falls
        robot.clock.sleep_until(robot.clock.now() + 1.5)
        assert not robot.deposit_success()
        assert robot.world.block_centre()[2] < target[2] - 0.02


def test_pushing_into_the_tower_is_a_collision_and_resting_on_top_is_not():
    task = Task(3, 1)
    settings = RigSettings()
    with SimRobot(settings, n_tower=task.n_tower, seed=0) as robot:
        above = task.target_position(settings) + [-0.06, 0.0, 0.0]  # beside the top block
        beside = above + [0.0, 0.0, -0.04]  # level with the top block, 6 cm off its centre
        u_above = kinematics.degrees_to_pulses(
            kinematics.inverse(above, settings.arm), settings.servo
        )
        u_beside = kinematics.degrees_to_pulses(
            kinematics.inverse(beside, settings.arm), settings.servo
        )
        robot.arm.move_to(u_above, 1.0)
        robot.rebuild_tower()  # solid from now on (as before every trial)
        t0 = robot.clock.now()
        assert robot.collisions_since(t0) == 0
        robot.arm.move_to(u_beside, 1.0)  # held block level with the tower: in the way
        toward = kinematics.degrees_to_pulses(
            kinematics.inverse(beside + [0.05, 0.0, 0.0], settings.arm), settings.servo
        )
        robot.arm.move_to(toward, 1.0)
        assert robot.collisions_since(t0) >= 1
        assert robot.tower_displaced()  # the tower's blocks are free bodies: a hit moves them
        robot.rebuild_tower()
        assert not robot.tower_displaced()


STIFF = RigSettings(
    servo=ServoModel(jerk=0, repeatable=0, sway=0, backlash=0, stiffness=60, damping=0.19)
)


@pytest.mark.parametrize("block", [2, 6])
def test_placing_the_block_touches_the_tower_with_its_bottom_face_only(block):
    """The paper's operator did not count a placement as a collision: lowered onto the top,
    the block rests on its bottom face, no finger reaches the top face (they
    end above the block's bottom), the tower stays where it was built, and the released block
    is deposited."""
    task = Task(block, 1)
    with SimRobot(STIFF, n_tower=task.n_tower, seed=0) as robot:
        settings, world = robot.settings, robot.world
        robot.arm.move_to(task.start_pulses(settings), 1.5)
        robot.rebuild_tower()
        pressed = task.target_position(settings) - [0.0, 0.0, 0.002]  # on it, and 2 mm into it
        u = kinematics.degrees_to_pulses(kinematics.inverse(pressed, settings.arm), settings.servo)
        t0 = robot.clock.now()
        robot.arm.move_to(u, 2.0)
        robot.clock.sleep_until(robot.clock.now() + 1.0)
        m, d = world.model, world.data
        bottom = world.block_centre()[2] - settings.block.edge / 2
        for name in ("finger_l", "finger_r"):
            g = m.geom(name)
            lowest = d.geom_xpos[g.id][2] - (np.abs(d.geom_xmat[g.id].reshape(3, 3)) @ g.size)[2]
            assert lowest > bottom + 0.004
        top = m.geom(f"tower{task.n_tower}").id
        touching = {(d.contact[i].geom1, d.contact[i].geom2) for i in range(d.ncon)}
        assert any(world._block_geom in pair and top in pair for pair in touching)
        assert robot.collisions_since(t0) == 0
        robot.arm.open_gripper()
        robot.clock.sleep_until(robot.clock.now() + 1.5)
        assert robot.deposit_success() and not robot.tower_displaced()


def test_the_tower_of_five_stands_by_itself():
    with SimRobot(STIFF, n_tower=5, seed=0) as robot:
        robot.arm.move_to(Task(6, 1).start_pulses(robot.settings), 1.5)
        robot.rebuild_tower()
        robot.clock.sleep_until(robot.clock.now() + 5.0)
        shift, angle = robot.world.tower_displacement()
        assert shift < 0.001 and angle < 0.1  # foam sinks 0.4 mm under five blocks


def test_depth_noise_grows_with_distance_and_is_quantised():
    cam = CameraSettings()
    rng = np.random.default_rng(0)
    stds, steps = [], []
    for z in (0.8, 1.6):
        plane = np.full((480, 640), z, np.float32)
        d = degrade_depth(plane, cam, rng)
        valid = d[d > 0]
        assert abs(1 - valid.size / d.size - cam.dropout) < 0.01
        stds.append(valid.std())
        steps.append(np.min(np.diff(np.unique(valid))))
    assert stds[1] > 2.5 * stds[0]  # sigma ~ z^2: 4x for twice the distance
    assert np.isclose(stds[1], cam.depth_noise * 1.6**2, rtol=0.4)
    # disparity steps: z^2 s / (f b), about 4 mm at 1.6 m (1 cm at 2 m)
    assert np.isclose(steps[1], 1.6**2 * cam.subpixel / (cam.focal * cam.baseline), rtol=0.1)


def test_camera_sees_the_block_where_the_truth_says():
    with SimRobot(seed=0) as robot:
        robot.arm.move_to(Task(2, 1).start_pulses(robot.settings), 1.0)
        robot.clock.sleep_until(robot.clock.now() + 0.5)
        frame = robot.camera.latest()
        u, v = robot.block_pixel()
        truth = robot.true_state(frame)
        z = frame.depth[v - 2 : v + 3, u - 2 : u + 3]
        # the visible surface is between the block's front (centre - edge/2) and its centre
        assert np.all((z == 0) | ((z > truth[2] - 0.035) & (z < truth[2] + 0.01)))
        assert 0.7 <= np.linalg.norm(truth) <= 2.0  # the paper's 0.7-2 m


def test_frames_arrive_late_and_jittered():
    with SimRobot(seed=0) as robot:
        seen = []
        for _ in range(150):
            robot.clock.sleep_until(robot.clock.now() + 0.01)
            f = robot.camera.latest()
            seen.append((f.index, f.timestamp, robot.clock.now()))
    age = np.array([now - ts for _, ts, now in seen])
    cam = robot.settings.camera
    assert age.min() >= cam.delay - 1e-9
    times = np.array(sorted({ts for _, ts, _ in seen}))
    periods = np.diff(times)
    assert periods.std() > 0  # jitter
    assert np.isclose(np.median(periods), 1 / cam.rate, atol=0.01)


def test_realtime_pacing():
    with SimRobot(RigSettings(realtime=True), seed=0) as robot:
        t0, w0 = robot.clock.now(), time.monotonic()
        robot.clock.sleep_until(t0 + 0.3)
        assert time.monotonic() - w0 >= 0.27


@pytest.mark.parametrize("shared", [(), (1, 2)])
@pytest.mark.parametrize("block", range(2, 7))
def test_start_poses_of_both_setups(block, shared):
    """Setup 1 starts the held block above the tower's top, setup 2 below it, whether each
    block starts at its own offset or all blocks of the setup at one pose (``shared_start``),
    which is then the same pose for every block, beside the tower."""
    settings = RigSettings(shared_start=shared)
    for setup, above in ((1, True), (2, False)):
        task = Task(block, setup)
        u = task.start_pulses(settings)  # reachable within the servo limits
        q = kinematics.pulses_to_degrees(u, settings.servo)
        p = kinematics.forward(q, settings.arm)
        top = task.n_tower * settings.block.edge
        assert (p[2] - settings.block.edge / 2 > top) == above
        assert np.linalg.norm(p[:2] - settings.tower.position) > 1.5 * settings.block.edge
        if setup in shared:
            assert np.allclose(u, Task(2, setup).start_pulses(settings))
            assert np.allclose(u, Task(6, setup).start_pulses(settings))
        elif block > 2 + (setup == 2):  # B2's and B3's own setup-2 starts: both the lowest
            assert not np.allclose(u, Task(block - 1, setup).start_pulses(settings))


def test_the_tilt_map_of_the_pulses_is_the_held_blocks_tilt():
    """kinematics.tilt_map against the simulation: the pitch the pulses give the hand is the
    held block's tilt from level."""
    p, q = kinematics.tilt_map(STIFF.servo)
    with SimRobot(STIFF, seed=0) as robot:
        for u in ([1.36, 1.24, 1.72, 1.53], [1.36, 1.30, 1.72, 1.70], [1.5, 1.4, 1.6, 1.3]):
            robot.arm.move_to(u, 1.0)
            robot.clock.sleep_until(robot.clock.now() + 1.0)
            want = abs(np.sum(robot.world.joint_degrees()[1:]))  # the true joint angles
            commanded = abs(np.rad2deg(p @ np.asarray(u) + q))
            assert robot.world.block_tilt() == pytest.approx(
                want, abs=0.3
            )  # the weld gives a little
            assert robot.world.block_tilt() == pytest.approx(commanded, abs=1.0)  # sag and play


def test_the_height_map_of_the_pulses_is_the_held_blocks_height_near_the_target():
    """kinematics.height_map against the simulation (no tower): around B4's target, the change
    of the held block's height from the target's pulses is p @ (u - u*), to the sag."""
    task = Task(4, 1)
    goal = task.target_position(STIFF)
    pose = kinematics.inverse(goal, STIFF.arm)
    u_goal = kinematics.degrees_to_pulses(pose, STIFF.servo)
    p, q = kinematics.height_map(u_goal, STIFF.servo, STIFF.arm)
    assert p @ u_goal + q == pytest.approx(goal[2], abs=1e-9)
    with SimRobot(STIFF, seed=0) as robot:
        heights = []
        for d in ([0, 0, 0], [0, 0, -0.01], [0.008, -0.005, 0.006], [-0.006, 0.008, -0.004]):
            u = kinematics.degrees_to_pulses(kinematics.inverse(goal + d, STIFF.arm), STIFF.servo)
            robot.arm.move_to(u, 1.0)
            robot.clock.sleep_until(robot.clock.now() + 1.0)
            heights.append((robot.world.block_centre()[2], p @ u + q))
    (h0, m0), *others = heights
    for h, m in others:
        assert h - h0 == pytest.approx(m - m0, abs=0.002)


def test_the_aim_coordinate_is_the_commanded_height_above_the_target_and_its_clearance():
    """pilco_rig.control_coordinates: y = aim_scale * (h(u) - h* - clearance), checked against
    the inverse kinematics of points around B5's target (to the linearization's 1.2 mm)."""
    from server.pilco_rig import control_coordinates
    from server.robot.config import EpisodeSettings

    task, settings = Task(5, 1), RigSettings()
    episode = EpisodeSettings(tilt_scale=0.0, aim_scale=2.0, aim_clearance=0.01, aim_horizontal=0.0)
    P, q = control_coordinates(task, settings, episode)
    assert P.shape == (1, 4)
    goal = task.target_position(settings)
    for dz in (0.0, -0.02, 0.015):
        pose = kinematics.inverse(goal + [0.005, -0.005, dz], settings.arm)
        u = kinematics.degrees_to_pulses(pose, settings.servo)
        assert (P @ u + q)[0] == pytest.approx(2.0 * (dz - 0.01), abs=2 * 0.0012)
    paper = EpisodeSettings(tilt_scale=0.0, aim_scale=0.0, aim_horizontal=0.0)
    assert control_coordinates(task, settings, paper) is None


def test_the_horizontal_aim_is_where_the_commanded_pulses_hold_the_block_beside_the_target():
    """control_coordinates with aim_horizontal: two more coordinates, aim_horizontal * (p_xy(u)
    - p*_xy), checked against the inverse kinematics of points around B3's target (to the
    linearization's error: 1.2 mm within 1 cm) and against the simulated arm's held block."""
    from server.pilco_rig import control_coordinates
    from server.robot.config import EpisodeSettings

    task, settings = Task(3, 1), RigSettings()
    episode = EpisodeSettings(tilt_scale=0.0, aim_scale=1.0, aim_horizontal=2.0)
    P, q = control_coordinates(task, settings, episode)
    assert P.shape == (3, 4)  # the height's aim, then x and y
    goal = task.target_position(settings)
    for d in ([0.0, 0.0, 0.0], [0.008, 0.0, 0.0], [0.0, -0.008, 0.004], [-0.005, 0.006, 0.0]):
        u = kinematics.degrees_to_pulses(kinematics.inverse(goal + d, settings.arm), settings.servo)
        assert (P @ u + q)[1:] == pytest.approx(2.0 * np.array(d[:2]), abs=2 * 0.0012)
    # the simulated arm (stiff servos, no tower): the held block moves as P predicts
    pose = kinematics.inverse(goal, STIFF.arm)
    u_goal = kinematics.degrees_to_pulses(pose, STIFF.servo)
    P, q = kinematics.position_map(u_goal, STIFF.servo, STIFF.arm)
    with SimRobot(STIFF, seed=0) as robot:
        seen = []
        for d in ([0, 0, 0], [0.008, 0, 0], [0, 0.008, 0], [-0.006, -0.006, 0]):
            u = kinematics.degrees_to_pulses(kinematics.inverse(goal + d, STIFF.arm), STIFF.servo)
            robot.arm.move_to(u, 1.0)
            robot.clock.sleep_until(robot.clock.now() + 1.0)
            seen.append((robot.world.block_centre()[:2], (P @ u + q)[:2]))
    (b0, m0), *others = seen
    for b, m in others:
        assert b - b0 == pytest.approx(m - m0, abs=0.002)


def test_the_kinematic_prior_steps_the_block_to_where_the_simulated_arm_holds_it():
    """``pilco_rig.kinematic_prior``: the prior mean of a step from x with pulses u is
    ``k(u) - x``, k the kinematics linearized at the target's pose, in the camera's frame.
    Checked against the simulated arm (stiff servos, no tower): from one held pose to another
    near B3's target, the held block moves by the prior's step to 2 mm, in the camera frame
    that the simulation itself renders."""
    from server.pilco_rig import kinematic_prior

    task = Task(3, 1)
    assert kinematic_prior(task, STIFF, 0.0, "linearized") is None
    W, w = kinematic_prior(task, STIFF, 1.0, "linearized")
    assert W.shape == (3, 7)
    goal = task.target_position(STIFF)
    with SimRobot(STIFF, seed=0) as robot:
        held = []
        for d in ([0, 0, 0.01], [0.008, 0, 0], [0, -0.008, 0.004], [-0.006, 0.006, 0]):
            u = kinematics.degrees_to_pulses(kinematics.inverse(goal + d, STIFF.arm), STIFF.servo)
            robot.arm.move_to(u, 1.0)
            robot.clock.sleep_until(robot.clock.now() + 1.0)
            held.append((robot.true_state(), u))
    (x0, _), *others = held
    for x1, u1 in others:
        step = W @ np.concatenate([x0, u1]) + w
        assert x0 + step == pytest.approx(x1, abs=0.002)


def test_the_exact_kinematic_prior_steps_the_block_where_the_arm_holds_it_far_from_the_target():
    """``kinematic_prior(..., form="exact")``: the whole forward kinematics as sines. From B3's
    setup-1 start (24 cm above its target) to poses near the target and back, the simulated
    arm (stiff servos) moves the held block by the exact prior's step to 2 mm (0.5-0.7), where
    the prior linearized at the target is 10 cm off; as the learner evaluates it
    (``learner.gp.prior_mean``)."""
    from learner.gp import prior_mean
    from server.pilco_rig import kinematic_prior

    task = Task(3, 1)
    exact = kinematic_prior(task, STIFF, 1.0, "exact")
    linear = kinematic_prior(task, STIFF, 1.0, "linearized")
    goal = task.target_position(STIFF)
    start = task.start_pulses(STIFF)
    near = kinematics.degrees_to_pulses(
        kinematics.inverse(goal + [0.01, 0, 0.02], STIFF.arm), STIFF.servo
    )
    errors = {"exact": [], "linearized": []}
    with SimRobot(STIFF, seed=0) as robot:
        for u0, u1 in ((start, near), (near, start), (start, start + [0.1, -0.1, 0.1, 0])):
            for u in (u0, u1):
                robot.arm.move_to(u, 1.0)
                robot.clock.sleep_until(robot.clock.now() + 1.0)
                if u is u0:
                    x0 = robot.true_state()
            z = np.concatenate([x0, u1])[None]
            for name, prior in (("exact", exact), ("linearized", linear)):
                errors[name].append(np.abs(x0 + prior_mean(prior, z)[0] - robot.true_state()).max())
    assert max(errors["exact"]) < 0.002
    assert max(errors["linearized"]) > 0.05


def test_the_rest_pose_does_not_scatter_a_tall_tower_before_the_first_trial():
    """At the rest pose the held block overlaps a tower of three or more; until the tower is
    first rebuilt (at the start pose) the arm passes through it, after that it is solid."""
    with SimRobot(STIFF, n_tower=5, seed=0) as robot:
        robot.clock.sleep_until(1.0)
        assert robot.world.tower_displacement()[0] < 0.001
        robot.arm.move_to(Task(6, 1).start_pulses(robot.settings), 1.5)
        assert robot.world.tower_displacement()[0] < 0.001 and robot.collisions_since(0.0) == 0
        robot.rebuild_tower()
        robot.arm.move_to([1.5, 1.5, 1.5, 1.5], 1.5)  # back through it: now it is hit
        assert robot.collisions_since(0.0) >= 1 and robot.tower_displaced()


def test_the_block_goes_back_into_the_gripper_only_clear_of_the_table():
    """A trial can end with the soft arm pressing the block onto the table, the gripper below
    where the block rests. Gripping there would put the block inside the table: it waits
    until the arm has lifted the gripper clear."""
    with SimRobot(seed=0) as robot:
        settings, world = robot.settings, robot.world
        low = kinematics.degrees_to_pulses(
            kinematics.inverse([0.15, -0.08, 0.0], settings.arm), settings.servo
        )  # the block's centre at the table's top: half of it would be in the table
        robot.arm.move_to(low, 1.5)
        robot.arm.open_gripper()
        robot.clock.sleep_until(robot.clock.now() + 0.5)
        robot.arm.close_gripper()
        assert not world.held  # the operator waits
        robot.arm.move_to(Task(2, 1).start_pulses(settings), 1.5)
        assert world.held
        robot.clock.sleep_until(robot.clock.now() + 0.5)
        frame = robot.camera.latest()
        assert world.block_centre()[2] > 0.05  # in the gripper at the start pose, not the table
        assert robot.true_state(frame)[2] > 0


@pytest.mark.parametrize("beside", [0.0, 0.05])
def test_a_block_that_lands_on_the_top_while_moving_sideways_drags_it_along(beside):
    """What the learned setup-1 policies that fail to deposit do (docs/experiments.md): one
    command from 4 cm above and ``beside`` the target to 3 cm below it. Straight down (1 cm
    below), the block lands and is deposited with the tower in place. Coming from the side, it
    lands on the top face short of the target and slides there pressing, dragging the top
    block along by centimetres: no collision by the paper's rule (its bottom face on the top
    face), but the tower is displaced."""
    task = Task(3, 1)
    with SimRobot(QUIET, n_tower=task.n_tower, seed=0) as robot:
        settings = robot.settings
        target = task.target_position(settings)

        def pulses(p):
            q = kinematics.inverse(p, settings.arm)
            return kinematics.degrees_to_pulses(q, settings.servo)

        robot.arm.move_to(pulses(target + [-beside, 0.0, 0.04]), 1.5)
        robot.rebuild_tower()
        t0 = robot.clock.now()
        robot.arm.send(pulses(target - [0.0, 0.0, 0.03 if beside else 0.01]), 0.35)
        robot.clock.sleep_until(t0 + 2.0)
        assert robot.collisions_since(t0) == 0
        shift, _ = robot.world.tower_displacement()
        if beside:
            assert shift > 0.02
        else:
            robot.arm.open_gripper()
            robot.clock.sleep_until(robot.clock.now() + 1.5)
            assert shift < 0.003 and robot.deposit_success()


def test_setup_two_starts_with_the_block_in_the_air():
    """Setup 2's start is the lowest pose: the servos sag and land up to 2 cm below it, so it
    is commanded ``start_clearance`` above a block at rest on the table. Against the
    simulation's ground truth over seeds, the held block is then clear of the table; at the
    old 1.2 cm the table held it up (its centre where a block at rest on the table is)."""

    def heights(settings: RigSettings) -> np.ndarray:
        u = Task(2, 2).start_pulses(settings)
        out = []
        for seed in range(6):
            with SimRobot(settings, seed=seed) as robot:
                robot.arm.move_to(u, 1.0)
                robot.clock.sleep_until(robot.clock.now() + 1.0)
                assert robot.world.held
                out.append(robot.world.block_centre()[2] - settings.block.edge / 2)
        return np.array(out)

    assert heights(RigSettings()).min() > 0.004  # the block's bottom above the table's top
    assert np.median(heights(RigSettings(start_clearance=0.012))) < 0.001  # on the table


def _side_contacts(task: Task, heights, directions) -> list[np.ndarray]:
    """Where the held block's centre is (arm frame) at the first contact with the tower's top
    block when the stiff arm carries it slowly towards the tower's axis from the side, level,
    ``h`` block edges above the top block's centre, from each horizontal ``direction``."""
    settings = STIFF
    edge = settings.block.edge
    top = task.obstacles(settings)[-1]
    onsets = []
    with SimRobot(settings, n_tower=task.n_tower, seed=0) as robot:
        for h in heights:
            for d in directions:
                d = np.asarray(d, float) / np.linalg.norm(d)
                far = top + np.r_[2.0 * edge * d, h * edge]
                near = top + np.r_[0.6 * edge * d, h * edge]
                q = [kinematics.inverse(p, settings.arm) for p in (far + [0, 0, edge], far, near)]
                pulses = [kinematics.degrees_to_pulses(qi, settings.servo) for qi in q]
                robot.arm.move_to(pulses[0], 1.0)  # above, then down beside the tower
                robot.rebuild_tower()
                robot.arm.move_to(pulses[1], 1.0)
                robot.clock.sleep_until(robot.clock.now() + 0.5)
                t0 = robot.clock.now()
                assert robot.collisions_since(t0) == 0
                robot.arm.send(pulses[2], 3.0)  # slowly in, until it touches
                while robot.collisions_since(t0) == 0 and robot.clock.now() < t0 + 3.5:
                    robot.clock.sleep_until(robot.clock.now() + 0.01)
                assert robot.collisions_since(t0) >= 1, (h, d)
                onsets.append(robot.world.block_centre())
    return onsets


def test_the_rim_penalty_prices_a_side_contact_above_the_placement_and_the_papers_cannot():
    """Ground truth of where a held block (or a finger) first touches the top block from the
    side, in the band below the target's height: the paper's penalties (one Gaussian on the
    block's centre) charge every such contact at most what they charge at the target, one
    edge above the top block's centre; the rim's (``cost_field``, ``tower_penalty = "rim"``)
    charge each of them more, in the camera's frame as in the arm's."""
    from server.cost_field import cost_at

    task = Task(2, 1)  # one tower block: the top block's penalty alone
    settings = STIFF
    edge, target = settings.block.edge, task.target_position(settings)
    centres = task.obstacles(settings)
    radial = np.asarray(settings.tower.position) / np.linalg.norm(settings.tower.position)
    tangential = np.array([-radial[1], radial[0]])
    onsets = _side_contacts(task, (0.45, 0.8), (-radial, tangential, -tangential))
    top = centres[-1]
    for p in onsets:  # beside the top block (an edge may graze it), below the target's height
        assert np.linalg.norm((p - top)[:2]) > 0.6 * edge and (p - top)[2] < edge

    def penalty(p, shape, to):
        z, cs = to(target), [to(c) for c in centres]
        return float(cost_at(to(p), z, edge, cs, shape) - cost_at(to(p), z, edge))

    with SimRobot(settings, n_tower=1, seed=0) as robot:
        arm_frame = lambda p: np.asarray(p, float)  # noqa: E731
        for to in (arm_frame, robot.to_camera):
            at_target = {s: penalty(target, s, to) for s in ("centres", "rim", "solid")}
            for p in onsets:
                assert penalty(p, "centres", to) <= at_target["centres"] + 1e-9
                assert penalty(p, "rim", to) > 2 * at_target["rim"]
                assert penalty(p, "solid", to) > 2 * at_target["solid"]
