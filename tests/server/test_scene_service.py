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
    # the operator's order: detect at the start pose, then capture (in setup 2 the block
    # starts resting on the table beside the tower, and is not one of the tower's blocks)
    found = c.post(f"/api/sessions/{sid}/obstacles/detect").json()
    assert not c.get(f"/api/sessions/{sid}").json()["obstacles"]  # nothing stored
    truth = c.post(f"/api/sessions/{sid}/capture", json={}).json()["obstacles"]  # the sim's
    assert len(found["obstacles"]) == 3 and np.shape(found["obstacles"][0]["cov"]) == (3, 3)
    assert found["held"] is not None  # the held block, left out
    centres = [o["center"] for o in found["obstacles"]]
    for t in truth:
        assert min(np.linalg.norm(np.subtract(t, m)) for m in centres) < 0.01
    assert c.get(f"/api/sessions/{sid}").json()["obstacles"] == truth

    accepted = centres[:2]  # the operator drops one
    cap = c.post(f"/api/sessions/{sid}/capture", json={"obstacles": accepted}).json()
    assert cap["obstacles"] == accepted
    assert c.get(f"/api/sessions/{sid}").json()["obstacles"] == accepted
