"""The dashboard in Debian's Chromium (Playwright): the operator's path by clicks alone.
Screenshots of the run are kept in data/test-output/web/."""

import pytest
from playwright.sync_api import expect

from tests.server.conftest import Service

from .conftest import shot


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("web"))
    yield s
    s.close()


def test_operator_path_in_the_browser(service, page):
    page.goto(service.url + "/")
    expect(page.locator("#estop")).to_be_visible()
    # no session yet: the camera's place says what to do first, and no broken image shows
    expect(page.locator("#camera-empty")).to_contain_text("No session yet")
    expect(page.locator("#camera")).to_be_hidden()
    shot(page, "0-empty")
    page.select_option("select[name=block]", "B2")
    page.click("#create")
    expect(page.locator("#session-info")).to_contain_text("B2, setup 1", timeout=30_000)
    sid = int(page.locator("#session-select").input_value())

    # the camera image shows; clicking the block seeds the tracker and draws its outline
    img = page.locator("#camera")
    page.wait_for_function("document.getElementById('camera').naturalWidth > 0", timeout=60_000)
    expect(page.locator("#capture")).to_be_disabled()  # not seeded yet, with the reason
    expect(page.locator("#reason")).to_contain_text("seed the tracker")
    u, v = service.client.get(f"/api/sessions/{sid}/tracker/suggest").json().values()
    box = img.bounding_box()
    page.mouse.click(box["x"] + u * box["width"] / 640, box["y"] + v * box["height"] / 480)
    expect(page.locator("#overlay #outline")).to_be_attached(timeout=30_000)
    expect(page.locator("#tracker-status")).to_contain_text("tracking")
    shot(page, "1-seeded")

    page.click("#survey")  # the arm carries the block through the survey and back
    expect(page.locator("#log")).to_contain_text("camera surveyed at", timeout=60_000)
    page.click("#capture")
    expect(page.locator("#random")).to_be_enabled(timeout=60_000)
    page.click("#random")
    expect(page.locator("#trials tbody tr")).to_have_count(1, timeout=120_000)
    expect(page.locator("#learn")).to_be_enabled(timeout=30_000)
    page.fill("#learn-n", "1")
    page.click("#learn")
    expect(page.locator("#progress-text")).to_contain_text("iteration", timeout=60_000)
    expect(page.locator("#trials tbody tr")).to_have_count(2, timeout=300_000)
    expect(page.locator("#trials tbody tr").nth(1)).to_contain_text("policy")
    expect(page.locator("#plot-curve .point")).to_have_count(2, timeout=30_000)
    expect(page.locator("#plot-x .predicted")).to_have_count(1, timeout=30_000)
    expect(page.locator("#plot-j .line")).to_have_count(1)
    # plots people read: axis titles with units, whole-number iterations, legends, the
    # paper's level, values on hover, the coverage of each policy trial
    curve = page.locator("#plot-curve")
    expect(curve.locator("text.label")).to_have_text(["learning iteration", "distance at T (cm)"])
    assert all(t == str(int(t)) for t in curve.locator("text.tick").all_text_contents()[-2:])
    expect(curve.locator(".legend-text")).to_contain_text(["trial", "paper: about 1 cm"])
    expect(curve.locator("line.ref")).to_have_count(1)
    expect(curve.locator("circle title").first).to_contain_text("learning iteration 0")
    expect(page.locator("#plot-coverage .point")).to_have_count(1)
    expect(page.locator("#plot-x text.label")).to_have_text(["step", "x (m, camera)"])
    # the forecast of the next trial, beside the run buttons
    expect(page.locator("#forecast")).to_contain_text("distance at T", timeout=30_000)
    expect(page.locator("#forecast")).to_contain_text("collision probability")
    told = service.client.get(f"/api/sessions/{sid}/forecast").json()
    assert page.locator("#fc-distance").text_content() == f"{told['distance_cm']:.2f}"
    shot(page, "2-learned")

    # replay: the policy trial step by step, with its stored thumbnails
    page.locator("#trials tbody tr").nth(1).click()
    expect(page.locator("#replay-panel")).to_be_visible()
    expect(page.locator("#replay-trial")).to_contain_text("1 (policy)")
    page.locator("#replay-step").fill("5")
    expect(page.locator("#replay-label")).to_have_text("step 5 of 10")
    expect(page.locator("#replay-text")).to_contain_text("predicted:")
    page.wait_for_function(
        "document.getElementById('replay-frame').naturalWidth === 160", timeout=30_000
    )
    thumbs = sorted((service.root / "sessions" / str(sid) / "trials" / "1").glob("*.jpg"))
    assert len(thumbs) == 11  # x_0 .. x_T
    shot(page, "7-replay")

    # the 3-D view renders inside the page
    frame = page.frame_locator("#view3d")
    expect(frame.locator("canvas").first).to_be_visible(timeout=60_000)
    page.wait_for_function("true", timeout=1000)
    assert any("Connected!" in line for line in page.console_lines), page.console_lines

    # e-stop: one click; the arm holds and the buttons disable
    page.click("#estop")
    expect(page.locator("#session-info")).to_contain_text("E-STOP", timeout=30_000)
    for button in ("#random", "#learn", "#capture", "#test"):
        expect(page.locator(button)).to_be_disabled()
    expect(page.locator("#reason")).to_contain_text("e-stop")
    assert service.client.get(f"/api/sessions/{sid}").json()["estop"]
    moved = service.client.post(f"/api/sessions/{sid}/arm/move", json={"pulses": [1.5] * 4})
    assert moved.status_code == 409  # the arm holds
    shot(page, "3-estop")
    page.click("#estop-clear")
    expect(page.locator("#random")).to_be_enabled(timeout=30_000)


def test_narrow_screen(service, page):
    page.set_viewport_size({"width": 420, "height": 900})
    page.goto(service.url + "/")
    expect(page.locator("#estop")).to_be_visible()
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= 440  # one column, no sideways scrolling
    shot(page, "4-narrow")


def test_detected_tower_is_drawn_edited_and_captured(service, page):
    """B4, setup 2: the three tower blocks found in the depth image, drawn on the camera
    image; the operator unticks one and captures: the two others are stored."""
    page.set_viewport_size({"width": 1280, "height": 800})
    page.goto(service.url + "/")
    page.select_option("select[name=block]", "B4")
    page.select_option("select[name=setup]", "2")
    page.click("#create")
    expect(page.locator("#session-info")).to_contain_text("B4, setup 2", timeout=30_000)
    sid = int(page.locator("#session-select").input_value())
    page.wait_for_function("document.getElementById('camera').naturalWidth > 0", timeout=60_000)
    u, v = service.client.get(f"/api/sessions/{sid}/tracker/suggest").json().values()
    box = page.locator("#camera").bounding_box()
    page.mouse.click(box["x"] + u * box["width"] / 640, box["y"] + v * box["height"] / 480)
    expect(page.locator("#capture")).to_be_enabled(timeout=30_000)
    page.click("#detect")
    expect(page.locator("#obstacle-list tbody tr")).to_have_count(3, timeout=60_000)
    expect(page.locator("#overlay .detected")).to_have_count(3)
    page.locator("#obstacle-list .use").nth(2).uncheck()
    expect(page.locator("#overlay .detected.unused")).to_have_count(1)
    kept = [
        [
            float(
                page.locator("#obstacle-list tbody tr")
                .nth(i)
                .locator(".coord")
                .nth(k)
                .input_value()
            )
            for k in range(3)
        ]
        for i in range(2)
    ]
    shot(page, "9-detected")
    page.click("#capture")
    expect(page.locator("#random")).to_be_enabled(timeout=60_000)
    stored = service.client.get(f"/api/sessions/{sid}").json()["obstacles"]
    assert len(stored) == 2
    for s, k in zip(stored, kept):
        assert max(abs(a - b) for a, b in zip(s, k)) < 1e-4  # as shown, to its 4 decimals


def test_a_camera_that_cannot_start_says_why_where_the_image_would_be(service, page):
    sid = service.client.post(
        "/api/sessions", json={"driver": "lynx", "hardware": {"serial": "/dev/ttyNOPE"}}
    ).json()["id"]
    page.goto(service.url + "/")
    page.select_option("#session-select", str(sid))
    expect(page.locator("#camera-empty")).to_contain_text(  # a worker process starts first
        "cannot open the SSC-32 port", timeout=90_000
    )
    expect(page.locator("#camera")).to_be_hidden()
    shot(page, "6-no-camera")


def test_busy_workers_are_said_where_the_camera_would_be(tmp_path, page):
    """One worker allowed, and it is learning: another session's camera says so."""
    s = Service(tmp_path, env={"PILCO_MAX_WORKERS": "1"})
    try:
        c = s.client
        busy = s.ready_session()
        job = c.post(f"/api/sessions/{busy}/jobs", json={"kind": "random_trial"}).json()
        assert s.wait_job(job["id"])["status"] == "done"
        job = c.post(f"/api/sessions/{busy}/jobs", json={"kind": "learn", "iterations": 3}).json()
        other = c.post("/api/sessions", json={}).json()["id"]
        page.goto(s.url + "/")
        page.select_option("#session-select", str(other))
        expect(page.locator("#camera-empty")).to_contain_text("workers are busy", timeout=60_000)
        shot(page, "8-workers-busy")
        c.post(f"/api/jobs/{job['id']}/cancel")
    finally:
        s.close()
