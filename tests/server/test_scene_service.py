"""The tower found in the depth image, through the service: detected, not stored, then
captured as the operator accepted it."""

import numpy as np


def test_detected_obstacles_are_the_tower_and_capture_stores_the_accepted(service):
    c = service.client
    sid = c.post(
        "/api/sessions", json={"driver": "sim", "task": {"block": "B4", "setup": 2}, "seed": 1}
    ).json()["id"]
    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
    truth = c.post(f"/api/sessions/{sid}/capture", json={}).json()["obstacles"]  # the sim's

    found = c.post(f"/api/sessions/{sid}/obstacles/detect").json()
    assert len(found["obstacles"]) == 3 and np.shape(found["obstacles"][0]["cov"]) == (3, 3)
    centres = [o["center"] for o in found["obstacles"]]
    for t in truth:
        assert min(np.linalg.norm(np.subtract(t, m)) for m in centres) < 0.01
    assert c.get(f"/api/sessions/{sid}").json()["obstacles"] == truth  # nothing stored

    accepted = centres[:2]  # the operator drops one
    cap = c.post(f"/api/sessions/{sid}/capture", json={"obstacles": accepted}).json()
    assert cap["obstacles"] == accepted
    assert c.get(f"/api/sessions/{sid}").json()["obstacles"] == accepted
