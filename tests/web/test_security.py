"""Cross-site control of a loopback service, tried in Chromium from a page of another origin;
and the dashboard against a service that needs a token."""

import hashlib
import http.server
import sqlite3
import threading
from functools import partial

import httpx
import pytest
from playwright.sync_api import expect

from tests.server.conftest import Service, free_port

from .conftest import shot

ATTACK = """<!doctype html><meta charset="utf-8"><title>elsewhere</title><script>
window.report = {opened: false, messages: 0, done: false};
(async () => {
  const api = "http://127.0.0.1:%(port)d/api";
  const posts = ["sessions/%(sid)d/estop/clear", "sessions/%(sid)d/resume",
                 "sessions/%(sid)d/capture", "sessions/%(sid)d/limits/confirm",
                 "sessions/%(sid)d/stop", "sessions/%(other)d/estop", "jobs/%(job)d/cancel",
                 "sessions/%(sid)d/tracker/suggest", "sessions/%(other)d/obstacles/detect",
                 "sessions/%(sid)d/camera/survey"];
  for (const p of posts) {
    try { await fetch(`${api}/${p}`, {method: "POST", mode: "no-cors"}); } catch (e) {}
    try { await fetch(`${api}/${p}`, {method: "POST", mode: "no-cors",
                                       headers: {"Content-Type": "text/plain"}, body: "{}"}); }
    catch (e) {}
  }
  const img = new Image();  // a GET that would start a worker
  img.src = `${api}/sessions/%(other)d/camera/latest.jpg`;
  await new Promise((done) => { img.onload = img.onerror = done; });
  await new Promise((done) => {
    const ws = new WebSocket("ws://127.0.0.1:%(port)d/api/sessions/%(sid)d/ws");
    ws.onopen = () => { window.report.opened = true; };
    ws.onmessage = () => { window.report.messages += 1; };
    ws.onclose = ws.onerror = () => done();
    setTimeout(done, 3000);
  });
  window.report.done = true;
})();
</script>"""


def fingerprint(db) -> str:
    """Every row of every table (the service's whole stored state)."""
    h = hashlib.sha256()
    with sqlite3.connect(db) as conn:
        tables = [
            r[0]
            for r in conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name"
            )
        ]
        for t in tables:
            for row in conn.execute(f'SELECT * FROM "{t}" ORDER BY rowid'):
                h.update(repr(row).encode())
    return h.hexdigest()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("xsite"))
    yield s
    s.close()


@pytest.fixture
def elsewhere(tmp_path):
    """A web server on another port of this machine, as any page the operator opens."""
    handler = partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield tmp_path, httpd.server_address[1]
    httpd.shutdown()


@pytest.mark.parametrize("host", ["localhost", "127.0.0.1"])
def test_a_foreign_page_changes_nothing(service, page, elsewhere, host):
    c = service.client
    sid = service.ready_session(seed=1)
    job = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
    assert service.wait_job(job["id"])["status"] == "done"
    assert c.post(f"/api/sessions/{sid}/estop").json()["estop"]
    other = c.post("/api/sessions", json={}).json()["id"]  # no worker yet
    folder, port = elsewhere
    (folder / "attack.html").write_text(
        ATTACK % {"port": service.port, "sid": sid, "other": other, "job": job["id"]}
    )
    before = fingerprint(service.db)
    page.goto(f"http://{host}:{port}/attack.html")
    page.wait_for_function("window.report && window.report.done", timeout=60_000)
    report = page.evaluate("window.report")
    assert report["messages"] == 0 and not report["opened"], report
    assert fingerprint(service.db) == before
    assert c.get(f"/api/sessions/{sid}").json()["estop"]
    assert not c.get(f"/api/sessions/{other}").json()["worker"]


def test_host_header_must_name_the_service(service):
    """DNS rebinding: the attacker's name resolves to 127.0.0.1; the Host header still says
    the attacker's name."""
    r = httpx.post(
        f"{service.url}/api/sessions", json={}, headers={"Host": f"attacker.example:{service.port}"}
    )
    assert r.status_code == 400
    ok = httpx.get(f"http://localhost:{service.port}/api/health")
    assert ok.status_code == 200


def test_same_origin_and_scripts_pass_foreign_origins_do_not(service):
    url = f"{service.url}/api/sessions"
    assert httpx.post(url, json={}, headers={"Origin": service.url}).status_code == 201
    assert httpx.post(url, json={}).status_code == 201  # a script: no Origin, no Fetch headers
    for headers in (
        {"Origin": "http://evil.example"},
        {"Origin": "null"},
        {"Sec-Fetch-Site": "cross-site"},
        {"Sec-Fetch-Site": "same-site"},
    ):
        r = httpx.post(url, json={}, headers=headers)
        assert r.status_code == 403, headers


def test_dashboard_with_a_token(tmp_path, page):
    s = Service(tmp_path, extra_args=["--host", "0.0.0.0", "--token", "s3cret"])
    s.client.headers["Authorization"] = "Bearer s3cret"
    asked = []

    def answer(dialog):
        asked.append(dialog.message)
        dialog.accept("s3cret")

    page.on("dialog", answer)
    try:
        page.goto(s.url + "/")
        page.select_option("select[name=block]", "B2")
        page.click("#create")
        expect(page.locator("#session-info")).to_contain_text("B2, setup 1", timeout=30_000)
        assert len(asked) == 1 and "token" in asked[0]
        sid = int(page.locator("#session-select").input_value())
        img = page.locator("#camera")
        page.wait_for_function("document.getElementById('camera').naturalWidth > 0", timeout=60_000)
        u, v = s.client.get(f"/api/sessions/{sid}/tracker/suggest").json().values()
        box = img.bounding_box()
        page.mouse.click(box["x"] + u * box["width"] / 640, box["y"] + v * box["height"] / 480)
        expect(page.locator("#tracker-status")).to_contain_text("tracking", timeout=30_000)
        page.click("#capture")
        expect(page.locator("#random")).to_be_enabled(timeout=60_000)
        page.click("#random")
        expect(page.locator("#trials tbody tr")).to_have_count(1, timeout=120_000)
        expect(page.locator("#log")).to_contain_text("trial", timeout=30_000)  # the WebSocket
        page.click("#estop")
        expect(page.locator("#session-info")).to_contain_text("E-STOP", timeout=30_000)
        assert s.client.get(f"/api/sessions/{sid}").json()["estop"]
        assert len(asked) == 1  # asked once, kept for the tab
        shot(page, "5-token")
    finally:
        page.remove_listener("dialog", answer)
        page.evaluate("sessionStorage.clear()")
        s.close()
