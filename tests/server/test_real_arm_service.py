"""A real-arm session through the whole service: ``pilco-lab serve --driver lynx --serial
<pty> --camera replay:<frames>`` against the simulated SSC-32 (the real byte protocol on a
pseudo-terminal) and recorded camera frames. The arm stays parked until the operator confirms
the workspace limits; the target is measured by clicking; a trial runs on the board; a board
that goes silent mid-trial leaves an incomplete trial and a failed job."""

import time

import numpy as np
import pytest

from tests.robot.ssc32_double import SimulatedSSC32

from .conftest import Service

# the SSC-32 double answers on a pseudo-terminal within the driver's reply timeout: run
# alone (`make test`'s second part), not beside the suite's learning runs
pytestmark = pytest.mark.realtime


@pytest.fixture(scope="module")
def rig(tmp_path_factory, frames):
    board = SimulatedSSC32()
    root = tmp_path_factory.mktemp("lynx-service")
    service = Service(
        root, ["--driver", "lynx", "--serial", board.port, "--camera", f"replay:{frames[0]}"]
    )
    yield service, board
    service.proc.terminate()
    service.proc.wait(30)
    board.close()


def _moves(board) -> list[np.ndarray]:
    """The four learned servos' targets (ms) of every group move the board received."""
    out = []
    for line in board.log:
        if line.startswith(b"#0P"):
            words = dict(w[1:].split(b"P") for w in line.split()[:-1])
            out.append(np.array([int(words[str(ch).encode()]) for ch in range(4)]) / 1000)
    return out


def test_a_real_arm_session(rig, frames):
    service, board = rig
    c, pixel = service.client, frames[1]
    body = {"task": {"block": "B2", "setup": 1}, "episode": {"kinematic_prior": 0}}
    s = c.post("/api/sessions", json=body).json()  # the prior's survey: the next test
    sid = s["id"]
    assert s["driver"] == "lynx" and not s["limits_confirmed"]

    limits = c.get(f"/api/sessions/{sid}/limits").json()
    assert limits["hardware"]["serial"] == board.port and limits["hardware"]["baud"] == 9600
    assert limits["servo_limits"]["u_min"] == 0.75 and limits["servo_limits"]["u_max"] == 2.25
    for path, body in (
        (f"/api/sessions/{sid}/jobs", {"kind": "random_trial"}),
        (f"/api/sessions/{sid}/arm/move", {"pulses": [1.5] * 4, "duration": 1.0}),
        (f"/api/sessions/{sid}/capture", {}),
    ):
        r = c.post(path, json=body)
        assert r.status_code == 409 and "limits" in r.json()["detail"], (path, r.text)

    r = c.post(f"/api/sessions/{sid}/tracker/seed", json={"u": pixel[0], "v": pixel[1]})
    assert r.status_code == 200, r.text  # the worker is up: connected, but nothing moved
    assert board.log[0] == b"VER\r" and _moves(board) == []
    target = c.post(f"/api/sessions/{sid}/target", json={"u": pixel[0], "v": pixel[1]})
    assert target.status_code == 200 and 0.7 < target.json()["target"][2] < 2.0

    confirm = c.post(f"/api/sessions/{sid}/limits/confirm").json()
    start = np.array(limits["start_pulses_ms"])
    np.testing.assert_allclose(confirm["sent"], start)
    moves = _moves(board)
    steps = np.abs(np.diff(np.vstack([limits["rest_pulses_ms"], *moves]), axis=0))
    assert len(moves) >= 3 and steps.max() <= limits["servo_limits"]["max_step"] + 1e-3
    np.testing.assert_allclose(moves[-1], start, atol=1e-3)

    cap = c.post(f"/api/sessions/{sid}/capture", json={}).json()
    assert cap["target"] == target.json()["target"] and cap["obstacles"] == []
    # the replayed frames show the block in one place: the two measurements agree to noise
    assert np.linalg.norm(np.array(cap["start_state"]) - cap["target"]) < 0.01

    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(job["id"])["status"] == "done"
    trial = c.get(f"/api/sessions/{sid}/trials/0").json()
    assert trial["complete"] and len(trial["controls"]) == 10 and len(trial["states"]) == 11
    assert trial["distance_cm"] is None and trial["collisions"] is None  # no ground truth
    sent = np.array(trial["controls"])
    np.testing.assert_allclose(_moves(board)[-len(sent) :], sent, atol=6e-4)  # 1 us rounding

    # The board goes silent in the middle of the next trial.
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    service.wait_progress(job["id"], lambda p: p.get("phase") == "trial" and p.get("step", 0) >= 3)
    board.drop = True
    done = service.wait_job(job["id"])
    assert done["status"] == "failed" and "stopped answering" in done["error"]
    trial = c.get(f"/api/sessions/{sid}/trials/1").json()
    assert not trial["complete"] and 3 <= len(trial["controls"]) < 10
    assert any("driver error" in line for line in trial["lost"])
    board.drop = False
    time.sleep(0.1)


def test_the_kinematic_prior_needs_a_survey_and_a_block_that_stays_put_fails_it(rig, frames):
    """A real session with the kinematic prior (the default) cannot capture before a survey
    has measured the camera's pose. The replayed frames show the block in one place whatever
    the arm does, so the survey ends as soon as six poses show it, and stores nothing."""
    service, board = rig
    c, pixel = service.client, frames[1]
    sid = c.post("/api/sessions", json={"task": {"block": "B2", "setup": 1}}).json()["id"]
    r = c.post(f"/api/sessions/{sid}/camera/survey")
    assert r.status_code == 409 and "limits" in r.json()["detail"]
    assert c.post(f"/api/sessions/{sid}/tracker/seed", json=dict(zip("uv", pixel))).is_success
    assert c.post(f"/api/sessions/{sid}/target", json=dict(zip("uv", pixel))).is_success
    assert c.post(f"/api/sessions/{sid}/limits/confirm").is_success
    r = c.post(f"/api/sessions/{sid}/capture", json={})
    assert r.status_code == 409 and "survey the camera" in r.json()["detail"]
    before = len(_moves(board))
    r = c.post(f"/api/sessions/{sid}/camera/survey")
    assert r.status_code == 409 and "does not follow the arm" in r.json()["detail"], r.text
    assert len(_moves(board)) > before  # the arm did move through the survey's first poses
    assert c.get(f"/api/sessions/{sid}/camera/pose").json()["source"] == "settings"
    assert c.post(f"/api/sessions/{sid}/capture", json={}).status_code == 409


def test_calibration_is_edited_through_the_api_and_snapshotted(rig):
    service, board = rig
    c = service.client
    cal = c.get("/api/calibration").json()
    assert cal["channels"] == [0, 1, 2, 3]
    bad = c.put("/api/calibration", json={**cal, "centre_offsets_us": [0, 0, 150, 0]})
    assert bad.status_code == 422
    cal["centre_offsets_us"] = [10, 0, -20, 0]
    assert c.put("/api/calibration", json=cal).status_code == 200
    assert (service.root / "calibration" / "lynx.json").exists()
    sid = c.post("/api/sessions", json={"driver": "lynx"}).json()["id"]
    limits = c.get(f"/api/sessions/{sid}/limits").json()
    assert limits["hardware"]["calibration"]["centre_offsets_us"] == [10, 0, -20, 0]
    sim = c.post("/api/sessions", json={"driver": "sim"}).json()
    assert (
        sim["limits_confirmed"]
        and c.get(f"/api/sessions/{sim['id']}/limits").json()["hardware"] is None
    )


def test_a_wrong_port_is_a_clear_error(rig):
    service, _ = rig
    c = service.client
    sid = c.post("/api/sessions", json={"hardware": {"serial": "/dev/ttyNOPE"}}).json()["id"]
    r = c.post(f"/api/sessions/{sid}/tracker/seed", json={"u": 10, "v": 10})
    assert r.status_code == 503 and "cannot open the SSC-32 port /dev/ttyNOPE" in r.text


def _ready_real_session(c, pixel, **capture) -> int:
    """Captured without a survey: the replayed frames cannot give one (the paper's learner)."""
    body = {"task": {"block": "B2", "setup": 1}, "episode": {"kinematic_prior": 0}}
    sid = c.post("/api/sessions", json=body).json()["id"]
    assert c.post(
        f"/api/sessions/{sid}/tracker/seed", json={"u": pixel[0], "v": pixel[1]}
    ).is_success
    assert c.post(f"/api/sessions/{sid}/target", json={"u": pixel[0], "v": pixel[1]}).is_success
    assert c.post(f"/api/sessions/{sid}/limits/confirm").is_success
    assert c.post(f"/api/sessions/{sid}/capture", json=capture).is_success
    return sid


def test_a_risky_policy_trial_is_refused_unless_the_risk_is_accepted(rig, frames):
    """A tower block where the block is (the replayed frames do not move it): the forecast
    says every trial enters it. A test run is refused with the forecast and nothing stored; a
    learning iteration is refused by its worker after the search; the same policy then runs
    when the request accepts the risk, without a new search, and the job's next iteration,
    a policy nobody was shown, is refused again."""
    service, _ = rig
    c, pixel = service.client, frames[1]
    first = _ready_real_session(c, pixel)
    x0 = c.get(f"/api/sessions/{first}").json()["start_state"]
    sid = _ready_real_session(c, pixel, obstacles=[x0])
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(job["id"])["status"] == "done"

    forecast = c.get(f"/api/sessions/{sid}/forecast").json()
    assert forecast["collision_probability"] > 0.9 and forecast["max_collision_risk"] == 0.1
    jobs = len(c.get(f"/api/sessions/{sid}/jobs").json())
    r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "test"})
    assert r.status_code == 409 and r.json()["forecast"]["collision_probability"] > 0.9
    assert len(c.get(f"/api/sessions/{sid}/jobs").json()) == jobs  # nothing stored

    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "learn"}).json()
    done = service.wait_job(job["id"])
    assert done["status"] == "failed" and done["error"].startswith("refused")
    assert done["progress"]["forecast"]["collision_probability"] > 0.1
    assert len(c.get(f"/api/sessions/{sid}/trials").json()) == 1  # the random trial only
    pending = c.get(f"/api/sessions/{sid}/forecast").json()
    assert pending["pending"] and pending["cost"] == done["progress"]["forecast"]["cost"]
    r = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "learn"})
    assert r.status_code == 409 and r.json()["forecast"]["pending"]

    # Accepting covers the policy shown, not the next iteration's new one: refused again.
    job = c.post(
        f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": 2, "accept_risk": True}
    ).json()
    done = service.wait_job(job["id"])
    assert done["status"] == "failed" and done["error"].startswith("refused")
    trials = c.get(f"/api/sessions/{sid}/trials").json()
    assert [t["kind"] for t in trials] == ["random", "policy"]
    assert trials[1]["forecast"]["cost"] == pending["cost"]  # the refused policy, not searched
    again = c.get(f"/api/sessions/{sid}/forecast").json()
    assert again["pending"] and again["cost"] != pending["cost"]
