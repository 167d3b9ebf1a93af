"""Bad input gets a clear JSON error and changes nothing stored."""

import sqlite3

import pytest

NAN = float("nan")


def _counts(db):
    with sqlite3.connect(db) as con:
        return {
            t: con.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
            for t in ("sessions", "trials", "jobs")
        }


def _post_raw(client, path, text):
    return client.post(path, content=text, headers={"content-type": "application/json"})


@pytest.fixture(scope="module")
def sid(service):
    """A session with the tracker seeded and start and target captured, no trials yet."""
    return service.ready_session()


@pytest.fixture(scope="module")
def fresh(service):
    """A session nobody has seeded."""
    return service.client.post("/api/sessions", json={"driver": "sim"}).json()["id"]


CASES = [
    # (method, path (with {sid}/{fresh}), json body or raw text, status, words in the message)
    ("get", "/api/sessions/99999", None, 404, "no session"),
    ("get", "/api/jobs/99999", None, 404, "no job"),
    ("get", "/api/sessions/{sid}/trials/42", None, 404, "no trial"),
    ("post", "/api/sessions", {"driver": "ssc32-on-mars"}, 422, "driver"),
    ("post", "/api/sessions", {"task": {"block": "B9"}}, 422, "B2..B6"),
    ("post", "/api/sessions", {"task": {"setup": 3}}, 422, "setup"),
    ("post", "/api/sessions", {"episode": {"horizon": 0}}, 422, "horizon"),
    ("post", "/api/sessions", '{"seed": NaN}', 422, "seed"),
    ("post", "/api/sessions", {"learner": {"policy_maxiter": 0}}, 422, "policy_maxiter"),
    ("post", "/api/sessions", {"learner": {"momentum": 0.9}}, 422, "momentum"),
    ("post", "/api/sessions/{sid}/tracker/seed", {"u": 640, "v": 10}, 409, "outside"),
    ("post", "/api/sessions/{sid}/tracker/seed", {"u": -3, "v": 10}, 409, "outside"),
    ("post", "/api/sessions/{sid}/tracker/seed", {"u": 5, "v": 5}, 409, "not on a block"),
    ("post", "/api/sessions/{sid}/arm/move", {"pulses": [1.5, 1.5, 2.4, 1.5]}, 422, "2.25"),
    ("post", "/api/sessions/{sid}/arm/move", {"pulses": [1.5, 1.5, 0.5, 1.5]}, 422, "0.75"),
    ("post", "/api/sessions/{sid}/arm/move", '{"pulses": [1.5, 1.5, NaN, 1.5]}', 422, "pulses"),
    (
        "post",
        "/api/sessions/{sid}/arm/move",
        '{"pulses": [1.5, 1.5, 1.5, 1.5], "duration": Infinity}',
        422,
        "duration",
    ),
    ("post", "/api/sessions/{sid}/capture", '{"target": [0.1, NaN, 1.0]}', 422, "target"),
    ("post", "/api/sessions/{sid}/jobs", {"kind": "dance"}, 422, "kind"),
    ("post", "/api/sessions/{sid}/jobs", {"kind": "learn", "iterations": 0}, 422, "iterations"),
    ("post", "/api/sessions/{sid}/jobs", {"kind": "learn"}, 409, "random trial first"),
    ("post", "/api/sessions/{fresh}/jobs", {"kind": "random_trial"}, 409, "not seeded"),
    ("post", "/api/sessions/{fresh}/capture", {}, 409, "not seeded"),
    ("patch", "/api/sessions/{sid}/trials/0", {"excluded": "maybe"}, 422, "excluded"),
]


@pytest.mark.parametrize(
    "method,path,body,code,words", CASES, ids=[f"{c[0]} {c[1]} {c[2]}" for c in CASES]
)
def test_bad_input(service, sid, fresh, method, path, body, code, words):
    before = _counts(service.db)
    path = path.format(sid=sid, fresh=fresh)
    c = service.client
    if isinstance(body, str):
        r = _post_raw(c, path, body) if method == "post" else None
    elif body is None:
        r = getattr(c, method)(path)
    else:
        r = c.request(method.upper(), path, json=body)
    assert r.status_code == code, r.text
    assert r.headers["content-type"].startswith("application/json")
    assert words.lower() in r.text.lower()
    assert _counts(service.db) == before


def test_defaults_make_a_working_session(service):
    c = service.client
    r = c.post("/api/sessions", json={})
    assert r.status_code == 201 and r.json()["task"] == {"block": "B2", "setup": 1}
    pixel = c.get(f"/api/sessions/{r.json()['id']}/tracker/suggest")
    assert pixel.status_code == 200 and set(pixel.json()) == {"u", "v"}


def test_conflicts_of_a_running_job_and_of_estop(service, sid):
    c = service.client
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"})
    assert r.status_code == 409 and "random_trial" in r.json()["detail"]
    assert service.wait_job(job["id"])["status"] == "done"

    assert c.post(f"/api/sessions/{sid}/estop").status_code == 200
    before = _counts(service.db)
    r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": 1})
    assert r.status_code == 409 and "e-stop" in r.json()["detail"]
    r = c.post(f"/api/sessions/{sid}/arm/move", json={"pulses": [1.5] * 4})
    assert r.status_code == 409 and "e-stop" in r.json()["detail"]
    assert _counts(service.db) == before
    assert c.get(f"/api/sessions/{sid}").json()["estop"]
    assert c.post(f"/api/sessions/{sid}/estop/clear").status_code == 200
    r = c.post(f"/api/sessions/{sid}/arm/move", json={"pulses": [1.5, 1.5, 1.5, 1.5]})
    assert r.status_code == 200 and r.json()["sent"] == [1.5] * 4
