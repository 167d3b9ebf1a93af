"""E-stop preempts whatever the worker is doing: a jog, the ramp at the start of a trial, a
capture, with the web thread pool full of requests stuck behind the worker's pipe. The
simulation is paced to the wall clock (``"realtime": true``), so the times are a real arm's."""

import threading
import time

import httpx
import numpy as np
import pytest

# a service; the hold's latency is measured: run alone (`make test`'s second part)
pytestmark = [pytest.mark.slow, pytest.mark.latency]

GOAL = [1.2, 1.8, 1.2, 1.6]
HOLD_WITHIN = 0.15  # s: one poll of the watchdog plus the command in flight, with margin


def realtime_session(service) -> int:
    c = service.client
    sid = c.post("/api/sessions", json={"driver": "sim", "realtime": True}).json()["id"]
    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
    assert c.post(f"/api/sessions/{sid}/capture", json={}).status_code == 200
    return sid


def in_thread(fn) -> tuple[threading.Thread, dict]:
    out = {}

    def run():
        t0 = time.monotonic()
        out["response"] = fn()
        out["seconds"] = time.monotonic() - t0

    th = threading.Thread(target=run)
    th.start()
    return th, out


def estop(service, sid) -> tuple[dict, float]:
    t0 = time.monotonic()
    r = service.client.post(f"/api/sessions/{sid}/estop")
    assert r.status_code == 200, r.text
    return r.json(), time.monotonic() - t0


def test_estop_cuts_a_jog_and_holds_the_pose(service):
    sid = realtime_session(service)
    start = service.client.get(f"/api/sessions/{sid}/limits").json()["start_pulses_ms"]
    th, move = in_thread(
        lambda: service.client.post(
            f"/api/sessions/{sid}/arm/move", json={"pulses": GOAL, "duration": 8}
        )
    )
    time.sleep(1.0)
    body, seconds = estop(service, sid)
    assert body["held"] and body["held_after_s"] <= HOLD_WITHIN and seconds < 0.5, body
    th.join(10)
    r = move["response"]
    assert r.status_code == 409 and move["seconds"] < 2.0, (r.text, move["seconds"])
    held = np.array(r.json()["held"])
    # one eighth of the way: nowhere near the goal, and it stays there
    assert np.max(np.abs(held - GOAL)) > 0.2 and np.max(np.abs(held - start)) < 0.2
    assert (
        service.client.post(
            f"/api/sessions/{sid}/arm/move", json={"pulses": GOAL, "duration": 1}
        ).status_code
        == 409
    )
    assert service.client.post(f"/api/sessions/{sid}/estop/clear").status_code == 200
    r = service.client.post(f"/api/sessions/{sid}/arm/move", json={"pulses": GOAL, "duration": 1})
    assert r.status_code == 200 and np.allclose(r.json()["sent"], GOAL)


def test_estop_does_not_wait_for_a_full_thread_pool(service):
    """40 requests stuck behind a jog on the worker's pipe fill the web thread pool."""
    sid = realtime_session(service)
    th, move = in_thread(
        lambda: service.client.post(
            f"/api/sessions/{sid}/arm/move", json={"pulses": GOAL, "duration": 8}
        )
    )
    time.sleep(0.5)
    stuck = []
    with httpx.Client(base_url=service.url, timeout=60) as other:
        for _ in range(40):
            stuck.append(in_thread(lambda: other.get(f"/api/sessions/{sid}/tracker/suggest")))
        time.sleep(0.5)
        body, seconds = estop(service, sid)
        assert body["held"] and body["held_after_s"] <= HOLD_WITHIN and seconds < 0.5, (
            body,
            seconds,
        )
        th.join(10)
        for t, _ in stuck:
            t.join(60)
    assert move["response"].status_code == 409


def test_estop_in_the_start_ramp_keeps_the_trial_as_incomplete(service):
    sid = realtime_session(service)
    c = service.client
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    service.wait_progress(job["id"], lambda p: p.get("phase") == "ramp")  # the 1.5 s ramp
    time.sleep(0.3)
    body, _ = estop(service, sid)
    assert body["held"] and body["held_after_s"] <= HOLD_WITHIN, body
    done = service.wait_job(job["id"], timeout=10)
    assert done["status"] == "cancelled"
    trials = c.get(f"/api/sessions/{sid}/trials").json()
    assert len(trials) == 1 and not trials[0]["complete"]
    full = c.get(f"/api/sessions/{sid}/trials/0").json()
    assert len(full["controls"]) == 0 and any("start" in s for s in full["lost"])
    assert c.post(f"/api/sessions/{sid}/estop/clear").status_code == 200


def test_estop_cuts_a_capture(service):
    c = service.client
    sid = c.post("/api/sessions", json={"driver": "sim", "realtime": True}).json()["id"]
    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
    th, cap = in_thread(lambda: c.post(f"/api/sessions/{sid}/capture", json={}))
    time.sleep(0.6)
    body, _ = estop(service, sid)
    assert body["held"] and body["held_after_s"] <= HOLD_WITHIN, body
    th.join(10)
    assert cap["response"].status_code == 409 and "held" in cap["response"].json()
    row = c.get(f"/api/sessions/{sid}").json()
    assert row["start_state"] is None and row["estop"]  # nothing stored by the cut capture


@pytest.mark.parametrize("delay", [1.8, 2.5])  # the wait at the start pose, the first move
def test_estop_cuts_a_camera_survey(service, delay):
    """Held, answered with where the arm holds, nothing stored: in a move (the driver refuses
    the next command) as between poses (where the survey looks at its stop flag, which
    e-stop sets too)."""
    c = service.client
    sid = c.post("/api/sessions", json={"driver": "sim", "realtime": True}).json()["id"]
    pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
    th, cut = in_thread(lambda: c.post(f"/api/sessions/{sid}/camera/survey"))
    time.sleep(delay)
    body, _ = estop(service, sid)
    assert body["held"] and body["held_after_s"] <= HOLD_WITHIN, body
    th.join(10)
    assert cut["response"].status_code == 409 and "held" in cut["response"].json()
    assert cut["seconds"] < 4  # not the whole survey (a minute at the wall clock's pace)
    assert c.get(f"/api/sessions/{sid}/camera/pose").json()["source"] == "settings"
    assert not any(
        e["kind"] == "camera_survey" for e in c.get(f"/api/sessions/{sid}/events").json()
    )
