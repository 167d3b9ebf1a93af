"""A session's learner budgets (``learner`` of the session, else the service's
``PILCO_LEARNER__*``, else the learner's defaults) reach its policy search: the stored search
history has one J per L-BFGS iteration, so its length is bounded by the budget."""

import pytest

from .conftest import QUICK

pytestmark = pytest.mark.slow  # a service and a learning run


def _learn_once(service, sid: int) -> list[float]:
    c = service.client
    for body in ({"kind": "random_trial"}, {"kind": "learn", "iterations": 1}):
        job = c.post(f"/api/sessions/{sid}/jobs", json=body).json()
        assert service.wait_job(job["id"])["status"] == "done"
    return c.get(f"/api/sessions/{sid}/policies").json()[-1]["history"]


def test_the_session_budget_wins_over_the_service_default(service):
    sid = service.ready_session(seed=11, learner={"policy_maxiter": 2})
    config = service.client.get(f"/api/sessions/{sid}/export").json()["session"]["config"]
    assert config["learner"] == QUICK | {"policy_maxiter": 2}  # snapshotted with the session
    history = _learn_once(service, sid)
    assert 2 <= len(history) <= 3  # J before and after each of at most 2 iterations


def test_the_service_default_reaches_a_session_that_sets_none(service):
    sid = service.ready_session(seed=12)
    config = service.client.get(f"/api/sessions/{sid}/export").json()["session"]["config"]
    assert config["learner"] == QUICK
    history = _learn_once(service, sid)
    assert 2 <= len(history) <= QUICK["policy_maxiter"] + 1
