"""A refused request stores nothing; a session is deleted whole; a bad archive is refused whole,
a real arm's archive opens no hardware; bodies are limited."""

import copy
import json
import sqlite3

import pytest

from tests.web.test_security import fingerprint


def rows(db, sql):
    with sqlite3.connect(db) as conn:
        return conn.execute(sql).fetchall()


@pytest.fixture(scope="module")
def learned(service):
    """A session with a random trial, and its archive."""
    c = service.client
    sid = service.ready_session(seed=2)
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(job["id"])["status"] == "done"
    return sid, c.get(f"/api/sessions/{sid}/export").json()


def test_delete_takes_everything_the_session_owns(service, learned):
    c = service.client
    sid, doc = learned
    copy_id = c.post("/api/sessions/import", json=doc).json()["id"]
    child = c.post(f"/api/sessions/{copy_id}/transfer", json={}).json()["id"]
    before = fingerprint(service.db)
    r = c.delete(f"/api/sessions/{copy_id}")
    assert r.status_code == 409 and str(child) in r.json()["detail"]
    assert fingerprint(service.db) == before
    assert c.delete(f"/api/sessions/{child}").status_code == 204
    assert c.delete(f"/api/sessions/{copy_id}").status_code == 204
    for table in ("trials", "events", "jobs", "predictions", "model_snapshots", "policy_snapshots"):
        assert rows(
            service.db, f"SELECT count(*) FROM {table} WHERE session_id IN ({copy_id}, {child})"
        ) == [(0,)], table
    assert c.get(f"/api/sessions/{copy_id}").status_code == 404
    assert c.get(f"/api/sessions/{sid}/trials").json()  # the original keeps its trials


def test_delete_refused_while_a_job_runs(service):
    c = service.client
    sid = service.ready_session(seed=5)
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    r = c.delete(f"/api/sessions/{sid}")
    assert r.status_code == 409
    service.wait_job(job["id"])
    assert c.delete(f"/api/sessions/{sid}").status_code == 204


def test_limits_confirm_without_a_board_stores_nothing(service):
    c = service.client
    sid = c.post(
        "/api/sessions",
        json={
            "driver": "lynx",
            "hardware": {"serial": "/dev/pilco-no-such-port", "camera": "openni"},
        },
    ).json()["id"]
    before = fingerprint(service.db)
    r = c.post(f"/api/sessions/{sid}/limits/confirm")
    assert r.status_code == 503, r.text
    assert fingerprint(service.db) == before
    assert not c.get(f"/api/sessions/{sid}").json()["limits_confirmed"]


def _broken(doc, path, value):
    bad = copy.deepcopy(doc)
    *keys, last = path
    target = bad
    for k in keys:
        target = target[k]
    if value is KeyError:
        del target[last]
    else:
        target[last] = value
    return bad


BAD = [
    ("string arrays", ("trials", 0, "states"), [["a", "b", "c"]]),
    ("block 99", ("session", "block"), 99),
    ("seed -5", ("session", "seed"), -5),
    ("setup 3", ("session", "setup"), 3),
    ("an id", ("session", "id"), 1),
    ("a parent", ("session", "parent_id"), 12345),
    ("a trial id", ("trials", 0, "id"), 1),
    ("short controls", ("trials", 0, "controls"), [[1.5, 1.5, 1.5]]),
    ("a bad kind", ("trials", 0, "kind"), "dance"),
    ("a bad sim setting", ("session", "config", "sim"), {"timestep": "fast"}),
    ("a job status", ("jobs", 0, "status"), "exploded"),
]


@pytest.mark.parametrize("what,path,value", BAD, ids=[b[0] for b in BAD])
def test_bad_archives_are_refused_whole(service, learned, what, path, value):
    _, doc = learned
    before = fingerprint(service.db)
    r = service.client.post("/api/sessions/import", json=_broken(doc, path, value))
    assert r.status_code == 422, (what, r.text)
    assert fingerprint(service.db) == before


def test_archives_with_duplicate_trials_or_infinity_are_refused(service, learned):
    _, doc = learned
    before = fingerprint(service.db)
    twice = copy.deepcopy(doc)
    twice["trials"].append(copy.deepcopy(twice["trials"][0]))
    assert service.client.post("/api/sessions/import", json=twice).status_code == 422
    text = json.dumps(doc).replace(
        '"cost": ' + json.dumps(doc["trials"][0]["cost"]), '"cost": Infinity', 1
    )
    assert "Infinity" in text
    r = service.client.post(
        "/api/sessions/import", content=text, headers={"content-type": "application/json"}
    )
    assert r.status_code == 422, r.text
    assert fingerprint(service.db) == before


def test_an_imported_session_reads_and_exports_again(service, learned):
    _, doc = learned
    naive = copy.deepcopy(doc)
    for e in naive["events"]:
        e["time"] = e["time"].replace("Z", "").split("+")[0]  # no timezone: taken as UTC
    r = service.client.post("/api/sessions/import", json=naive)
    assert r.status_code == 201, r.text
    new = r.json()["id"]
    assert service.client.get(f"/api/sessions/{new}/trials/0").status_code == 200
    again = service.client.get(f"/api/sessions/{new}/export").json()
    assert again["trials"][0]["states"] == doc["trials"][0]["states"]


def test_an_imported_real_session_opens_no_hardware_until_confirmed(service, learned):
    c = service.client
    _, doc = learned
    real = copy.deepcopy(doc)
    real["session"]["driver"] = "lynx"
    real["session"]["config"]["hardware"] = {"serial": "/dev/ttyUSB7", "camera": "openni"}
    r = c.post("/api/sessions/import", json=real)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    for method, path in (("get", "camera/latest.jpg"), ("post", "limits/confirm")):
        r = c.request(method.upper(), f"/api/sessions/{sid}/{path}")
        assert r.status_code == 409 and "hardware" in r.json()["detail"], r.text
    assert not c.get(f"/api/sessions/{sid}").json()["worker"]
    r = c.post(f"/api/sessions/{sid}/hardware", json={"serial": "/dev/pilco-no-such-port"})
    assert r.status_code == 200
    r = c.get(f"/api/sessions/{sid}/camera/latest.jpg")
    assert r.status_code == 503 and "pilco-no-such-port" in r.json()["detail"]


def test_bodies_are_limited(service, learned):
    _, doc = learned
    big = copy.deepcopy(doc)
    big["events"].append(
        {"time": doc["events"][0]["time"], "kind": "note", "payload": {"text": "x" * (300 << 20)}}
    )
    before = fingerprint(service.db)
    r = service.client.post("/api/sessions/import", json=big)
    assert r.status_code == 413
    r = service.client.post("/api/sessions", json={"name": "x" * (2 << 20)})
    assert r.status_code == 413
    assert fingerprint(service.db) == before
