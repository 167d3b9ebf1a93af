"""Stop, cancel and e-stop while jobs run."""

import pytest

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign


def test_stop_ends_the_trial_and_keeps_it(service):
    c = service.client
    sid = service.ready_session(seed=6)
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    service.wait_progress(job["id"], lambda p: p.get("phase") == "trial")
    assert c.post(f"/api/sessions/{sid}/stop").status_code == 200
    done = service.wait_job(job["id"], timeout=30)
    trials = c.get(f"/api/sessions/{sid}/trials").json()
    if done["status"] == "cancelled":  # stopped mid-trial: kept, marked incomplete
        assert len(trials) == 1 and not trials[0]["complete"]
        full = c.get(f"/api/sessions/{sid}/trials/0").json()
        assert len(full["states"]) == len(full["controls"]) + 1 < 11
    else:  # the trial had already ended
        assert done["status"] == "done" and trials[0]["complete"]


def test_cancel_during_policy_search(service):
    c = service.client
    # the learner's default search (150 L-BFGS iterations), long enough to be cancelled in
    sid = service.ready_session(seed=7, learner={"policy_maxiter": 150})
    first = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(first["id"])["status"] == "done"
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": 3}).json()
    service.wait_progress(job["id"], lambda p: p.get("phase") == "policy")
    r = c.post(f"/api/jobs/{job['id']}/cancel")
    assert r.status_code == 200
    assert service.wait_job(job["id"], timeout=60)["status"] == "cancelled"
    assert len(c.get(f"/api/sessions/{sid}/trials").json()) == 1  # nothing half-written
    assert c.post(f"/api/jobs/{job['id']}/cancel").status_code == 409
    again = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": 1})
    assert again.status_code == 201
    assert service.wait_job(again.json()["id"])["status"] == "done"


def test_estop_mid_job_holds_and_refuses(service):
    c = service.client
    sid = service.ready_session(seed=8)
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    service.wait_progress(job["id"], lambda p: p.get("phase") == "trial")
    assert c.post(f"/api/sessions/{sid}/estop").status_code == 200
    assert service.wait_job(job["id"], timeout=30)["status"] in ("cancelled", "done")
    r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"})
    assert r.status_code == 409 and "e-stop" in r.json()["detail"]
    events = [e["kind"] for e in c.get(f"/api/sessions/{sid}/events").json()]
    assert "estop" in events
    assert c.post(f"/api/sessions/{sid}/estop/clear").status_code == 200
    r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"})
    assert r.status_code == 201
    assert service.wait_job(r.json()["id"])["status"] == "done"
