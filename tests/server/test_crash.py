"""Kill the worker (SIGKILL) in the middle of a trial and of a policy optimisation: the job is
marked interrupted, every committed trial is kept, and resume continues from the last committed
trial with the same learner state."""

import os
import signal

import numpy as np
import pytest

from .test_service_crash import wait_gone

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign


def _tracked_steps(trial) -> int:
    states = np.array([[np.nan] * 3 if x is None else x for x in trial["states"]], float)
    ok = np.all(np.isfinite(states), 1)
    return int(np.sum(ok[:-1] & ok[1:]))


def _kill_worker(service, sid):
    pid = service.client.get(f"/api/sessions/{sid}").json()["worker_pid"]
    assert pid
    os.kill(pid, signal.SIGKILL)
    return pid


@pytest.mark.parametrize("where", ["trial", "policy"])
def test_killed_worker_loses_nothing_and_resumes(service, where):
    c = service.client
    sid = service.ready_session(seed=3)
    first = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(first["id"])["status"] == "done"
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": 3}).json()
    # let one learning iteration commit its trial, then kill in the second iteration
    service.wait_progress(job["id"], lambda p: p.get("iteration") == 1)
    if where == "trial":
        service.wait_progress(
            job["id"],
            lambda p: (
                p.get("phase") == "trial" and p.get("step", 0) >= 3 and p.get("iteration") == 1
            ),
        )
    else:
        service.wait_progress(
            job["id"],
            lambda p: p.get("phase") == "policy" and p.get("optimisation_iteration", 0) >= 2,
        )
    before = c.get(f"/api/sessions/{sid}/trials").json()
    pid = _kill_worker(service, sid)
    assert wait_gone(pid, 10)
    view = c.get(f"/api/sessions/{sid}").json()  # the first read after the death says it
    assert view["job"] is None and not view["worker"], view
    dead = service.wait_job(job["id"], timeout=30)
    assert dead["status"] == "interrupted"
    after = c.get(f"/api/sessions/{sid}/trials").json()
    assert [t["index"] for t in after] == [0, 1] and after[:2] == before[:2]
    assert all(t["complete"] for t in after)

    resumed = c.post(f"/api/sessions/{sid}/resume")
    assert resumed.status_code == 201, resumed.text
    assert resumed.json()["params"]["iterations"] == 2
    done = service.wait_job(resumed.json()["id"])
    assert done["status"] == "done", done["error"]
    trials = c.get(f"/api/sessions/{sid}/trials").json()
    assert [t["index"] for t in trials] == [0, 1, 2, 3]
    models = c.get(f"/api/sessions/{sid}/models").json()
    # the resumed learner had every trial: each model fits every step of the trials before it
    # whose two states were tracked (a lost state leaves out the steps into and out of it)
    steps = [_tracked_steps(c.get(f"/api/sessions/{sid}/trials/{i}").json()) for i in range(3)]
    assert [m["n"] for m in models] == list(np.cumsum(steps))
    assert sum(steps) >= 26
    assert c.post(f"/api/sessions/{sid}/resume").status_code == 409
