"""The camera survey through the API: refused, it stores nothing; a session whose kinematic
prior sees the arm through a survey cannot capture before one; once made, the session's pose
is the survey's, close to the simulation's camera."""

import threading
import time

import numpy as np
import pytest

from server.robot.config import RigSettings
from server.robot.survey import CameraPose
from tests.web.test_security import fingerprint

pytestmark = pytest.mark.slow  # a service

PROTOCOL = {"kinematic_prior": 1.0}  # the default, said


def test_a_survey_is_refused_until_the_tracker_is_seeded_and_while_e_stop_holds(service):
    c = service.client
    sid = c.post("/api/sessions", json={"episode": PROTOCOL | {"prior_camera": "survey"}}).json()
    sid = sid["id"]
    assert c.get(f"/api/sessions/{sid}").json()["blocked"]["survey"]
    before = fingerprint(service.db)
    r = c.post(f"/api/sessions/{sid}/camera/survey")
    assert r.status_code == 409 and "not seeded" in r.json()["detail"]
    assert fingerprint(service.db) == before
    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
    before = fingerprint(service.db)
    r = c.post(f"/api/sessions/{sid}/capture", json={})  # the prior needs the survey first
    assert r.status_code == 409 and "survey the camera" in r.json()["detail"]
    assert fingerprint(service.db) == before
    assert c.post(f"/api/sessions/{sid}/estop").status_code == 200
    before = fingerprint(service.db)
    r = c.post(f"/api/sessions/{sid}/camera/survey")
    assert r.status_code == 409 and "e-stop" in r.json()["detail"]
    assert fingerprint(service.db) == before
    assert c.get(f"/api/sessions/{sid}/camera/pose").json()["source"] == "settings"
    assert c.post(f"/api/sessions/{sid}/estop/clear").status_code == 200


def test_a_survey_is_stored_and_the_capture_then_goes_on(service):
    c = service.client
    body = {"episode": PROTOCOL | {"prior_camera": "survey"}, "task": {"block": "B3", "setup": 2}}
    sid = c.post("/api/sessions", json=body).json()["id"]
    nominal = c.get(f"/api/sessions/{sid}/camera/pose").json()
    assert nominal["source"] == "settings"
    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
    r = c.post(f"/api/sessions/{sid}/camera/survey")
    assert r.status_code == 200, r.text
    found = r.json()
    assert found["source"] == "survey" and found["poses"] >= 8
    assert found["rms_residual_m"] < 0.025 and found["from_settings_deg"] < 8
    truth = CameraPose.of_settings(RigSettings())  # the simulation's camera
    angle, _ = CameraPose(np.array(found["rotation"]), np.array(found["centre"])).difference(truth)
    assert np.isclose(angle, found["from_settings_deg"])
    stored = c.get(f"/api/sessions/{sid}/camera/pose").json()
    assert stored == found
    events = c.get(f"/api/sessions/{sid}/events").json()
    assert any(e["kind"] == "camera_survey" for e in events)
    assert c.post(f"/api/sessions/{sid}/capture", json={}).status_code == 200
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(job["id"])["status"] == "done"


def test_stop_ends_a_survey_between_poses_and_nothing_is_stored(service):
    c = service.client
    sid = c.post("/api/sessions", json={"driver": "sim", "realtime": True}).json()["id"]
    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
    out = {}
    th = threading.Thread(target=lambda: out.update(r=c.post(f"/api/sessions/{sid}/camera/survey")))
    th.start()
    time.sleep(2.5)
    t0 = time.monotonic()
    assert c.post(f"/api/sessions/{sid}/stop").status_code == 200
    th.join(30)
    assert out["r"].status_code == 409 and "stopped" in out["r"].json()["detail"]
    assert time.monotonic() - t0 < 5  # the pose under way, not the rest of the survey
    assert c.get(f"/api/sessions/{sid}/camera/pose").json()["source"] == "settings"
