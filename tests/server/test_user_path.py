"""The operator's whole path through the HTTP API with the simulated arm, in a real uvicorn
process with a real SQLite file."""

import sqlite3
import threading

import numpy as np


def test_whole_session_over_http(service):
    c = service.client
    assert c.get("/api/health").json()["status"] == "ok"
    r = c.post(
        "/api/sessions", json={"driver": "sim", "task": {"block": "B2", "setup": 1}, "seed": 0}
    )
    assert r.status_code == 201
    sid = r.json()["id"]
    assert c.get(f"/api/sessions/{sid}").json()["task"] == {"block": "B2", "setup": 1}

    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert set(pixel) == {"u", "v"}
    seed = c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).json()
    assert len(seed["position"]) == 3 and 0.7 < seed["position"][2] < 2.0
    assert seed["pixels"] > 50 and len(seed["outline"]) >= 4
    jpeg = c.get(f"/api/sessions/{sid}/camera/latest.jpg")
    assert jpeg.headers["content-type"] == "image/jpeg" and jpeg.content[:2] == b"\xff\xd8"

    cap = c.post(f"/api/sessions/{sid}/capture", json={}).json()
    assert np.linalg.norm(np.subtract(cap["start_state"], cap["target"])) > 0.05

    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert job["status"] in ("queued", "running")
    assert service.wait_job(job["id"])["status"] == "done"

    # several clients read while the worker learns: the web process stays responsive
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": 2}).json()
    failures, reads = [], []

    def reader():
        import httpx

        with httpx.Client(base_url=service.url, timeout=30) as rc:
            while not done.is_set():
                for path in (
                    f"/api/jobs/{job['id']}",
                    f"/api/sessions/{sid}/trials",
                    f"/api/sessions/{sid}",
                ):
                    r = rc.get(path)
                    reads.append(r.elapsed.total_seconds())
                    if r.status_code != 200:
                        failures.append((path, r.status_code))

    done = threading.Event()
    threads = [threading.Thread(target=reader) for _ in range(3)]
    for t in threads:
        t.start()
    finished = service.wait_job(job["id"])
    done.set()
    for t in threads:
        t.join()
    assert finished["status"] == "done", finished["error"]
    assert not failures and len(reads) > 20

    trials = c.get(f"/api/sessions/{sid}/trials").json()
    assert [t["index"] for t in trials] == [0, 1, 2]
    assert [t["kind"] for t in trials] == ["random", "policy", "policy"]
    for t in trials:
        assert {"index", "kind", "distance_cm", "collisions", "deposit"} <= set(t)
        assert t["distance_cm"] > 0 and t["complete"]
    full = c.get(f"/api/sessions/{sid}/trials/1").json()
    assert len(full["states"]) == 11 and len(full["controls"]) == 10
    assert np.all(np.diff(full["control_times"]) > 0)
    preds = c.get(f"/api/sessions/{sid}/predictions").json()
    assert [p["trial_index"] for p in preds] == [1, 2]
    assert np.shape(preds[0]["means"]) == (10, 3) and np.shape(preds[0]["covs"]) == (10, 3, 3)
    assert np.isclose(sum(preds[1]["costs"]), trials[2]["predicted_cost"])
    told = finished["progress"]["forecast"]  # the last iteration's, before its trial
    assert np.isclose(told["cost"], trials[2]["predicted_cost"])
    assert told["max_collision_risk"] is None  # the simulation runs what it forecasts
    assert trials[2]["forecast"]["collision_probability"] == told["collision_probability"]
    assert all(0 <= t["coverage"] <= 1 for t in trials[1:]) and trials[0]["coverage"] is None
    now = c.get(f"/api/sessions/{sid}/forecast").json()  # the policy a test run would use
    lo, hi = now["distance_interval_cm"]
    assert 0 <= lo <= now["distance_cm"] <= hi and 0 <= now["collision_probability"] <= 1
    assert len(now["step_collision"]) == 10 and not now["pending"]
    models = c.get(f"/api/sessions/{sid}/models").json()
    usable = []  # the transitions with both ends tracked: what the model is fitted on
    for i in (0, 1):
        st = np.array(c.get(f"/api/sessions/{sid}/trials/{i}").json()["states"], dtype=float)
        ok = np.all(np.isfinite(st), 1)
        usable.append(int(np.sum(ok[:-1] & ok[1:])))
    assert usable[1] >= 8  # the first policy trial kept the block in view
    assert [m["n"] for m in models] == [usable[0], usable[0] + usable[1]]
    policies = c.get(f"/api/sessions/{sid}/policies").json()
    assert len(policies) == 2 and len(policies[0]["history"]) > 1

    # the same, straight from the SQLite file
    with sqlite3.connect(service.db) as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        rows = con.execute(
            "SELECT kind, json_array_length(states) FROM trials WHERE "
            'session_id = ? ORDER BY "index"',
            (sid,),
        ).fetchall()
        assert rows == [("random", 11), ("policy", 11), ("policy", 11)]
        assert (
            con.execute("SELECT count(*) FROM predictions WHERE session_id = ?", (sid,)).fetchone()[
                0
            ]
            == 2
        )

    # exclude, never delete
    r = c.patch(f"/api/sessions/{sid}/trials/2", json={"excluded": True})
    assert r.status_code == 200 and r.json()["excluded"]
    assert len(c.get(f"/api/sessions/{sid}/trials").json()) == 3
