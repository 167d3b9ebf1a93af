"""Transfer to the next block, export and import, live updates, the MJPEG stream."""

import json

import httpx
import numpy as np
import pytest
from websockets.sync.client import connect

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign


@pytest.fixture(scope="module")
def learned(service):
    """B2 with a random trial and one learning iteration."""
    c = service.client
    sid = service.ready_session(seed=4)
    for body in ({"kind": "random_trial"}, {"kind": "learn", "iterations": 1}):
        job = c.post(f"/api/sessions/{sid}/jobs", json=body).json()
        assert service.wait_job(job["id"])["status"] == "done"
    return sid


def test_transfer_reuses_data_model_and_policy(service, learned):
    c = service.client
    r = c.post(f"/api/sessions/{learned}/transfer", json={})
    assert r.status_code == 201, r.text
    new = r.json()
    assert new["task"] == {"block": "B3", "setup": 1} and new["parent_id"] == learned
    assert new["trials"] == 0
    pixel = c.get(f"/api/sessions/{new['id']}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{new['id']}/tracker/seed", json=pixel).status_code == 200
    assert c.post(f"/api/sessions/{new['id']}/capture", json={}).status_code == 200
    # no random trial needed: the model learns from B2's transitions at once
    job = c.post(f"/api/sessions/{new['id']}/jobs", json={"kind": "learn", "iterations": 1})
    assert job.status_code == 201, job.text
    assert service.wait_job(job.json()["id"])["status"] == "done"
    points = 0
    for t in c.get(f"/api/sessions/{learned}/trials").json():
        states = c.get(f"/api/sessions/{learned}/trials/{t['index']}").json()["states"]
        points += sum(a[0] is not None and b[0] is not None for a, b in zip(states, states[1:]))
    assert points >= 10
    assert [m["n"] for m in c.get(f"/api/sessions/{new['id']}/models").json()] == [points]
    trials = c.get(f"/api/sessions/{new['id']}/trials").json()
    assert [t["kind"] for t in trials] == ["policy"]


def test_export_and_import_round_trip(service, learned, tmp_path_factory):
    from .conftest import Service

    doc = service.client.get(f"/api/sessions/{learned}/export").json()
    assert doc["format"] == "pilco-lab-session" and len(doc["trials"]) == 2
    assert json.loads(json.dumps(doc)) == doc  # plain JSON a script can read back
    other = Service(tmp_path_factory.mktemp("other"))
    try:
        r = other.client.post("/api/sessions/import", json=doc)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        a = service.client.get(f"/api/sessions/{learned}/trials/1").json()
        b = other.client.get(f"/api/sessions/{sid}/trials/1").json()
        for key in ("states", "controls", "wanted", "state_times", "distance_cm", "kind"):
            assert a[key] == b[key]
        assert len(a["wanted"]) == len(a["controls"])
        assert (
            other.client.get(f"/api/sessions/{sid}/predictions").json()
            == service.client.get(f"/api/sessions/{learned}/predictions").json()
        )
        bad = other.client.post("/api/sessions/import", json={**doc, "format": "zip"})
        assert bad.status_code == 422
        assert len(other.client.get("/api/sessions").json()) == 1
    finally:
        other.close()


def test_live_updates_over_websocket(service):
    sid = service.ready_session(seed=5)
    url = service.url.replace("http", "ws") + f"/api/sessions/{sid}/ws"
    with connect(url, open_timeout=10) as ws:
        job = service.client.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"})
        seen = []
        while not any(m.get("kind") == "trial" for m in seen):
            seen.append(json.loads(ws.recv(timeout=60)))
    kinds = {m.get("kind") for m in seen if m["type"] == "event"}
    assert {"tracker", "capture", "job", "trial"} <= kinds
    steps = [m["step"] for m in seen if m["type"] == "progress" and m.get("phase") == "trial"]
    assert steps and steps == sorted(steps)
    trial = next(m for m in seen if m.get("kind") == "trial")
    assert trial["index"] == 0 and trial["trial_kind"] == "random"
    assert service.wait_job(job.json()["id"])["status"] == "done"


def test_mjpeg_stream_gives_jpeg_frames(service, learned):
    with httpx.stream(
        "GET", f"{service.url}/api/sessions/{learned}/camera/stream", timeout=10
    ) as r:
        assert r.headers["content-type"].startswith("multipart/x-mixed-replace")
        buf = b""
        for chunk in r.iter_bytes():
            buf += chunk
            if buf.count(b"\xff\xd9") >= 1:
                break
    start = buf.index(b"\xff\xd8")
    assert b"Content-Type: image/jpeg" in buf[:start]
    import cv2

    img = cv2.imdecode(np.frombuffer(buf[start : buf.index(b"\xff\xd9") + 2], np.uint8), 1)
    assert img.shape == (480, 640, 3)
