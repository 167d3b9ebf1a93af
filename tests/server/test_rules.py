"""The session's rules (server/rules.py): each refusal where the operator's path meets it, and
the API answering with the same reason the session's ``blocked`` shows."""

import pytest

from server.rules import Action, Facts, blocked, reasons

READY = Facts(
    estop=False,
    job=None,
    real=False,
    limits_confirmed=True,
    seeded=True,
    target=True,
    captured=True,
    has_data=True,
    last_job_interrupted=True,
)


@pytest.mark.parametrize(
    "change,action,words",
    [
        ({"estop": True}, Action.learn, "e-stop"),
        ({"estop": True}, Action.move, "e-stop"),
        ({"estop": True}, Action.resume, "e-stop"),
        ({"job": "job 3 (learn) is running"}, Action.capture, "job 3"),
        ({"real": True, "limits_confirmed": False}, Action.move, "limits"),
        ({"real": True, "target": False, "seeded": False}, Action.capture, "measure the target"),
        ({"seeded": False}, Action.capture, "not seeded"),
        ({"seeded": False}, Action.survey, "not seeded"),
        ({"estop": True}, Action.survey, "e-stop"),
        ({"real": True, "limits_confirmed": False}, Action.survey, "limits"),
        ({"needs_survey": True}, Action.capture, "survey the camera"),
        ({"captured": False}, Action.random_trial, "capture"),
        ({"has_data": False}, Action.learn, "random trial first"),
        ({"has_data": False}, Action.transfer, "no trials"),
        ({"top_block": True}, Action.transfer, "top"),
        ({"last_job_interrupted": False}, Action.resume, "nothing to resume"),
    ],
)
def test_each_refusal(change, action, words):
    assert blocked(action, READY) is None
    reason = blocked(action, Facts(**{**READY.__dict__, **change}))
    assert reason is not None and words in reason


def test_confirming_the_limits_is_what_an_unconfirmed_arm_may_do():
    f = Facts(**{**READY.__dict__, "real": True, "limits_confirmed": False})
    assert blocked(Action.confirm_limits, f) is None
    assert reasons(f)["capture"] and reasons(f)["move"]


def test_the_api_refuses_with_the_reason_the_session_shows(service):
    c = service.client
    sid = c.post("/api/sessions", json={}).json()["id"]
    shown = c.get(f"/api/sessions/{sid}").json()["blocked"]
    r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"})
    assert r.status_code == 409 and r.json()["detail"] == shown["random_trial"]
    r = c.post(f"/api/sessions/{sid}/capture", json={})
    assert r.status_code == 409 and r.json()["detail"] == shown["capture"]
