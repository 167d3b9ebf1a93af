"""The dashboard on a real-arm session (the simulated SSC-32 behind a pseudo-terminal and
replayed camera frames): the limits panel before the first move, the target measured by a
click, the tracker seeded by a click, the capture."""

import pytest
from playwright.sync_api import expect

from tests.robot.ssc32_double import SimulatedSSC32
from tests.server.conftest import Service

from .conftest import shot


@pytest.fixture(scope="module")
def rig(tmp_path_factory, frames):
    board = SimulatedSSC32()
    s = Service(
        tmp_path_factory.mktemp("web-lynx"),
        ["--driver", "lynx", "--serial", board.port, "--camera", f"replay:{frames[0]}"],
    )
    yield s, board
    s.close()
    board.close()


def _click(page, u, v):
    # the image in the middle of the window, clear of the sticky header
    page.evaluate("document.getElementById('camera').scrollIntoView({block: 'center'})")
    box = page.locator("#camera").bounding_box()
    page.mouse.click(box["x"] + u * box["width"] / 640, box["y"] + v * box["height"] / 480)


def test_real_arm_path_in_the_browser(rig, frames, page):
    service, board = rig
    (u, v) = frames[1]
    page.goto(service.url + "/")
    page.select_option("select[name=driver]", "lynx")
    page.select_option("select[name=prior]", "paper")  # the replayed frames cannot survey
    page.click("#create")
    expect(page.locator("#limits-panel")).to_be_visible(timeout=30_000)
    expect(page.locator("#limits-text")).to_contain_text(
        f"SSC-32 on {board.port} at 9600 baud", timeout=30_000
    )
    expect(page.locator("#limits-text")).to_contain_text("0.75-2.25 ms, at most 0.3 ms")
    expect(page.locator("#capture")).to_be_disabled()
    expect(page.locator("#reason")).to_contain_text("confirm the workspace limits")
    shot(page, "lynx-1-limits")
    page.click("#confirm-limits")
    expect(page.locator("#limits-panel")).to_be_hidden(timeout=60_000)
    assert any(line.startswith(b"#0P") for line in board.log)  # it moved only now

    page.wait_for_function("document.getElementById('camera').naturalWidth > 0", timeout=60_000)
    expect(page.locator("#reason")).to_contain_text("measure the target")
    page.click("#target-mode")
    _click(page, u, v)
    expect(page.locator("#tracker-status")).to_contain_text("target measured", timeout=30_000)
    _click(page, u, v)
    expect(page.locator("#tracker-status")).to_contain_text("tracking", timeout=30_000)
    expect(page.locator("#capture")).to_be_enabled(timeout=30_000)
    page.click("#capture")
    expect(page.locator("#random")).to_be_enabled(timeout=60_000)
    shot(page, "lynx-2-captured")

    # a trial on the real arm: its event has no distance, and the live view still shows it
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.click("#random")
    expect(page.locator("#log")).to_contain_text("trial 0 (random): tracked only", timeout=120_000)
    expect(page.locator("#trials tbody tr")).to_have_count(1, timeout=30_000)
    assert not errors, errors


def test_with_the_kinematic_prior_the_dashboard_asks_for_the_survey(rig, frames, page):
    """The default prior on the real arm: capture waits for the camera survey, with the reason
    shown; a survey on frames where the block does not follow the arm is refused and said."""
    service, _ = rig
    c, (u, v) = service.client, frames[1]
    sid = c.post("/api/sessions", json={"task": {"block": "B2", "setup": 1}}).json()["id"]
    for path, body in (("tracker/seed", {"u": u, "v": v}), ("target", {"u": u, "v": v})):
        assert c.post(f"/api/sessions/{sid}/{path}", json=body).is_success
    assert c.post(f"/api/sessions/{sid}/limits/confirm").is_success
    page.goto(service.url + "/")
    page.select_option("#session-select", str(sid))
    expect(page.locator("#session-info")).to_contain_text("B2, setup 1", timeout=30_000)
    expect(page.locator("#capture")).to_be_disabled(timeout=30_000)
    expect(page.locator("#reason")).to_contain_text("survey the camera")
    expect(page.locator("#survey")).to_be_enabled()
    page.click("#survey")
    expect(page.locator("#log")).to_contain_text("does not follow the arm", timeout=120_000)
    expect(page.locator("#capture")).to_be_disabled()


def test_a_risky_trial_is_asked_before_it_runs(rig, frames, page):
    """A tower block where the block is: the forecast beside the buttons says so, and a test
    run is sent with accept_risk only when the operator says yes to the dialog."""
    service, _ = rig
    c, (u, v) = service.client, frames[1]
    body = {"task": {"block": "B2", "setup": 1}, "episode": {"kinematic_prior": 0}}
    sid = c.post("/api/sessions", json=body).json()["id"]
    for path, body in (
        ("tracker/seed", {"u": u, "v": v}),
        ("target", {"u": u, "v": v}),
        ("limits/confirm", None),
    ):
        assert c.post(f"/api/sessions/{sid}/{path}", json=body).is_success, path
    x0 = c.post(f"/api/sessions/{sid}/capture", json={}).json()["start_state"]
    assert c.post(f"/api/sessions/{sid}/capture", json={"obstacles": [x0]}).is_success
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(job["id"])["status"] == "done"

    page.goto(service.url + "/")
    page.select_option("#session-select", str(sid))
    expect(page.locator("#forecast")).to_have_class("forecast risky", timeout=60_000)
    expect(page.locator("#forecast")).to_contain_text("the real arm refuses above 10%")
    shot(page, "lynx-3-risky-forecast")
    jobs = len(c.get(f"/api/sessions/{sid}/jobs").json())
    asked = []
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    page.fill("#test-n", "1")
    page.click("#test")
    expect(page.locator("#log")).to_contain_text("forecast collision probability", timeout=30_000)
    assert asked and "hitting the tower" in asked[0]
    assert len(c.get(f"/api/sessions/{sid}/jobs").json()) == jobs  # no: nothing stored
    page.once("dialog", lambda d: d.accept())
    page.click("#test")
    expect(page.locator("#trials tbody tr")).to_have_count(2, timeout=120_000)
    last = c.get(f"/api/sessions/{sid}/jobs").json()[-1]
    assert last["kind"] == "test" and last["params"]["accept_risk"] is True
