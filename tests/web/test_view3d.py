"""The 3-D view's geometry against independent references: the simulation's camera pose and
the chi-square contour of a Gaussian."""

import numpy as np

from server.robot.config import RigSettings
from server.robot.kinematics import camera_pose
from server.robot.sim import SimRobot
from server.view3d import CHI2_3_95, SPHERE, cost_colours, ellipsoid


def test_camera_pose_is_the_simulations():
    settings = RigSettings()
    R, c = camera_pose(settings.camera.model_dump())
    robot = SimRobot(settings)
    R_sim, c_sim = robot.world.camera_pose()
    np.testing.assert_allclose(R, R_sim, atol=1e-6)
    np.testing.assert_allclose(c, c_sim, atol=1e-9)
    p = np.array([0.1, 0.02, 0.07])
    np.testing.assert_allclose((p - c) @ R, robot.world.to_camera(p), atol=1e-6)


def test_ellipsoid_is_the_95_percent_contour():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 3))
    S = A @ A.T * 1e-4 + 1e-6 * np.eye(3)
    m = np.array([0.1, -0.2, 1.1])
    v = ellipsoid(m, S)
    d2 = np.einsum("ni,ij,nj->n", v - m, np.linalg.inv(S), v - m)
    np.testing.assert_allclose(d2, CHI2_3_95, rtol=1e-9)
    assert v.shape == SPHERE[0].shape and SPHERE[1].max() < len(v)
    # and a Monte Carlo check of what 95% means in 3-D
    x = rng.multivariate_normal(m, S, 200_000)
    inside = np.einsum("ni,ij,nj->n", x - m, np.linalg.inv(S), x - m) <= CHI2_3_95
    assert abs(inside.mean() - 0.95) < 0.003


def test_cost_colours_run_from_blue_to_red():
    c = cost_colours(np.array([0.0, 0.5, 1.0]))
    assert c.dtype == np.uint8 and c[0, 2] > c[0, 0] and c[-1, 0] > c[-1, 2]


def test_scene_draws_a_real_arm_session_without_ground_truth(tmp_path):
    """A real-arm trial has no true distance (null): the 3-D view draws it and says so."""
    from sqlmodel import Session

    from server.db import SessionRow, TrialRow, make_engine
    from server.view3d import SceneView
    from tests.server.conftest import free_port

    engine = make_engine(tmp_path / "pilco.db")
    target, x0 = [0.0, 0.05, 1.1], [0.02, 0.0, 1.05]
    with Session(engine) as d:
        d.add(
            SessionRow(
                driver="lynx",
                block=2,
                setup=2,
                target=target,
                start_state=x0,
                obstacles=[[0.0, 0.09, 1.1]],
            )
        )
        d.commit()
        d.add(
            TrialRow(
                session_id=1,
                index=0,
                kind="random",
                states=[x0, [0.01, 0.02, 1.08]],
                controls=[[1.5, 1.4, 1.6, 1.5]],
                state_times=[0.0, 0.5],
                control_times=[0.0],
                distance_cm=None,
            )
        )
        d.commit()
    view = SceneView(engine, "127.0.0.1", free_port())
    try:
        view.redraw(force=True)
        assert "trial 0 (random): tracked" in view.status.content, view.status.content
        assert not view.replay_marks["observed"].visible
        # the dashboard's replay of step 1 and its detected blocks, drawn in the arm's frame
        settings = RigSettings()
        R, c = camera_pose(settings.camera.model_dump())
        view.replay(1, 0, 1)
        mark = view.replay_marks["observed"]
        assert mark.visible and np.allclose(mark.position, np.array([0.01, 0.02, 1.08]) @ R.T + c)
        assert not view.replay_marks["predicted"].visible  # the random trial has no prediction
        view.show_detected(1, [[0.0, 0.09, 1.1], [0.0, 0.05, 1.1]])
        boxes = view._detected_handles
        assert len(boxes) == 2 and np.allclose(
            boxes[0].position, np.array([0.0, 0.09, 1.1]) @ R.T + c
        )
        view.show_detected(1, [])
        assert view._detected_handles == []
    finally:
        view.close()


def test_cost_slice_is_see_through_where_the_cost_saturates_and_red_at_the_tower():
    from server.view3d import cost_rgba

    rgba = cost_rgba(np.array([0.0, 0.5, 1.0, 2.0]))
    assert rgba[0, 3] > 200 and rgba[1, 3] > 80  # the target's neighbourhood shows
    assert rgba[2, 3] == 0  # the saturated plateau hides nothing
    assert rgba[3, 0] > 200 and rgba[3, 1] < 40 and rgba[3, 3] > 180  # the penalty: red
    assert np.all(np.diff(rgba[:3, 3].astype(int)) < 0)  # fading out towards 1


def test_the_dashboard_marks_a_step_and_the_detected_tower_in_the_view(tmp_path):
    """The view's replay and detected blocks are set through the API (the view's own state:
    the database is unchanged), and malformed requests are refused."""
    from tests.server.conftest import Service
    from tests.web.test_security import fingerprint

    s = Service(tmp_path)
    try:
        c = s.client
        sid = s.ready_session()
        job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
        assert s.wait_job(job["id"])["status"] == "done"
        before = fingerprint(s.db)
        url = f"/api/sessions/{sid}/view3d"
        assert c.put(f"{url}/replay", json={"trial": 0, "step": 4}).status_code == 204
        x = c.get(f"/api/sessions/{sid}").json()["start_state"]
        assert c.put(f"{url}/detected", json={"centres": [x]}).status_code == 204
        assert c.put(f"{url}/detected", json={"centres": [[0, 0]]}).status_code == 422
        assert c.put(f"{url}/replay", json={"trial": -1, "step": 0}).status_code == 422
        assert fingerprint(s.db) == before
    finally:
        s.close()
