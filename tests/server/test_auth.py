"""Bound to anything but loopback, the API requires a bearer token and says so at start-up."""

import httpx

from .conftest import Service


def test_token_required_off_loopback(tmp_path):
    s = Service(tmp_path, extra_args=["--host", "0.0.0.0", "--token", "s3cret"])
    try:
        assert s.client.get("/api/health").status_code == 200  # health stays open
        r = s.client.get("/api/sessions")
        assert r.status_code == 401 and "token" in r.json()["detail"]
        assert (
            s.client.get("/api/sessions", headers={"Authorization": "Bearer wrong"}).status_code
            == 401
        )
        ok = httpx.get(f"{s.url}/api/sessions", headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 200 and ok.json() == []
    finally:
        s.close()
    log = (tmp_path / "service.log").read_text()
    assert "requires 'Authorization: Bearer s3cret'" in log


def test_no_token_on_loopback(service):
    assert service.client.get("/api/sessions").status_code == 200
